"""``psmc-tuner log replay``: drive the preset's plant with a log's inputs and compare.

The plant is the preset's, in free space (as :mod:`app.logs.record` and :mod:`app.logs.fit`
see it): the log's measured force acts on it as the external force (per joint, or
``J(q)ᵀ f`` of a Cartesian force), started at the log's first position and velocity.

- ``open`` loop: the recorded τ, sample by sample.
- ``closed`` loop: the recorded f and f_d through the preset's virtual object and servo
  (``m p̈_d = −b ṗ_d − f + f_d``, then the servo's τ): what the preset's controller would
  have done with the same forces.

Outputs: ``replay.rrd`` with the log and the simulation as two lanes, ``/log/<joint>/…``
next to ``/sim/<joint>/…`` under one blueprint (one plot per signal, both overlaid),
``replay.png`` (position and τ per joint) and the RMS difference per signal.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from app.io.presets import build_plant
from app.logs.log import Log, LogError, check_against, resample
from app.logs.record import free_space_preset
from app.run.loop import Trace
from app.traces.recording import save_traces_rrd
from controllers import Admittance, make_controller

MODES = ("open", "closed")


@dataclasses.dataclass
class ReplayResult:
    t: np.ndarray
    log: Log
    sim_q: np.ndarray
    sim_v: np.ndarray
    sim_tau: np.ndarray
    sim_p_d: np.ndarray
    mode: str
    rms: dict

    def table(self) -> str:
        lines = [f"{'signal':8s} {'joint':22s} {'RMS(sim - log)':>16s}"]
        for sig, vals in self.rms.items():
            for j, val in enumerate(vals):
                lines.append(f"{sig:8s} {self.log.joint_names[j]:22s} {val:16.5g}")
        return "\n".join(lines)


def _joint_force(plant, arm: bool, lg: Log, k: int) -> np.ndarray:
    if lg.f is None:
        return np.zeros(plant.dof)
    if arm and lg.f_kind == "wrench":
        return (plant.jacobian()[:3].T @ lg.f[k])[plant.active]
    return np.asarray(lg.f[k], float).reshape(-1)[: plant.dof]


def replay(log: Log, preset, mode: str = "open") -> ReplayResult:
    """Replay ``log`` through ``preset`` (module docstring)."""
    if mode not in MODES:
        raise LogError(f"--mode {mode!r}: allowed {', '.join(MODES)}")
    arm = preset.plant.get("kind") == "arm"
    plant = build_plant(free_space_preset(preset))
    unit = "rad" if arm else "m"
    check_against(log, plant.dof, unit, f"the preset's plant ({preset.name})")
    if mode == "open" and log.tau is None:
        raise LogError(f"{log.source}: open-loop replay needs τ in the log (tau1..taun / effort)")
    if mode == "closed" and log.f is None and log.f_d is None:
        raise LogError(f"{log.source}: closed-loop replay needs f or f_d in the log")
    lg = resample(log, preset.dt)
    n, dof = len(lg.t), plant.dof
    if arm:
        q0 = np.array(plant.q0, float)
        q0[plant.active] = lg.q[0]
        v0 = np.zeros(plant.nv)
        v0[plant.active] = lg.v[0]
        plant.reset(q0, v0)
    else:
        plant.reset(float(lg.q[0, 0]), float(lg.v[0, 0]))
    sq, sv, st, spd = (np.empty((n, dof)) for _ in range(4))
    if mode == "closed":
        servo = make_controller(preset.variant, preset.gains, preset.dt, dof)
        adm = Admittance(preset.virtual_object.m, preset.virtual_object.b, preset.dt, dof)
        servo.reset(lg.q[0], lg.q[0])
        adm.reset(lg.q[0])
        f_d = np.zeros(n) if lg.f_d is None else lg.f_d
    for k in range(n):
        p = plant.position()
        sq[k] = p
        sv[k] = plant.v[plant.active] if arm else plant.velocity_scalar()
        f_k = _joint_force(plant, arm, lg, k)
        if mode == "open":
            tau = np.asarray(lg.tau[k], float)
            spd[k] = np.nan
        else:
            f_meas = np.zeros(dof) if lg.f is None else _joint_force(plant, arm, lg, k)
            spd[k] = p_d = adm.step(f_meas, f_d[k])
            tau = servo.step(p_d, p)
        st[k] = tau
        plant.step(tau - f_k if arm else float(tau[0] - f_k[0]))
        if not plant.is_finite():
            raise LogError(f"{log.source}: the replay diverged at t = {lg.t[k]:.3f} s")
    rms = {"p": np.sqrt(np.mean((sq - lg.q) ** 2, axis=0)),
           "v": np.sqrt(np.mean((sv - lg.v) ** 2, axis=0))}
    if lg.tau is not None and mode == "closed":
        rms["tau"] = np.sqrt(np.mean((st - lg.tau) ** 2, axis=0))
    return ReplayResult(lg.t, lg, sq, sv, st, spd, mode, rms)


def _trace(name, t, p, p_d, tau, f, f_d, dof):
    n = len(t)
    z = np.zeros((n, dof))

    def m(a):
        return z.copy() if a is None else np.asarray(a, float).reshape(n, -1)[:, :dof]

    fd = z.copy() if f_d is None else np.repeat(np.asarray(f_d, float).reshape(n, 1), dof, 1)
    return Trace(name, t - t[0], m(p), m(p_d), m(tau), m(f), fd, z.copy(), z.copy())


def write_outputs(res: ReplayResult, out: Path) -> dict:
    """``replay.rrd`` and ``replay.png`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    lg, dof = res.log, res.sim_q.shape[1]
    f_joint = lg.f if lg.f_kind == "joint" else None
    traces = [
        _trace("log", lg.t, lg.q, None, lg.tau, f_joint, lg.f_d, dof),
        _trace("sim", res.t, res.sim_q, None if res.mode == "open" else res.sim_p_d,
               res.sim_tau, f_joint, lg.f_d, dof),
    ]
    paths = {"rrd": out / "replay.rrd", "png": out / "replay.png"}
    save_traces_rrd(traces, paths["rrd"], app_id="psmc-tuner-replay",
                    joint_names=lg.joint_names)
    _figure(res, paths["png"])
    return paths


def _figure(res: ReplayResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lg, dof = res.log, res.sim_q.shape[1]
    t = res.t - res.t[0]
    fig, axes = plt.subplots(dof, 2, figsize=(11, 1.8 + 1.6 * dof), sharex=True, squeeze=False)
    for j in range(dof):
        axes[j, 0].plot(t, lg.q[:, j], "k", lw=1.1, label="log")
        axes[j, 0].plot(t, res.sim_q[:, j], "tab:blue", lw=0.9, ls="--", label="sim")
        axes[j, 0].set_ylabel(f"{lg.joint_names[j]} p")
        if lg.tau is not None:
            axes[j, 1].plot(t, lg.tau[:, j], "k", lw=1.1, label="log")
        axes[j, 1].plot(t, res.sim_tau[:, j], "tab:blue", lw=0.9, ls="--", label="sim")
        axes[j, 1].set_ylabel("τ")
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_title(f"{lg.source}: {res.mode}-loop replay, position")
    axes[0, 1].set_title("actuator force / torque")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
