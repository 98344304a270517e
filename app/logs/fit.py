"""``psmc-tuner fit``: the preset's plant parameters that make the replayed log match the log.

**Model.** The plant's own law (:mod:`app.logs.fit_kernel`): rigid joints with Coulomb and
viscous friction, the armature on the diagonal of pinocchio's link inertia (arm) or the
mass M_r (1-DOF robot). The environment's force is the log's measured force (f1..fn, or
``-J(q)ᵀ f`` of a Cartesian force on an arm). What is fitted, by ``--params``:

- 1-DOF robot: ``mass`` [kg], ``coulomb`` [N], ``viscous`` [N·s/m];
- arm: ``rotor_inertia`` (the armature ``gear_ratio² · rotor_inertia``; ``armature`` is the
  same), ``coulomb`` [N·m], ``viscous`` [N·m·s/rad], one value per joint.

**Residual.** The log is cut into windows of ``window`` seconds (0.2 s by default: short
enough that an open-loop replay does not drift far, long enough that inertia and friction
show). Each window starts from the log's position and velocity and is driven by the logged
τ; the residual is the replay's position and velocity minus the log's, at every sample,
each joint's divided by that signal's standard deviation over the log.
``scipy.optimize.least_squares`` (trust-region reflective) minimises it within bounds
(mass, armature > 0, friction ≥ 0), starting from the preset's values.

**Uncertainty.** From the Jacobian at the optimum, clustered by window
(:func:`window_covariance`): the samples of one window share its start state and its model
error, so they are not independent; the windows are. (The plain ``s² (JᵀJ)⁻¹`` would be
about 20 times too small here.) ``bootstrap = B`` instead refits on B resamplings of the
windows (with replacement) and takes the spread. Either covers the noise and what varies
from window to window, **not** a bias of the model itself: on the test logs, Stribeck
friction that the model does not have biases viscous friction by up to 13 % (README).

**Outputs** (``write_outputs``): ``fitted.toml`` (the preset with the fitted plant, then an
``[uncertainty]`` table of ``name = [lo, hi]``, estimate ± 2σ, or ± ``margin`` of the
estimate where that is wider: on the 1-DOF robot absolute
SI values ``mass``, ``coulomb``, ``viscous``; on an arm dimensionless scales on the written
per-joint values ``rotor_inertia``, ``coulomb``, ``viscous``, the widest over the joints),
``fit.json`` and ``fit.png`` (the log against the replay with the prior and the fitted
plant).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from app.io.presets import build_plant, preset_to_toml
from app.logs.log import Log, LogError, check_against, resample
from plants.joint1dof import Joint1DOFParams

#: The largest measurement lag [samples] that ``fit(delay=None)`` tries.
MAX_DELAY = 3
PARAMS_1DOF = ("mass", "coulomb", "viscous")
PARAMS_ARM = ("rotor_inertia", "coulomb", "viscous")
UNITS_1DOF = {"mass": "kg", "coulomb": "N", "viscous": "N·s/m"}
UNITS_ARM = {"rotor_inertia": "kg·m²", "coulomb": "N·m", "viscous": "N·m·s/rad"}


@dataclasses.dataclass
class Problem:
    """The log on the preset's grid and the plant's terms along it."""

    preset: object
    log: Log
    arm: bool
    Mlink: np.ndarray  # (N, n, n)
    tau: np.ndarray  # (N, n): the logged τ
    rest: np.ndarray  # (N, n): f (as joint forces) + n(q, v) along the log
    prior: dict  # name -> (n,) values in fit units (armature for the arm)
    gear_ratio: float
    dt: float


def parse_params(text: str, arm: bool) -> list[str]:
    allowed = PARAMS_ARM if arm else PARAMS_1DOF
    names = [s.strip() for s in str(text).split(",") if s.strip()]
    names = ["rotor_inertia" if (arm and n == "armature") else n for n in names]
    if not names:
        raise LogError(f"--params: give one or more of {', '.join(allowed)}")
    for n in names:
        if n not in allowed:
            kind = "an arm" if arm else "the 1-DOF robot"
            raise LogError(
                f"--params: {n!r} cannot be fitted on {kind} (allowed: {', '.join(allowed)})"
            )
    if len(set(names)) != len(names):
        raise LogError(f"--params: {text!r} names a parameter twice")
    return names


def prepare(log: Log, preset) -> Problem:
    """Resample ``log`` to the preset's dt and evaluate the plant's terms along it."""
    kind = preset.plant.get("kind")
    arm = kind == "arm"
    if log.tau is None:
        raise LogError(f"{log.source}: the log has no τ (tau1..taun / JointState effort); "
                       "the fit replays the recorded τ")
    dt = preset.dt
    if not arm:
        params = Joint1DOFParams(**{k: v for k, v in preset.plant.items() if k != "kind"})
        if params.elastic:
            raise LogError("the fit models a rigid joint; the preset's plant is elastic")
        check_against(log, 1, "m", f"the preset's plant ({preset.name}: 1-DOF robot)")
        lg = resample(log, dt)
        n = len(lg.t)
        rest = np.zeros((n, 1))
        if lg.f is not None:
            rest += lg.f.reshape(n, -1)[:, :1]
        prior = {"mass": np.array([params.mass]), "coulomb": np.array([params.coulomb]),
                 "viscous": np.array([params.viscous])}
        return Problem(preset, lg, False, np.zeros((n, 1, 1)), lg.tau.reshape(n, 1).copy(),
                       rest, prior, 1.0, dt)
    import pinocchio as pin

    plant = build_plant(preset)
    check_against(log, plant.dof, "rad", f"the preset's plant ({preset.name}: {plant.dof} joints)")
    lg = resample(log, dt)
    n = len(lg.t)
    model = pin.Model(plant.model)
    model.armature[:] = 0.0
    if plant.params.gravity != "uncompensated":
        model.gravity.linear[:] = 0.0
    data = model.createData()
    act = plant.active
    nv = model.nv
    Mlink = np.empty((n, len(act), len(act)))
    rest = np.zeros((n, len(act)))
    q_full = np.array(plant.q0, float)
    v_full = np.zeros(nv)
    fid = plant.tool_frame_id
    for k in range(n):
        q_full[act] = lg.q[k]
        v_full[act] = lg.v[k]
        M = pin.crba(model, data, q_full)
        Mlink[k] = M[np.ix_(act, act)]
        rest[k] = pin.nonLinearEffects(model, data, q_full, v_full)[act]
        if lg.f is not None:
            if lg.f_kind == "wrench":
                J = pin.computeFrameJacobian(model, data, q_full, fid,
                                             pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
                rest[k] += (J.T @ lg.f[k])[act]
            else:
                rest[k] += lg.f[k]
    prior = {
        "rotor_inertia": np.array(plant.armature[act], float),
        "coulomb": np.array(plant.coulomb[act], float),
        "viscous": np.array(plant.viscous[act], float),
    }
    tau = np.array(lg.tau, float).reshape(n, -1)
    return Problem(preset, lg, True, Mlink, tau, rest, prior, float(plant.params.gear_ratio), dt)


def inputs(prob: Problem, delay: int) -> np.ndarray:
    """``u_k = τ_{k−d} − f_k − n_k``: the logged τ reaches the measurements ``d`` samples late."""
    tau = prob.tau if delay == 0 else np.vstack([np.repeat(prob.tau[:1], delay, 0),
                                                 prob.tau[:-delay]])
    return np.ascontiguousarray(tau - prob.rest)


@dataclasses.dataclass
class FitResult:
    names: list[str]
    joints: list[str]
    estimate: dict  # name -> (n,)
    sigma: dict
    prior: dict
    rms_prior: float
    rms_fit: float
    seconds: float
    n_windows: int
    window: float
    method: str
    arm: bool
    gear_ratio: float
    delay: int

    def table(self) -> str:
        units = UNITS_ARM if self.arm else UNITS_1DOF
        lines = [f"{'parameter':22s} {'joint':20s} {'prior':>12s} {'fitted':>12s} {'± 2σ':>12s}"]
        for name in self.names:
            for j, joint in enumerate(self.joints):
                pr, est, s = self.prior[name][j], self.estimate[name][j], self.sigma[name][j]
                if self.arm and name == "rotor_inertia":
                    g2 = self.gear_ratio**2
                    pr, est, s = pr / g2, est / g2, s / g2
                lines.append(f"{name + ' [' + units[name] + ']':22s} {joint:20s} {pr:12.5g} "
                             f"{est:12.5g} {2 * s:12.3g}")
        lines.append(f"residual RMS (normalised): prior {self.rms_prior:.4g}, fitted "
                     f"{self.rms_fit:.4g}; {self.n_windows} windows of {self.window:g} s; "
                     f"measurements lag τ by {self.delay} sample(s); "
                     f"σ by {self.method}; {self.seconds:.2f} s")
        return "\n".join(lines)


class _Residual:
    def __init__(self, prob: Problem, names: list[str], window: float, delay: int = 0,
                 sweeps: int = 30):
        from app.logs.fit_kernel import replay_windows

        self.kernel = replay_windows
        self.prob, self.names = prob, names
        lg = prob.log
        n_s = len(lg.t)
        self.W = W = max(2, int(round(window / prob.dt)))
        if W + 1 > n_s:
            raise LogError(f"{lg.source}: {lg.duration:.3g} s is shorter than one window "
                           f"({window:g} s)")
        self.all_starts = np.arange(0, n_s - W, W, dtype=np.int64)
        self.starts = self.all_starts
        self.q = np.ascontiguousarray(lg.q, dtype=float)
        self.v = np.ascontiguousarray(lg.v, dtype=float)
        self.Mlink = np.ascontiguousarray(prob.Mlink)
        self.u = inputs(prob, delay)
        self.sq = np.maximum(self.q.std(0), 1e-12)
        self.sv = np.maximum(self.v.std(0), 1e-12)
        self.sweeps = sweeps
        self.nj = self.q.shape[1]

    def set_windows(self, starts: np.ndarray) -> None:
        self.starts = np.ascontiguousarray(starts, dtype=np.int64)

    def vectors(self, theta: np.ndarray):
        vals = {k: v.copy() for k, v in self.prob.prior.items()}
        for i, name in enumerate(self.names):
            vals[name] = np.asarray(theta[i * self.nj:(i + 1) * self.nj], float)
        inertia = vals["rotor_inertia" if self.prob.arm else "mass"]
        return (np.ascontiguousarray(inertia), np.ascontiguousarray(vals["viscous"]),
                np.ascontiguousarray(vals["coulomb"]))

    def replay(self, theta: np.ndarray):
        A, D, Fc = self.vectors(theta)
        nw = len(self.starts)
        oq = np.empty((nw, self.W, self.nj))
        ov = np.empty((nw, self.W, self.nj))
        self.kernel(self.Mlink, self.u, self.q, self.v, self.starts, self.W, A, D, Fc,
                    self.prob.dt, self.sweeps, oq, ov)
        return oq, ov

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        oq, ov = self.replay(theta)
        idx = self.starts[:, None] + np.arange(1, self.W + 1)[None, :]
        rq = (oq - self.q[idx]) / self.sq
        rv = (ov - self.v[idx]) / self.sv
        return np.concatenate([rq.ravel(), rv.ravel()])


def window_covariance(J: np.ndarray, r: np.ndarray, n_windows: int, p: int) -> np.ndarray:
    """The sandwich ``(JᵀJ)⁻¹ (Σ_w g_w g_wᵀ) (JᵀJ)⁻¹ · G/(G−1)`` with ``g_w = J_wᵀ r_w`` summed
    over each window's rows (the residual's layout: positions of all windows, then their
    velocities): the covariance of the estimates when the residuals are correlated within a
    window but not across windows (cluster-robust, the G windows as clusters)."""
    half = r.size // 2
    rows = half // n_windows
    bread = np.linalg.pinv(J.T @ J)
    meat = np.zeros((p, p))
    for w in range(n_windows):
        sl = [slice(w * rows, (w + 1) * rows), slice(half + w * rows, half + (w + 1) * rows)]
        g = sum(J[s_].T @ r[s_] for s_ in sl)
        meat += np.outer(g, g)
    return bread @ meat @ bread * (n_windows / max(n_windows - 1, 1))


def fit(prob: Problem, names: list[str], window: float = 0.2, bootstrap: int = 0,
        seed: int = 0, delay: int | None = None) -> FitResult:
    """Fit ``names`` (see :func:`parse_params`) to the prepared log.

    ``delay``: samples by which the measurements lag the logged τ; None estimates it: 0, 1,
    ... :data:`MAX_DELAY` are fitted in turn on every eighth window (at most ~40 windows),
    each from the previous one's optimum, until the cost rises; the least cost's is kept
    (a lag that the model ignores reads as less damping: an impedance ``M s + c`` seen
    through ``e^{-sT}`` has the real part ``c − M ω² T``).
    """
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    nj = prob.tau.shape[1]
    theta0 = np.concatenate([prob.prior[n] for n in names])
    scale = np.where(theta0 > 0, theta0, 1.0)
    lo = np.concatenate([np.full(nj, 1e-6 * max(prob.prior[n].max(), 1.0) if n in
                                 ("mass", "rotor_inertia") else 0.0) for n in names])
    hi = np.full_like(theta0, np.inf)
    x0 = np.clip(theta0, lo + 1e-12, None)
    x_start = x0
    if delay is None:
        costs, sols = [], []
        for d in range(MAX_DELAY + 1):  # each trial starts where the previous one ended
            trial = _Residual(prob, names, window, d)
            trial.set_windows(trial.all_starts[:: max(8, len(trial.all_starts) // 40)])
            r = least_squares(trial, sols[-1] if sols else x0, bounds=(lo, hi),
                              x_scale=scale, method="trf")
            costs.append(r.cost)
            sols.append(r.x)
            if d and costs[-1] > costs[-2]:  # past the lag: the cost rises again
                break
        delay = int(np.argmin(costs))
        x_start = sols[delay]
    res_fn = _Residual(prob, names, window, delay)

    def solve(x_start, max_nfev=None):
        return least_squares(res_fn, x_start, bounds=(lo, hi), x_scale=scale, method="trf",
                             max_nfev=max_nfev)

    r0 = res_fn(x0)
    sol = solve(x_start)
    p = sol.x.size
    if bootstrap > 0:
        rng = np.random.default_rng(seed)
        draws = []
        for _ in range(bootstrap):
            res_fn.set_windows(np.sort(rng.choice(res_fn.all_starts, len(res_fn.all_starts))))
            draws.append(solve(sol.x, max_nfev=20 * (p + 1)).x)
        res_fn.set_windows(res_fn.all_starts)
        sig = np.std(np.array(draws), axis=0, ddof=1)
        method = f"bootstrap over windows ({bootstrap} refits)"
    else:
        cov = window_covariance(np.asarray(sol.jac), sol.fun, len(res_fn.starts), p)
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        method = "the Jacobian at the optimum, clustered by window"
    est = {n: sol.x[i * nj:(i + 1) * nj].copy() for i, n in enumerate(names)}
    sigma = {n: sig[i * nj:(i + 1) * nj].copy() for i, n in enumerate(names)}
    return FitResult(
        names=names,
        joints=list(prob.log.joint_names) or [f"j{i + 1}" for i in range(nj)],
        estimate=est,
        sigma=sigma,
        prior={n: prob.prior[n].copy() for n in names},
        rms_prior=float(np.sqrt(np.mean(r0**2))),
        rms_fit=float(np.sqrt(np.mean(sol.fun**2))),
        seconds=time.perf_counter() - t0,
        n_windows=len(res_fn.all_starts),
        window=res_fn.W * prob.dt,
        method=method,
        arm=prob.arm,
        gear_ratio=prob.gear_ratio,
        delay=delay,
    )


# ------------------------------------------------------------------------------ outputs


def fitted_plant(prob: Problem, result: FitResult) -> dict:
    """The preset's ``[plant]`` with the fitted values written in."""
    plant = dict(prob.preset.plant)
    if not prob.arm:
        for n in result.names:
            plant[n] = float(result.estimate[n][0])
        return plant
    for n in result.names:
        vals = result.estimate[n]
        if n == "rotor_inertia":
            vals = vals / result.gear_ratio**2
            plant.pop("armature", None)
        plant[n] = [float(x) for x in vals]
    return plant


def uncertainty_table(result: FitResult, margin: float = 0.0) -> dict[str, list[float]]:
    """``name -> [lo, hi]``: estimate ± max(2σ, ``margin`` · estimate) (1-DOF: absolute SI;
    arm: scales on the written values, the widest joint's)."""
    out = {}
    for n in result.names:
        est = result.estimate[n]
        s = np.maximum(result.sigma[n], 0.5 * margin * np.abs(est))
        if not result.arm:
            lo = float(est[0] - 2 * s[0])
            lo = max(lo, 0.0) if n != "mass" else max(lo, 1e-3 * float(est[0]))
            out[n] = [lo, float(est[0] + 2 * s[0])]
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = np.where(est > 0, 2 * s / est, 0.0)
            out[n] = [max(0.0, float(1 - rel.max())), float(1 + rel.max())]
    return out


def _toml_value(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def write_outputs(prob: Problem, result: FitResult, out: Path, figure: bool = True,
                  margin: float = 0.0) -> dict:
    """fitted.toml (+ [uncertainty]), fit.json, fit.png in ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    preset = prob.preset.replace(
        name=f"{prob.preset.name}-fitted",
        description=f"{prob.preset.name} with the plant fitted to {prob.log.source}",
        plant=fitted_plant(prob, result),
    )
    unc = uncertainty_table(result, margin)
    text = preset_to_toml(preset).rstrip("\n") + "\n\n"
    kind = "scales on the per-joint values above" if prob.arm else "absolute SI values"
    wide = f", at least ± {100 * margin:g} %" if margin else " (noise only, no model error)"
    text += (f"# fit of {prob.log.source}: estimate ± 2σ{wide}; {kind}; read by the robust "
             "tuner\n[uncertainty]\n")
    text += "".join(f"{n} = {_toml_value(v)}\n" for n, v in unc.items())
    paths = {"toml": out / "fitted.toml", "json": out / "fit.json"}
    paths["toml"].write_text(text)
    g2 = result.gear_ratio**2 if prob.arm else 1.0

    def si(n, a):
        return [float(x) / (g2 if n == "rotor_inertia" else 1.0) for x in a]

    doc = {
        "log": prob.log.source,
        "preset": prob.preset.name,
        "plant": "arm" if prob.arm else "joint1dof",
        "joints": result.joints,
        "params": result.names,
        "units": {n: (UNITS_ARM if prob.arm else UNITS_1DOF)[n] for n in result.names},
        "prior": {n: si(n, result.prior[n]) for n in result.names},
        "estimate": {n: si(n, result.estimate[n]) for n in result.names},
        "sigma": {n: si(n, result.sigma[n]) for n in result.names},
        "uncertainty": unc,
        "margin": margin,
        "rms_prior": result.rms_prior,
        "rms_fit": result.rms_fit,
        "windows": result.n_windows,
        "window_s": result.window,
        "sigma_method": result.method,
        "delay_samples": result.delay,
        "seconds": result.seconds,
    }
    paths["json"].write_text(json.dumps(doc, indent=2) + "\n")
    if figure:
        paths["png"] = out / "fit.png"
        _figure(prob, result, paths["png"])
    return paths


def _figure(prob: Problem, result: FitResult, path: Path, seconds: float = 4.0) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res_fn = _Residual(prob, result.names, result.window, result.delay)
    k_end = int(seconds / prob.dt)
    res_fn.set_windows(res_fn.all_starts[res_fn.all_starts + res_fn.W < k_end + 1])
    th_fit = np.concatenate([result.estimate[n] for n in result.names])
    th_pr = np.concatenate([result.prior[n] for n in result.names])
    q_fit, _ = res_fn.replay(th_fit)
    q_pr, _ = res_fn.replay(th_pr)
    t = prob.log.t - prob.log.t[0]
    nj = res_fn.nj
    fig, axes = plt.subplots(nj, 1, figsize=(9, 1.8 + 1.6 * nj), sharex=True, squeeze=False)
    unit = "rad" if prob.arm else "m"
    for j in range(nj):
        ax = axes[j, 0]
        for w, k0 in enumerate(res_fn.starts):
            tt = t[k0 + 1:k0 + res_fn.W + 1]
            q_log = prob.log.q[k0 + 1:k0 + res_fn.W + 1, j]
            ax.plot(tt, q_pr[w, :, j] - q_log, color="tab:red", lw=0.9,
                    label="prior plant" if w == 0 else None)
            ax.plot(tt, q_fit[w, :, j] - q_log, color="tab:blue", lw=0.9,
                    label="fitted plant" if w == 0 else None)
        ax.axhline(0.0, color="k", lw=0.8, label="log")
        ax.set_ylabel(f"{result.joints[j]} [{unit}]")
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[0, 0].set_title(f"{prob.log.source}: replay minus log, position, open loop from the "
                         f"log's state every {result.window:g} s")
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
