"""Task-space section of ``psmc-tuner bench`` (issue 10), registered with :func:`register`.

Rows (CPU time of the bench thread, best of interleaved rounds), all on the UR5 in the
middle of Experiment IV's circle (PSMC2+AFF, Table I gains, torques saturating):

* one bare ``pinocchio.aba`` call;
* the joint-space closed-loop step (:class:`app.run.arm_lanes.ArmLane`, the arm section's
  row, measured again here so the ratio is taken in one run);
* the task-space closed-loop step (:class:`app.run.task_space.TaskSpaceLane`: Cartesian
  virtual object, one damped-least-squares IK step, the six servos, the arm), and its ratio
  to the joint-space step (target ≤ 2×) and to aba;
* the transpose-Jacobian form's closed-loop step (:mod:`app.run.task_jt`, numpy +
  pinocchio, not compiled);
* one IK step alone: compiled (:func:`app.run.task_kernel.ik_step`), the numpy + pinocchio
  reference (:class:`app.run.task_ik.DifferentialIK`) and pink's QP differential IK
  (``pin-pink``, quadprog) on the same pose error, for scale.
"""

from __future__ import annotations

import warnings

import numpy as np

from app.bench.arm_loops import aba_loop, step_loop, warm_on_circle
from app.bench.runner import BenchContext, Row, register

TASK_RATIO_MAX = 2.0
SECTION = "task space (UR5, issue 10)"


def _lanes():
    from app.experiments.exp4 import exp4_setup
    from app.run.task_space import make_task_lane

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Table I's J > H²/4
        setup = exp4_setup()
        (joint,) = setup.lanes(("psmc2+aff",))
        task = make_task_lane("psmc2+aff", setup.gains, None, arm_params=setup.arm_params,
                              hand=setup.hand)
    return setup, joint, task


@register
def task_section(ctx: BenchContext) -> list[Row]:
    """aba, the joint-space and the task-space closed-loop step, one IK step three ways."""
    import pinocchio as pin

    from app.run import task_kernel as tk

    setup, joint, task = _lanes()
    circle = setup.circle
    warm = max(10, int(2500 * min(1.0, ctx.scale)))
    t_now = warm_on_circle((joint, task), circle, warm)
    arm = task.plant
    model = arm.model
    aba = aba_loop(arm)
    joint_step = step_loop(joint, t_now)
    task_step = step_loop(task, t_now)

    # one IK step toward a pose 1 mm / 1 mrad away, from the task lane's current q_d
    ik = task.ik
    q_d = task.q_d.copy()
    x, R = ik.pose(q_d)
    xt = x + np.array([1e-3, -5e-4, 5e-4])
    Rt = pin.exp3(np.array([1e-3, 0.0, -1e-3])) @ R
    TP = task.TP.copy()
    JL = task.JL.copy()
    TS = np.zeros(tk.N_TS)
    PQ0, JQ0 = np.zeros(12), np.zeros((6, arm.nv))
    tk.pose_jacobian(arm.buffers.KIN, arm.buffers.FP, q_d, PQ0[:3], PQ0[3:].reshape(3, 3), JQ0)

    def ik_compiled(n):
        for _ in range(n):
            QD, PQ, JQ = q_d.copy(), PQ0.copy(), JQ0.copy()
            tk.ik_step(arm.buffers.KIN, arm.buffers.FP, TP, JL, TS, QD, PQ, JQ, xt, Rt)

    def ik_reference(n):
        for _ in range(n):
            ik.step(q_d, xt, Rt)

    from app.experiments.exp4 import F_UR5
    from app.run.task_jt import make_jt_lane
    from app.run.task_space import TaskObject

    jt = make_jt_lane("psmc2+aff", F_UR5, TaskObject(12.0, 24.0, 0.5, 0.5),
                      arm_params=setup.arm_params, hand=setup.hand)
    for k in range(warm):
        jt.plant.hand_target = circle.target(k * 1e-3)
        jt.step(k * 1e-3)

    jt_step = step_loop(jt, t_now)

    loops = {"aba": aba, "joint": joint_step, "task": task_step, "jt": jt_step,
             "ik": ik_compiled, "ik_ref": ik_reference}
    try:
        import pink
        from pink.tasks import FrameTask

        frame_task = FrameTask(arm.tool_frame, position_cost=1.0, orientation_cost=1.0)
        frame_task.set_target(pin.SE3(Rt, xt))
        pink_data = model.createData()

        def ik_pink(n):
            for _ in range(n):
                conf = pink.Configuration(model, pink_data, q_d)
                pink.solve_ik(conf, [frame_task], 1e-3, solver="quadprog", damping=1e-12)

        loops["pink"] = ik_pink
    except ImportError:
        pink = None
    per = ctx.per_step_many(loops, ctx.steps(3000))
    ratio = per["task"] / per["joint"]
    ctx.figures["task.step_s"] = per["task"]
    ctx.figures["task.joint_step_s"] = per["joint"]

    def us(s):
        return s * 1e6

    rows = [
        Row(SECTION, "bare pinocchio.aba", us(per["aba"]), "µs/call"),
        Row(SECTION, "joint-space closed-loop step", us(per["joint"]), "µs/step", None, "", "",
            f"{per['joint'] / per['aba']:.1f}x aba"),
        Row(SECTION, "task-space closed-loop step", us(per["task"]), "µs/step", None,
            f"<= {TASK_RATIO_MAX:g}x joint step",
            "PASS" if ratio <= TASK_RATIO_MAX else "MISS",
            f"{ratio:.2f}x joint-space step, {per['task'] / per['aba']:.1f}x aba"),
        Row(SECTION, "transpose-Jacobian closed-loop step", us(per["jt"]), "µs/step", None,
            "", "", f"{per['jt'] / per['joint']:.1f}x joint-space step (numpy, not compiled)"),
        Row(SECTION, "  one IK step, compiled", us(per["ik"]), "µs/step", None, "", "",
            "ik_step: error, DLS (inverse iteration for σ_min), limits, FK + J at q_d"),
        Row(SECTION, "  one IK step, numpy + pinocchio", us(per["ik_ref"]), "µs/step", None,
            "", "", "the reference DifferentialIK.step (SVD)"),
    ]
    if "pink" in per:
        rows.append(Row(SECTION, "  one IK step, pink (QP, quadprog)", us(per["pink"]),
                        "µs/step", None, "", "",
                        f"pin-pink {getattr(pink, '__version__', '?')}, for scale"))
    else:
        rows.append(Row(SECTION, "  one IK step, pink", None, "", status="n/a",
                        note="pin-pink is not installed (pip install 'psmc-tuner[test]')"))
    return rows
