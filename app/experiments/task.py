"""Experiment IV's circle with the virtual object in task space (issue 10), beside exp4.

The hand of :mod:`app.experiments.exp4` (spring-damper, Table I gains and bounds on the
UR5) draws the same circle, but the virtual object is now the tool pose
(:class:`controllers.CartesianAdmittance`), mapped to ``q_d`` by the damped-least-squares IK
of :mod:`app.run.task_space`, and the six servos track ``q_d`` unchanged. The three servos
are PSMC2+AFF, PSMC+AFF and SPID+AFF. The joint-space run of exp4 is repeated in the same
call, so that the tables sit side by side, and so is the transpose-Jacobian form
(:mod:`app.run.task_jt`: the same object, servos on the Cartesian error, ``τ = s J(q)ᵀ w``
scaled to the joints' bound).

The object, :data:`TASK_OBJECT`, was chosen as the paper chose Table I's m and b: "as low
as the system did not exhibit vibratory or unstable behaviors", here for PSMC2+AFF. Keeping
the tool's orientation while the hand pulls the tool point round makes the weak joints 1-3
(F = 15, 25, 14 N·m on ~8 kg·m²) accelerate the whole arm. With (m_t, b_t) = (12 kg,
24 N·s/m) PSMC2+AFF follows the circle with its torques unsaturated most of the time;
(8, 15) or lighter, it loses the circle as the others do. The hand acts at the tool point
(no torque), so the rotational pair (0.5 kg·m², 0.5 N·m·s/rad, Table I's wrist values) only
matters through the IK's hold.

Metrics: exp4's (path RMS, peak and RMS ``‖f‖``, roughness, saturation per joint) plus the
tool's orientation drift (angle from its starting orientation, max and RMS, degrees) and,
for the task-space lanes, the fraction of samples in which the object was held (the IK
could not reach its pose).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np

from app.experiments import exp4
from app.experiments.common import (
    ExperimentResult,
    experiment_main,
    format_table,
    save_figure,
)
from app.run.arm_lanes import DT, run_arm
from app.run.loop import Trace
from app.run.task_ik import IKParams
from app.run.task_jt import make_jt_lane
from app.run.task_space import TaskObject, make_task_lanes, orientation_drift
from plants.arm import Arm

NAME = "task"
VARIANTS = exp4.VARIANTS
DEFAULT_DURATION = exp4.DEFAULT_DURATION
QUICK_DURATION = exp4.QUICK_DURATION

#: The task-space virtual object of this experiment (module docstring).
TASK_OBJECT = TaskObject(m_t=12.0, b_t=24.0, m_r=0.5, b_r=0.5)
GROUPS = ("circle", "circle_joint_space", "circle_transpose_jacobian")


def lane_q(tr: Trace, lane) -> np.ndarray:
    """Joint angles of a trace: ``p`` in joint space; the transpose-Jacobian lanes record
    the tool's 6 coordinates as ``p`` and keep q in ``lane.q_log``."""
    log = getattr(lane, "q_log", None)
    return tr.p if log is None else np.array(log[-len(tr.t):])


def drift_metrics(tr: Trace, arm, t0: float, q: np.ndarray | None = None) -> dict:
    """Orientation drift of the tool [deg] over ``t >= t0`` (from its orientation at t = 0);
    ``q`` the joint angles per sample (default ``tr.p``)."""
    every = 10  # 100 Hz is plenty for a drift
    q = (tr.p if q is None else q)[::every]
    angle = np.degrees(orientation_drift(arm, None, q))
    sel = tr.t[::every] >= t0
    return {"drift_max_deg": float(angle[sel].max()),
            "drift_rms_deg": float(np.sqrt(np.mean(angle[sel] ** 2)))}


def run(duration: float = DEFAULT_DURATION, quick: bool = False, progress: bool = True,
        setup: exp4.Exp4Setup | None = None, task_object: TaskObject | None = None,
        ik: IKParams | None = None, variants: Sequence[str] = VARIANTS,
        joint_space: bool = True, transpose_jacobian: bool = True) -> ExperimentResult:
    """The formulations drawing the circle; return traces, metrics and the tables."""
    setup = setup or exp4.exp4_setup()
    obj = task_object or TASK_OBJECT
    if quick:
        duration = min(duration, QUICK_DURATION)
    circle = setup.circle
    task_lanes = make_task_lanes(variants, setup.gains, obj, arm_params=setup.arm_params,
                                 hand=setup.hand, ik=ik, dt=DT)
    joint_lanes = setup.lanes(variants) if joint_space else []
    F = np.broadcast_to(np.asarray(setup.gains.F, float), (6,))
    jt_lanes = [make_jt_lane(v, F, obj, arm_params=setup.arm_params, hand=setup.hand, dt=DT)
                for v in variants] if transpose_jacobian else []
    traces = run_arm([*task_lanes, *joint_lanes, *jt_lanes], duration, DT, hand_motion=circle,
                     progress="task" if progress else False)
    t0 = min(setup.fade_in, 0.5 * duration)
    n1, n2 = len(task_lanes), len(task_lanes) + len(joint_lanes)
    groups = {"circle": (traces[:n1], task_lanes)}
    if joint_space:
        groups["circle_joint_space"] = (traces[n1:n2], joint_lanes)
    if transpose_jacobian:
        for tr, lane in zip(traces[n2:], jt_lanes):  # the joints' bound (the axes' F is
            tr.saturated[:] = np.abs(tr.tau) >= F * (1 - 1e-9)  # left unbinding)
            tr.extra["q"] = lane_q(tr, lane)
        groups["circle_transpose_jacobian"] = (traces[n2:], jt_lanes)
    metrics: dict = {}
    for group, (trs, lanes) in groups.items():
        metrics[group] = {}
        for tr, lane in zip(trs, lanes):
            m = exp4.lane_metrics(tr, circle, t0)
            m.update(drift_metrics(tr, lane.plant, t0, q=lane_q(tr, lane)))
            if group == "circle":
                m["held"] = lane.hold_count / len(tr.t)
            metrics[group][tr.name] = m
    cols = [("path_rms", "path RMS [m]", ".4f"), ("f_peak", "peak|f| [N]", ".1f"),
            ("f_rms", "RMS|f| [N]", ".1f"), ("f_roughness", "RMS d|f|/dt", ".0f"),
            ("drift_max_deg", "drift max [°]", ".1f"), ("drift_rms_deg", "drift RMS [°]", ".1f")]
    cols += [(f"sat_j{j}", f"sat j{j}", ".2f") for j in range(1, 7)]
    head = f"circle r = {setup.radius} m, T = {setup.period} s, after t = {t0:g} s"
    table = format_table(f"Task-space virtual object (m_t {obj.m_t}, b_t {obj.b_t}, m_r "
                         f"{obj.m_r}, b_r {obj.b_r}): {head}", metrics["circle"],
                         cols + [("held", "held", ".2f")])
    if joint_space:
        table += "\n\n" + format_table(f"Joint-space virtual object (exp4, Table I m, b): {head}",
                                       metrics["circle_joint_space"], cols)
    if transpose_jacobian:
        table += "\n\n" + format_table(
            f"Task-space virtual object, transpose-Jacobian servos (app.run.task_jt): {head}",
            metrics["circle_transpose_jacobian"], cols)
    g = setup.gains
    p = ik or IKParams()
    params = {
        "robot": setup.arm_params.robot, "duration": duration, "dt": DT,
        "gains": {k: np.asarray(v).tolist() for k, v in g.as_dict().items()},
        "task_object": {"m_t": np.asarray(obj.m_t).tolist(), "b_t": np.asarray(obj.b_t).tolist(),
                        "m_r": np.asarray(obj.m_r).tolist(), "b_r": np.asarray(obj.b_r).tolist(),
                        "grasp_offset": list(obj.grasp_offset)},
        "ik": dataclasses.asdict(p),
        "virtual_object": {"m": np.asarray(setup.virtual_object[0]).tolist(),
                           "b": np.asarray(setup.virtual_object[1]).tolist()},
        "hand": dataclasses.asdict(setup.hand),
        "circle": {"center": list(circle.center), "radius": setup.radius,
                   "period": setup.period, "normal": list(circle.normal), "fade_in": setup.fade_in},
        "metrics_from_t": t0, "adaptation": exp4.ADAPTATION,
        "groups": {"circle": "task-space virtual object, IK",
                   "circle_joint_space": "joint-space virtual object (exp4)",
                   "circle_transpose_jacobian": "task-space virtual object, transpose Jacobian"},
    }
    return ExperimentResult(name=NAME, traces={k: v[0] for k, v in groups.items()},
                            metrics=metrics, params=params, table=table)


def plot(result: ExperimentResult, path: Path) -> None:
    """Per scheme: tool paths of both formulations, ‖f‖, the orientation drift, τ2."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    circ = result.params["circle"]
    task = result.traces["circle"]
    joint = {tr.name: tr for tr in result.traces.get("circle_joint_space", [])}
    jt = {tr.name: tr for tr in result.traces.get("circle_transpose_jacobian", [])}
    n = len(task)
    fig = plt.figure(figsize=(4.4 * n, 10.5))
    gs = fig.add_gridspec(4, n, height_ratios=[2.6, 1, 1, 1], hspace=0.5, wspace=0.3)
    ring = exp4.ring_points(circ)
    t0 = result.params["metrics_from_t"]
    arm = Arm()
    styles = (("task space, IK", "k", "-"), ("joint space", "tab:blue", "--"),
              ("task space, Jᵀ", "tab:orange", ":"))
    for i, tr in enumerate(task):
        pair = [(tr, styles[0])] + ([(joint[tr.name], styles[1])] if tr.name in joint else []) \
            + ([(jt[tr.name], styles[2])] if tr.name in jt else [])
        ax = fig.add_subplot(gs[0, i], projection="3d")
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color="0.75", lw=2, label="hand circle")
        for t, (label, color, ls) in pair:
            sel = t.t >= t0
            x = t.extra["x"][sel]
            ax.plot(x[:, 0], x[:, 1], x[:, 2], color=color, ls=ls, lw=0.8, label=label)
        span = circ["radius"] * 1.8
        cx, cy, cz = circ["center"]
        ax.set_xlim(cx - span, cx + span)
        ax.set_ylim(cy - span, cy + span)
        ax.set_zlim(cz - span, cz + span)
        ax.set_title(tr.name)
        if i == 0:
            ax.legend(fontsize=6, loc="upper left")
        m = result.metrics["circle"][tr.name]
        axf = fig.add_subplot(gs[1, i])
        axd = fig.add_subplot(gs[2, i])
        axt = fig.add_subplot(gs[3, i])
        F = np.asarray(result.params["gains"]["F"], float).reshape(-1)
        for t, (label, color, ls) in pair:
            axf.plot(t.t, np.linalg.norm(t.extra["f_sensor"], axis=1), color=color, ls=ls,
                     lw=0.6, label=label)
            ang = np.degrees(orientation_drift(arm, None, t.extra.get("q", t.p)[::10]))
            axd.plot(t.t[::10], ang, color=color, ls=ls, lw=0.8)
            axt.plot(t.t, t.tau[:, 1], color=color, ls=ls, lw=0.5)
        axf.set_ylabel("‖f‖ [N]", fontsize=8)
        axf.set_title(f"task space: path RMS {m['path_rms'] * 1000:.0f} mm, peak ‖f‖ "
                      f"{m['f_peak']:.0f} N, drift ≤ {m['drift_max_deg']:.1f}°", fontsize=7)
        axd.set_ylabel("orientation drift [°]", fontsize=8)
        Fj = F[1] if F.size > 1 else F[0]
        axt.axhline(Fj, color="0.8", lw=0.6, ls=":")
        axt.axhline(-Fj, color="0.8", lw=0.6, ls=":")
        axt.set_ylim(-1.15 * Fj, 1.15 * Fj)
        axt.set_ylabel("τ2 [N·m]", fontsize=8)
        axt.set_xlabel("t [s]", fontsize=8)
    save_figure(fig, path, "Exp. IV's circle: task-space virtual object with IK (solid) or "
                "transpose-Jacobian servos (dotted), joint-space virtual object (dashed), UR5",
                tick_size=7)


main = experiment_main(NAME, "Exp. IV's circle with a task-space virtual object and IK, beside "
                       "the joint-space one (PSMC2+AFF, PSMC+AFF, SPID+AFF)", DEFAULT_DURATION,
                       run, plot)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

__all__ = ["GROUPS", "TASK_OBJECT", "VARIANTS", "drift_metrics", "main", "plot", "run"]
