"""app/run/control_laws_jit.py: each compiled law equals controllers/ to the bit, and no other
compiled module writes a law out again.

The helpers are called directly (numba dispatch from Python) on seeded random gains and
inputs that both saturate and do not, next to the controllers' own ``step_scalar`` fed the
same inputs; every output and every state value must have the same bits. The arm's kernels
(joint space, task space, the transpose-Jacobian axes) call them per joint: their τ, σ, τ*,
saturation and state over a dragged run equal controllers' 6-DOF servo to the bit too.
"""

from __future__ import annotations

import ast
import math
import random
import struct
from pathlib import Path

import numpy as np
import pytest

from app.run import control_laws_jit as laws
from app.run.arm_lanes import make_arm_lane
from app.run.task_jt import AxisServos
from app.run.task_space import make_task_lane
from controllers import VARIANTS, Admittance, CartesianAdmittance, Gains, make_controller
from plants import arm_physics

ROOT = Path(__file__).resolve().parents[1]
DT = 1e-3
PSMC_FAMILY = [v for v in VARIANTS if v.startswith("psmc")]
SPID_FAMILY = [v for v in VARIANTS if v.startswith("spid")]


def bits(x: float) -> bytes:
    """The float's 8 bytes: -0.0 differs from 0.0, every NaN equals itself."""
    return struct.pack("<d", float(x))


def _random_gains(rng: random.Random) -> Gains:
    """Gains around the paper's Sec. V-A, each scaled by up to 10x either way (J below H²/4,
    the overdamped return of Sec. III-D)."""
    def scale(x):
        return x * 10.0 ** rng.uniform(-1.0, 1.0)

    H = scale(0.4)
    return Gains(K=scale(60000.0), B=scale(1000.0), L=scale(90000.0), M=scale(10.0),
                 H=H, J=rng.uniform(0.05, 0.25) * H * H, F=scale(20.0))


def _inputs(rng: random.Random, n: int) -> list[tuple[float, float]]:
    """(p_d, p) pairs: small tracking errors, and every so often a 2 mm step of p_d that p
    follows within a few samples (the servo saturates for a while after each)."""
    out, p_d, p = [], 0.0, 0.0
    for _ in range(n):
        p_d += rng.gauss(0.0, 1e-6) + (rng.choice((-2e-3, 2e-3)) if rng.random() < 0.03 else 0.0)
        p += 0.3 * (p_d - p) + rng.gauss(0.0, 1e-7)
        out.append((p_d, p))
    return out


@pytest.mark.parametrize("variant", PSMC_FAMILY)
@pytest.mark.parametrize("seed", range(4))
def test_psmc2_step_equals_step_scalar_to_the_bit(variant, seed):
    rng = random.Random(seed)
    ctrl = make_controller(variant, _random_gains(rng), DT, 1)
    seq = _inputs(rng, 400)
    ctrl.reset([seq[0][0]], [seq[0][1] + rng.uniform(-1e-3, 1e-3)])
    coef = ctrl.scalar_coefficients
    F = coef[10]
    a1, a2, a3, pd1, pd2, e1, e2 = ctrl.scalar_state
    saturated = free = 0
    for p_d, p in seq:
        tau_ref = ctrl.step_scalar(p_d, p)
        e = p_d - p
        tau, a, sigma, tau_star = laws.psmc2_step(*coef, ctrl.T2, a1, a2, a3, pd1, pd2, e1, e2,
                                                  p_d, e)
        a1, a2, a3, pd1, pd2, e1, e2 = a, a1, a2, p_d, pd1, e, e1
        assert bits(tau) == bits(tau_ref)
        assert bits(sigma) == bits(ctrl.sigma_scalar)
        assert [bits(x) for x in (a1, a2, a3, pd1, pd2, e1, e2)] == [
            bits(x) for x in ctrl.scalar_state]
        assert abs(tau) <= F
        if abs(tau_star) > F:
            saturated += 1
            assert tau == math.copysign(F, tau_star)
        else:
            free += 1
            assert bits(tau) == bits(tau_star)
    assert saturated > 5 and free > 5  # both branches of (36d) were compared


@pytest.mark.parametrize("variant", SPID_FAMILY)
@pytest.mark.parametrize("seed", range(4))
def test_spid_step_equals_step_scalar_to_the_bit(variant, seed):
    rng = random.Random(100 + seed)
    ctrl = make_controller(variant, _random_gains(rng), DT, 1)
    seq = _inputs(rng, 400)
    ctrl.reset([seq[0][0]], [seq[0][1]])
    coef = ctrl.scalar_coefficients
    F = coef[4]
    pd1, pd2, e1, integral = ctrl.scalar_state
    saturated = free = 0
    for p_d, p in seq:
        tau_ref = ctrl.step_scalar(p_d, p)
        e = p_d - p
        tau, integral, tau_star = laws.spid_step(*coef, ctrl.dt, pd1, pd2, e1, integral, p_d, e)
        pd1, pd2, e1 = p_d, pd1, e
        assert bits(tau) == bits(tau_ref)
        assert [bits(x) for x in (pd1, pd2, e1, integral)] == [bits(x) for x in ctrl.scalar_state]
        saturated += abs(tau_star) > F
        free += abs(tau_star) <= F
    assert saturated > 5 and free > 5


def test_saturate_is_the_clip_of_36d_on_edge_values():
    """F sat(τ*/F) against numpy's clip of controllers' array step, bit for bit, on zeros of
    both signs, the bound itself, infinities and NaN."""
    xs = [0.0, -0.0, 1.0, -1.0, 20.0, -20.0, 20.000000000000004, -19.999999999999996, 1e300,
          -1e300, math.inf, -math.inf, 5e-324]
    for F in (20.0, 1e-3, math.inf):
        for x in xs:
            assert bits(laws.saturate(x, F)) == bits(np.minimum(np.maximum(x, -F), F)), (x, F)
    assert math.isnan(laws.saturate(math.nan, 20.0))  # no guard: NaN passes, as in controllers


def test_psmc2_step_passes_a_non_finite_error_on_as_step_scalar_does():
    ctrl = make_controller("psmc2+aff", Gains(**_paper()), DT, 1)
    ctrl.reset([0.0], [0.0])
    coef, state = ctrl.scalar_coefficients, list(ctrl.scalar_state)
    for bad in (math.inf, -math.inf, math.nan):
        ctrl.scalar_state = state
        tau_ref = ctrl.step_scalar(bad, 0.0)
        tau = laws.psmc2_step(*coef, ctrl.T2, *state, bad, bad)[0]
        assert bits(tau) == bits(tau_ref) or (math.isnan(tau) and math.isnan(tau_ref))


def _paper() -> dict:
    return dict(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=20.0)


@pytest.mark.parametrize("seed", range(3))
def test_virtual_object_equals_admittance_step_scalar(seed):
    rng = random.Random(200 + seed)
    adm = Admittance(m=10.0 ** rng.uniform(-1, 1), b=10.0 ** rng.uniform(-1, 2), dt=DT, dof=1)
    adm.reset([rng.uniform(-1.0, 1.0)], rng.uniform(-0.1, 0.1))
    c_a, c_b = adm.scalar_coefficients
    p_d, v_d = adm.scalar_state
    for _ in range(300):
        f, f_d = rng.gauss(0.0, 10.0), rng.gauss(0.0, 5.0)
        ref = adm.step_scalar(f, f_d)
        p_d, v_d = laws.virtual_object(c_a, c_b, adm.dt, p_d, v_d, f, f_d)
        assert bits(p_d) == bits(ref)
        assert [bits(p_d), bits(v_d)] == [bits(x) for x in adm.scalar_state]


@pytest.mark.parametrize("seed", range(3))
def test_virtual_object_limited_equals_admittance_with_limits(seed):
    rng = random.Random(300 + seed)
    adm = Admittance(m=0.5, b=0.5, dt=DT, dof=1)
    adm.reset([0.0])
    lo, hi, vm = -0.02, 0.03, 0.5
    adm.set_limits(lower=lo, upper=hi, v_max=vm)
    c_a, c_b = adm.scalar_coefficients
    p_d, v_d = adm.scalar_state
    at_stop = at_speed = 0
    for k in range(2000):
        f = 40.0 * math.sin(k / 150.0) + rng.gauss(0.0, 2.0)
        ref = adm.step_scalar(f, 0.0)
        p_d, v_d = laws.virtual_object_limited(c_a, c_b, adm.dt, vm, lo, hi, p_d, v_d, f, 0.0)
        assert [bits(p_d), bits(v_d)] == [bits(x) for x in adm.scalar_state]
        assert bits(p_d) == bits(ref)
        at_stop += p_d in (lo, hi)
        at_speed += abs(v_d) == vm
    assert at_stop > 10 and at_speed > 10  # both limits were met and compared


def test_virtual_object_velocity_is_cartesian_admittance_40a():
    rng = np.random.default_rng(7)
    adm = CartesianAdmittance(m_t=2.0, b_t=30.0, m_r=0.1, b_r=1.5, dt=DT)
    adm.reset(np.zeros(3), np.eye(3))
    c_a, c_b = adm.coefficient_arrays
    v = np.concatenate([adm.v_d, adm.w_d])
    for _ in range(50):
        f, fd, n, nd = (rng.normal(size=3) for _ in range(4))
        adm.step(f, fd, n, nd)
        u, ud = np.concatenate([f, n]), np.concatenate([fd, nd])
        v = np.array([laws.virtual_object_velocity(c_a[i], c_b[i], v[i], u[i], ud[i])
                      for i in range(6)])
        assert v.tobytes() == np.concatenate([adm.v_d, adm.w_d]).tobytes()


# -- no compiled copy elsewhere ----------------------------------------------------------------

def _second_differences(tree: ast.AST) -> list[int]:
    """Lines of ``x - 2.0 * y + z`` (∇² of (36a), (36b) and (7)), whatever the names."""
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add)
                and isinstance(node.left, ast.BinOp) and isinstance(node.left.op, ast.Sub)
                and isinstance(node.left.right, ast.BinOp)
                and isinstance(node.left.right.op, ast.Mult)
                and any(isinstance(s, ast.Constant) and s.value == 2
                        for s in (node.left.right.left, node.left.right.right))):
            found.append(node.lineno)
    return found


def _clamps(tree: ast.AST) -> list[int]:
    """Lines of a two-sided clip: ``a if x > a else (b if x < b else x)`` or ``min(max(..))``."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.IfExp) and isinstance(node.orelse, ast.IfExp):
            tests = (node.test, node.orelse.test)
            if all(isinstance(t, ast.Compare) and len(t.ops) == 1
                   and isinstance(t.ops[0], (ast.Gt, ast.Lt)) for t in tests):
                found.append(node.lineno)
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("min", "max") and node.args
                and isinstance(node.args[0], ast.Call) and isinstance(node.args[0].func, ast.Name)
                and {node.func.id, node.args[0].func.id} == {"min", "max"}):
            found.append(node.lineno)
    return found


#: Two-sided clips in compiled code that are not a control law, each written once:
#: (file, function) -> why.
CLAMPS_ALLOWED = {
    ("plants/joint1dof_laws.py", "hand_force"): "the hand's force cap, a plant law",
    ("plants/arm_friction_kernel.py", "solve_friction"): "friction impulse box, a plant law",
    ("app/run/task_kernel.py", "ik_step"): "the IK step's joint-limit box, not a servo law",
}

LAW_MODULE = "app/run/control_laws_jit.py"


def _compiled_modules() -> list[Path]:
    return sorted(p for d in ("app", "plants") for p in (ROOT / d).rglob("*.py")
                  if "njit" in p.read_text(encoding="utf-8"))


def _functions(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            yield node


def _law_sites(path: Path) -> list[tuple[str, int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    rel = path.relative_to(ROOT).as_posix()
    sites = []
    for fn in _functions(tree):
        for line in _second_differences(fn):
            sites.append((fn.name, line, "second difference"))
        if (rel, fn.name) not in CLAMPS_ALLOWED:
            sites.extend((fn.name, line, "clip") for line in _clamps(fn))
    return sorted(set(sites))


def test_the_detector_finds_the_laws_in_their_module_and_in_an_old_copy():
    own = {name for name, _, _ in _law_sites(ROOT / LAW_MODULE)}
    assert {"saturate", "psmc2_command", "spid_step"} <= own
    old_copy = ast.parse(  # app/run/batch1dof.py's _lane before the helpers
        "def _lane():\n"
        "    tau_f = M_T2 * (p_d - 2.0 * pd1 + pd2)\n"
        "    tau = F if tau_star > F else (mF if tau_star < mF else tau_star)\n")
    assert _second_differences(old_copy) == [2] and _clamps(old_copy) == [3]


def test_no_compiled_module_but_the_helpers_writes_a_law_out():
    modules = _compiled_modules()
    assert ROOT / LAW_MODULE in modules and len(modules) > 5
    for rel, fn in CLAMPS_ALLOWED:  # each exception still names a real clip
        tree = ast.parse((ROOT / rel).read_text(encoding="utf-8"))
        assert any(f.name == fn and _clamps(f) for f in _functions(tree)), (rel, fn)
    copies = {p.relative_to(ROOT).as_posix(): _law_sites(p) for p in modules
              if p != ROOT / LAW_MODULE}
    assert {k: v for k, v in copies.items() if v} == {}


#: Python functions outside controllers/ that may write (36) out, each with its reason.
PYTHON_COPIES_ALLOWED = {
    ("app/bench/core.py", "_floor_loop"): "the bench's floor: (36) with no objects, by design",
}


def test_no_runner_in_python_writes_the_law_out_either():
    """The runners call controllers/ or the compiled helpers: no module of app/ or plants/
    (compiled or not) has (36)'s second difference, but the helpers and the bench's floor."""
    found = {}
    for path in sorted(p for d in ("app", "plants") for p in (ROOT / d).rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel == LAW_MODULE:
            continue
        for fn in _functions(ast.parse(path.read_text(encoding="utf-8"))):
            if _second_differences(fn) and (rel, fn.name) not in PYTHON_COPIES_ALLOWED:
                found.setdefault(rel, []).append(fn.name)
    assert found == {}
    for rel, fn in PYTHON_COPIES_ALLOWED:  # each exception is still there
        tree = ast.parse((ROOT / rel).read_text(encoding="utf-8"))
        assert any(f.name == fn and _second_differences(f) for f in _functions(tree)), (rel, fn)


# -- the arm's kernels call the helpers: τ, σ, saturation and state equal controllers/ ---------

#: Per-joint gains, each joint its own (F low enough that a brisk drag saturates joints).
ARM_GAINS = Gains(K=np.array([5000.0, 4200.0, 3100.0, 2600.0, 1900.0, 1500.0]),
                  B=np.array([50.0, 44.0, 38.0, 31.0, 26.0, 20.0]),
                  L=np.array([1000.0, 880.0, 760.0, 690.0, 570.0, 480.0]),
                  M=np.array([1.0, 0.8, 0.6, 0.45, 0.3, 0.2]),
                  H=np.array([0.2, 0.24, 0.18, 0.21, 0.22, 0.16]),
                  J=np.array([0.01, 0.012, 0.007, 0.009, 0.011, 0.006]),
                  F=np.array([5.0, 4.5, 3.0, 2.0, 1.8, 1.5]))
STATE = {"psmc": ("a1", "a2", "a3", "pd1", "pd2", "e1", "e2"),
         "spid": ("pd1", "pd2", "e1", "integral")}


def _arm_run(lane, steps: int, velocity) -> dict[str, np.ndarray]:
    """Step ``lane`` (reset) while the hand drags its tool point at ``velocity`` [m/s]; the
    samples' p, p_d, τ, σ, saturation, and τ* of the kernel, one row a step."""
    x0 = lane.plant.tool_position()
    rows = {k: [] for k in ("p", "p_d", "tau", "sigma", "saturated", "tau_star")}
    for k in range(steps):
        t = k * DT
        lane.plant.hand_target = x0 + np.asarray(velocity) * t
        s = lane.step(t)
        for name in ("p", "p_d", "tau", "sigma", "saturated"):
            rows[name].append(np.array(getattr(s, name)))
        rows["tau_star"].append(np.array(lane.kernel.tau_star))
    return {k: np.array(v) for k, v in rows.items()}


def _controllers_run(variant, p0, run) -> dict[str, np.ndarray]:
    """controllers' make_controller(variant, ARM_GAINS, DT, dof=6), reset at rest on ``p0``
    and fed the run's p_d and p: its τ, σ, τ* and saturation flags (the lanes' rule)."""
    ref = make_controller(variant, ARM_GAINS, DT, dof=6)
    ref.reset(p0, p0)
    out = {k: [] for k in ("tau", "sigma", "tau_star")}
    for p_d, p in zip(run["p_d"], run["p"]):
        out["tau"].append(ref.step(p_d, p))
        out["sigma"].append(np.array(ref.sigma))
        out["tau_star"].append(np.array(ref.tau_star))
    out = {k: np.array(v) for k, v in out.items()}
    out["saturated"] = np.abs(out["tau"]) >= ARM_GAINS.F * (1 - 1e-12)
    out["servo"] = ref
    return out


def _assert_bit_equal(run, ref, servo, variant):
    for name in ("tau", "sigma", "tau_star", "saturated"):
        assert np.array_equal(run[name], ref[name]), name
    for name in STATE[variant[:4]]:  # the kernel's state (the servo's views of CS) too
        assert np.array_equal(getattr(servo, name), getattr(ref["servo"], name)), name
    sat = run["saturated"]
    assert sat.any(axis=0).sum() >= 2 and (~sat).any()  # joints saturated, and not always
    assert np.all(np.abs(run["tau"]) <= ARM_GAINS.F)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("variant", VARIANTS)
def test_arm_kernel_servo_equals_controllers_to_the_bit(variant, backend):
    """The joint-space lane's compiled sample (joint_servo_kernel.lane_sample: admittance,
    servo_joint per joint, physics), dragged through saturation: τ, σ, τ*, the saturation
    flags and the servo's state equal controllers' own 6-DOF servo fed the same p_d and p.
    The numpy backend (JointControl.step_numpy) too: its state copied in and out each step."""
    if not arm_physics.AVAILABLE:
        pytest.skip("numba is not installed")
    lane = make_arm_lane(variant, ARM_GAINS, (0.5, 0.5), backend=backend)
    lane.reset()
    p0 = lane.plant.position()
    run = _arm_run(lane, 400, (0.0, 0.3, 0.15))
    assert lane.kernel.backend == backend
    assert (lane.A is not None) == (backend == "numba")  # numba: the fused sample ran
    _assert_bit_equal(run, _controllers_run(variant, p0, run), lane.servo, variant)


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc", "spid+aff"])
def test_task_kernel_servo_equals_controllers_to_the_bit(variant):
    """The task-space lane's compiled sample (task_kernel: object, IK, then servo_joint on
    q_d): its servos' τ, σ, τ* and saturation equal controllers' fed q_d and q."""
    if not arm_physics.AVAILABLE:
        pytest.skip("numba is not installed")
    lane = make_task_lane(variant, ARM_GAINS, (2.0, 20.0, 0.2, 2.0), backend="numba")
    lane.reset()
    p0 = lane.plant.position()
    run = _arm_run(lane, 300, (0.0, 0.25, 0.1))
    assert lane.A is not None  # the fused sample ran
    _assert_bit_equal(run, _controllers_run(variant, p0, run), lane.servo, variant)


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc+aff", "spid"])
def test_transpose_jacobian_axes_equal_controllers_when_the_force_is_their_own(variant):
    """task_jt.AxisServos (command, then commit with the wrench command gave) is the
    servo's own step, bit for bit, through saturation; with a smaller force applied the
    proxy takes that force (PSMC2: the next τ* differs; SPID: the integral ignores it)."""
    rng = np.random.default_rng(11)
    servo = make_controller(variant, ARM_GAINS, DT, dof=6)
    ref = make_controller(variant, ARM_GAINS, DT, dof=6)
    axes = AxisServos(servo)
    p_d0 = rng.normal(size=6) * 0.1
    axes.reset(p_d0, p_d0)
    ref.reset(p_d0, p_d0)
    p_d, p, saturated = p_d0.copy(), p_d0.copy(), 0
    for _ in range(300):
        p_d = p_d + rng.normal(scale=1e-4, size=6) + (rng.random(6) < 0.02) * 2e-3
        p = p + 0.2 * (p_d - p)
        w = axes.command(p_d, p_d - p)
        axes.commit(w)
        assert np.array_equal(w, ref.step(p_d, p))
        assert np.array_equal(axes.sigma, ref.sigma)
        assert np.array_equal(axes.tau_star, ref.tau_star)
        saturated += int(np.any(np.abs(ref.tau_star) > ARM_GAINS.F))
    assert saturated > 5
    for name in STATE[variant[:4]]:
        assert np.array_equal(getattr(servo, name), getattr(ref, name)), name
    axes.command(p_d, p_d - p)
    axes.commit(np.zeros(6))  # a force applied that is not (36d)'s
    ref.step(p_d, p)
    w, w_ref = axes.command(p_d, p_d - p), ref.step(p_d, p)
    if variant.startswith("spid"):
        assert np.array_equal(w, w_ref)
    else:
        assert not np.array_equal(axes.tau_star, ref.tau_star)
