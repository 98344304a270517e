"""Experiment IV (Sec. V-E, Fig. 9): a hand draws circles with the tool, 6-DOF joint space.

Joint-space admittance: each joint's virtual object is driven by ``(J(q)ᵀ f)_j`` with
``f_d = 0``; the internal servo of every joint is PSMC2+AFF, PSMC+AFF or SPID+AFF.
A scripted spring-damper hand (:class:`plants.hand.Circle` target) pulls the tool point
round a horizontal circle; the servos' torque bounds are low enough that they saturate.

Table I adapted to the UR5 (documented in :data:`ADAPTATION`): the gains K, B, L, M, m, b
and H = 0.2 s, J = 0.04 s² are Table I's. The plant's armature (reflected rotor inertia,
gear ratio 100) is chosen in :mod:`plants.arm` so that the UR5's effective joint
inertias at the start pose (7.6, 8.6, 6.9, 1.0, 1.0, 0.8 kg·m²) are close to Table I's M
(8, 8, 8, 1, 1, 1), i.e. the AFF mass matches the plant as the paper intended. Gravity is
compensated outside the servo's bound (the UR5 needs ~60 N·m at the shoulder just to hold
itself, far above Table I's F). F is Table I's: the UR5's own rated torques (150 N·m for
joints 1-3, 28 N·m for 4-6) would not saturate in this task, which the experiment needs.

Metrics (after the hand's fade-in): RMS distance from the tool point to the circle, peak
and RMS ``‖f‖``, roughness of ``‖f‖`` (RMS of ``d‖f‖/dt``), saturation fraction per joint.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from app.experiments.common import (
    ExperimentResult,
    experiment_main,
    format_table,
    save_figure,
)
from app.run.arm_lanes import DT, make_arm_lanes, run_arm
from app.run.loop import Trace
from controllers import Gains, GainWarning
from plants.arm import Arm, ArmParams
from plants.hand import Circle, HandParams

NAME = "exp4"
VARIANTS = ("psmc2+aff", "psmc+aff", "spid+aff")
DEFAULT_DURATION = 12.0
QUICK_DURATION = 6.0

#: Table I (joints 1-6), H and J of Sec. V-E.
TABLE_I = dict(
    K=(30000.0, 100000.0, 21000.0, 6000.0, 6000.0, 3000.0),
    B=(200.0, 600.0, 140.0, 40.0, 40.0, 20.0),
    L=(10000.0, 30000.0, 7000.0, 2000.0, 2000.0, 1000.0),
    M=(8.0, 8.0, 8.0, 1.0, 1.0, 1.0),
    F=(15.0, 25.0, 7.0, 20.0, 20.0, 20.0),  # the UR5 run uses F_UR5 below
    m=(0.3, 0.3, 0.3, 0.5, 0.5, 0.5),
    b=(0.3, 0.3, 0.3, 0.5, 0.5, 0.5),
    H=0.2,
    J=0.04,
)

#: Table I's F with joint 3 raised from 7 to 14 N·m (see :data:`ADAPTATION`).
F_UR5 = (15.0, 25.0, 14.0, 20.0, 20.0, 20.0)

ADAPTATION = (
    "Table I's K, B, L, M, m, b and H = 0.2 s, J = 0.04 s² are used unchanged on a UR5 "
    "whose armature (gear ratio 100, rotor inertia 6e-4 kg·m² for joints 1-3 and 8e-5 for "
    "4-6) makes the effective joint inertias at the start pose (7.6, 8.6, 6.9, 1.0, 1.0, "
    "0.8 kg·m²) match Table I's M. Gravity is compensated outside the bound F. F is Table "
    "I's except joint 3: 7 N·m gives the UR5 elbow (6.9 kg·m², 2 N·m friction) only "
    "0.7 rad/s², so it stays saturated ~99 % of the time and every scheme slowly loses "
    "the circle; 14 N·m gives it joint 1's torque-to-inertia ratio (2 rad/s²). The UR5's "
    "rated torques (150/28 N·m) are not used, so the torques saturate as in the paper. "
    "J = 0.04 > H²/4 = 0.01 is the paper's own choice (an underdamped return to sliding)."
)


@dataclasses.dataclass(frozen=True)
class Exp4Setup:
    """Everything Experiment IV runs with (the values a preset ``exp4`` would hold)."""

    gains: Gains
    virtual_object: tuple
    arm_params: ArmParams
    hand: HandParams
    radius: float = 0.1
    period: float = 2.4
    fade_in: float = 2.0
    circle_normal: tuple = (0.0, 0.0, 1.0)
    # (arm_params: no floor either, as published: SPID+AFF's arm, driven by its unlimited
    # virtual object, swings through where the floor would be; with the floor its figures
    # change, the PSMC lanes' do not.)
    #: The paper's (40) has no limits; True keeps each virtual object inside the UR5's URDF
    #: limits (:mod:`controllers.admittance`). PSMC2+AFF and PSMC+AFF never reach them here
    #: (same traces bit for bit); SPID+AFF's virtual object does (it runs to ~-265 rad).
    vo_limits: bool = False

    @property
    def circle(self) -> Circle:
        """The hand's target: a circle about the tool's start position."""
        x0 = Arm(self.arm_params).tool_position()
        return Circle(center=tuple(x0), radius=self.radius, period=self.period,
                      normal=self.circle_normal, fade_in=self.fade_in)

    def lanes(self, variants: Sequence[str] = VARIANTS):
        """One arm lane per variant."""
        return make_arm_lanes(variants, self.gains, self.virtual_object,
                              arm_params=self.arm_params, hand=self.hand, dt=DT,
                              urdf_limits=self.vo_limits)


def exp4_setup(**overrides) -> Exp4Setup:
    """The default setup (Table I on the UR5), with optional field overrides."""
    t = TABLE_I
    with warnings.catch_warnings():  # J > H²/4 is Table I's own choice (see ADAPTATION)
        warnings.simplefilter("ignore", GainWarning)
        gains = Gains(K=np.array(t["K"]), B=np.array(t["B"]), L=np.array(t["L"]),
                      M=np.array(t["M"]), H=t["H"], J=t["J"], F=np.array(F_UR5))
    setup = Exp4Setup(gains=gains, virtual_object=(np.array(t["m"]), np.array(t["b"])),
                      arm_params=ArmParams(robot="ur5", ground=False),
                      hand=HandParams(stiffness=1000.0, damping=30.0, max_force=100.0))
    return dataclasses.replace(setup, **overrides) if overrides else setup


def circle_distance(x: np.ndarray, circle: Circle) -> np.ndarray:
    """Distance [m] of points ``x`` (n, 3) to the circle (its full radius)."""
    n = np.asarray(circle.normal)
    w = x - np.asarray(circle.center)
    z = w @ n
    rho = np.linalg.norm(w - z[:, None] * n, axis=1)
    return np.sqrt(z**2 + (rho - circle.radius) ** 2)


def ring_points(circ: dict, n: int = 200) -> np.ndarray:
    """``n`` points (n, 3) [m] around the hand's circle of a result's ``params["circle"]``
    (``center``, ``radius``, ``normal``), for the figures."""
    th = np.linspace(0, 2 * np.pi, n)
    c = Circle(center=tuple(circ["center"]), radius=circ["radius"], normal=tuple(circ["normal"]))
    u, v = c.axes
    return np.asarray(c.center)[None] + circ["radius"] * (
        np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)


def lane_metrics(tr: Trace, circle: Circle, t0: float) -> dict:
    """Exp. IV metrics of one lane over ``t >= t0``."""
    sel = tr.t >= t0
    x = tr.extra["x"][sel]
    fn = np.linalg.norm(tr.extra["f_sensor"][sel], axis=1)
    dt = float(tr.t[1] - tr.t[0])
    rough = np.diff(fn) / dt
    m = {
        "path_rms": float(np.sqrt(np.mean(circle_distance(x, circle) ** 2))),
        "f_peak": float(fn.max()),
        "f_rms": float(np.sqrt(np.mean(fn**2))),
        "f_roughness": float(np.sqrt(np.mean(rough**2))),
    }
    sat = tr.saturated[sel].mean(axis=0)
    for j, s in enumerate(sat):
        m[f"sat_j{j + 1}"] = float(s)
    return m


def run(duration: float = DEFAULT_DURATION, quick: bool = False, progress: bool = True,
        setup: Exp4Setup | None = None, variants: Sequence[str] = VARIANTS) -> ExperimentResult:
    """Simulate the three schemes drawing the circle; return traces and metrics."""
    setup = setup or exp4_setup()
    if quick:
        duration = min(duration, QUICK_DURATION)
    circle = setup.circle
    lanes = setup.lanes(variants)
    traces = run_arm(lanes, duration, DT, hand_motion=circle,
                     progress="exp4" if progress else False)
    t0 = min(setup.fade_in, 0.5 * duration)
    metrics = {tr.name: lane_metrics(tr, circle, t0) for tr in traces}
    cols = [("path_rms", "path RMS [m]", ".4f"), ("f_peak", "peak|f| [N]", ".1f"),
            ("f_rms", "RMS|f| [N]", ".1f"), ("f_roughness", "RMS d|f|/dt", ".0f")]
    cols += [(f"sat_j{j}", f"sat j{j}", ".2f") for j in range(1, 7)]
    table = format_table(f"Experiment IV: circle r = {setup.radius} m, T = {setup.period} s, "
                         f"after t = {t0:g} s", metrics, cols)
    g = setup.gains
    params = {
        "robot": setup.arm_params.robot, "duration": duration, "dt": DT,
        "gains": {k: np.asarray(v).tolist() for k, v in g.as_dict().items()},
        "virtual_object": {"m": np.asarray(setup.virtual_object[0]).tolist(),
                           "b": np.asarray(setup.virtual_object[1]).tolist(),
                           "limits": "urdf" if setup.vo_limits else "none"},
        "hand": dataclasses.asdict(setup.hand),
        "circle": {"center": list(circle.center), "radius": setup.radius,
                   "period": setup.period, "normal": list(circle.normal), "fade_in": setup.fade_in},
        "metrics_from_t": t0, "adaptation": ADAPTATION,
    }
    return ExperimentResult(name=NAME, traces={"circle": traces}, metrics={"circle": metrics},
                            params=params, table=table)


def plot(result: ExperimentResult, path: Path) -> None:
    """Fig. 9 layout: per scheme a 3-D tool path with force arrows, ‖f‖, and τ of joints 1-3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    traces = result.traces["circle"]
    circ = result.params["circle"]
    n = len(traces)
    fig = plt.figure(figsize=(4.2 * n, 9.5))
    gs = fig.add_gridspec(5, n, height_ratios=[2.6, 1, 1, 1, 1], hspace=0.45, wspace=0.3)
    ring = ring_points(circ)
    t0 = result.params["metrics_from_t"]
    for i, tr in enumerate(traces):
        fmax = float(np.linalg.norm(tr.extra["f_sensor"], axis=1).max()) or 1.0  # own scale
        ax = fig.add_subplot(gs[0, i], projection="3d")
        sel = tr.t >= t0
        x = tr.extra["x"]
        f = tr.extra["f_sensor"]
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color="0.7", lw=2, label="hand circle")
        ax.plot(x[sel, 0], x[sel, 1], x[sel, 2], color="k", lw=0.8, label="tool path")
        idx = np.flatnonzero(sel)[::100]
        scale = 0.08 / fmax
        ax.quiver(x[idx, 0], x[idx, 1], x[idx, 2], -f[idx, 0] * scale, -f[idx, 1] * scale,
                  -f[idx, 2] * scale, color="tab:red", lw=0.7,
                  label=f"hand force on tool (longest = {fmax:.0f} N)")
        ax.set_title(tr.name)
        ax.set_xlabel("x [m]", fontsize=7)
        ax.set_ylabel("y [m]", fontsize=7)
        ax.set_zlabel("z [m]", fontsize=7)
        ax.tick_params(labelsize=6)
        span = circ["radius"] * 1.6
        cx, cy, cz = circ["center"]
        ax.set_xlim(cx - span, cx + span)
        ax.set_ylim(cy - span, cy + span)
        ax.set_zlim(cz - span, cz + span)
        if i == 0:
            ax.legend(fontsize=6, loc="upper left")
        axf = fig.add_subplot(gs[1, i])
        axf.plot(tr.t, np.linalg.norm(f, axis=1), color="k", lw=0.7)
        axf.set_ylim(0, fmax * 1.1)
        axf.set_ylabel("‖f‖ [N]", fontsize=8)
        m = result.metrics["circle"][tr.name]
        axf.set_title(f"path RMS {m['path_rms'] * 1000:.0f} mm, peak ‖f‖ {m['f_peak']:.0f} N, "
                      f"RMS d‖f‖/dt {m['f_roughness']:.0f} N/s", fontsize=7)
        F = np.asarray(result.params["gains"]["F"], float).reshape(-1)
        for j in range(3):
            axt = fig.add_subplot(gs[2 + j, i])
            axt.plot(tr.t, tr.tau[:, j], color="0.4", lw=0.6)
            Fj = F[j] if F.size > 1 else F[0]
            axt.axhline(Fj, color="0.8", lw=0.6, ls="--")
            axt.axhline(-Fj, color="0.8", lw=0.6, ls="--")
            axt.set_ylabel(f"τ{j + 1} [N·m]", fontsize=8)
            axt.set_ylim(-1.15 * Fj, 1.15 * Fj)
            if j == 2:
                axt.set_xlabel("t [s]", fontsize=8)
    save_figure(fig, path, "Experiment IV (Fig. 9): hand drawing circles, joint-space admittance "
                "on a UR5", tick_size=7)


main = experiment_main(NAME, "Experiment IV: 6-DOF joint-space admittance, hand draws circles "
                       "(PSMC2+AFF, PSMC+AFF, SPID+AFF)", DEFAULT_DURATION, run, plot)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

__all__ = ["ADAPTATION", "F_UR5", "Exp4Setup", "TABLE_I", "VARIANTS", "circle_distance",
           "exp4_setup", "lane_metrics", "main", "plot", "ring_points", "run"]

