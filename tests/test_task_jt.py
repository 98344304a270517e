"""The transpose-Jacobian form (app.run.task_jt): Cartesian servos, τ = s Jᵀ w."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from app.experiments.exp4 import F_UR5, circle_distance, exp4_setup
from app.run.arm_lanes import run_arm
from app.run.task_jt import AxisServos, make_jt_lane, task_gains
from app.run.task_space import TaskObject
from controllers import make_controller

RNG = np.random.default_rng(11)


def _inputs(n=1500):
    """Smooth p_d and e sequences per axis, large enough to saturate a small bound."""
    t = np.arange(n) * 1e-3
    p_d = 0.05 * np.sin(np.outer(t, [3.0, 5.0, 2.0, 4.0, 1.0, 6.0]))
    e = 1e-3 * np.cos(np.outer(t, [7.0, 2.0, 3.0, 5.0, 4.0, 1.0])) + 0.002 * (t[:, None] > 0.5)
    return p_d, e


def _axes_and_servo(variant, g, p_d, e):
    """AxisServos around the controllers' servo of ``variant`` and a second such servo alone,
    both reset at the inputs' first sample."""
    axes = AxisServos(make_controller(variant, g, 1e-3, 6))
    ref = make_controller(variant, g, 1e-3, 6)
    axes.reset(p_d[0], p_d[0] - e[0])
    ref.reset(p_d[0], p_d[0] - e[0])
    return axes, ref


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc+aff", "spid+aff"])
def test_axis_servos_with_full_force_are_the_controllers_servos(variant):
    g = task_gains()
    p_d, e = _inputs()
    axes, ref = _axes_and_servo(variant, g, p_d, e)
    for k in range(len(p_d)):
        w = axes.command(p_d[k], e[k])
        axes.commit(w)
        np.testing.assert_allclose(w, ref.step(p_d[k], p_d[k] - e[k]), rtol=1e-10, atol=1e-6)


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc+aff", "spid+aff"])
def test_scaled_axes_behave_as_if_bounded_at_the_applied_force(variant):
    """With s < 1 every axis is the controllers' servo whose bound at that sample is
    s |τ*_i| (a live retune of F, which (36) reads only in (36d))."""
    g = task_gains()
    p_d, e = _inputs()
    axes, ref = _axes_and_servo(variant, g, p_d, e)
    scaled = 0
    for k in range(len(p_d)):
        w = axes.command(p_d[k], e[k])
        s = 1.0 if k < 100 else float(RNG.uniform(0.2, 1.0))
        applied = s * w
        axes.commit(applied)
        bound = np.maximum(np.abs(applied), 1e-300)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref.gains = g.replace(F=bound * (1 + 1e-12))
        np.testing.assert_allclose(ref.step(p_d[k], p_d[k] - e[k]), applied, rtol=1e-9,
                                   atol=1e-6)
        scaled += s < 1
    assert scaled > 1000


@pytest.fixture(scope="module")
def circle_run():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        setup = exp4_setup()
    lane = make_jt_lane("psmc2+aff", F_UR5, TaskObject(12.0, 24.0, 0.5, 0.5),
                        arm_params=setup.arm_params, hand=setup.hand)
    scales, dirs = [], []
    circle = setup.circle
    lane.reset()
    for k in range(4000):
        lane.plant.hand_target = circle.target(k * 1e-3)
        smp = lane.step(k * 1e-3)
        scales.append(lane.scale)
        ideal = lane.jacobian.T @ lane.wrench
        dirs.append(np.max(np.abs(smp.tau - ideal)))
        assert np.all(np.abs(smp.tau) <= np.asarray(F_UR5) * (1 + 1e-12))
    return lane, np.array(scales), np.array(dirs), setup


def test_joint_bound_is_kept_by_scaling_the_whole_torque(circle_run):
    lane, scales, dirs, _ = circle_run
    assert (scales < 1).sum() > 50  # the bound was reached
    assert np.max(dirs) < 1e-9  # τ = Jᵀ (s w): the applied wrench keeps its direction


def test_psmc2_follows_the_circle_in_the_transpose_jacobian_form(circle_run):
    lane, _, _, setup = circle_run
    circle = setup.circle
    x = lane.plant.tool_position()

    assert circle_distance(x[None], circle)[0] < 0.03


def test_run_arm_steps_the_lane_and_it_needs_the_joint_bound():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        setup = exp4_setup()
    lane = make_jt_lane("spid+aff", F_UR5, TaskObject(), arm_params=setup.arm_params)
    (tr,) = run_arm([lane], 0.2)
    assert tr.p.shape == (200, 6) and np.all(tr.tau == 0.0)
    lane.F_joint = None
    with pytest.raises(RuntimeError, match="F_joint"):
        lane.step(0.0)
