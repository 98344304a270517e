"""The C reference (controllers/c/psmc2.h) against the Python laws: compiled with the system's
cc, loaded through ctypes, driven with the same inputs over saturated closed-loop runs (the C
closes the loop, the Python follows the same inputs), then random gains, bounds and inputs.
"""

from __future__ import annotations

import re
import subprocess
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app import c_reference as cref
from app.bench import c_step
from app.bench.runner import BenchContext
from app.experiments.exp4 import exp4_setup
from app.io.presets import build_lanes, load_preset
from controllers import VARIANTS, Admittance, GainError, Gains, make_controller

TOL = 1e-12


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return cref.load_library(cref.compile_library(tmp_path_factory.mktemp("cref")))


def _pair(lib, variant, gains, dt, n, adm_args, retune="paper", limits=None):
    py = make_controller(variant, gains, dt, n, retune=retune)
    c = cref.CServo(lib, variant, gains, dt, n, retune)
    lo, hi, vm = limits if limits is not None else (-np.inf, np.inf, np.inf)
    a_py = Admittance(*adm_args, dt, n, lower=lo, upper=hi, v_max=vm)
    a_c = cref.CAdmittance(lib, *adm_args, dt, n, lower=lo, upper=hi, v_max=vm)
    return py, c, a_py, a_c


def test_header_and_example_compile_pedantic_and_the_example_settles(tmp_path):
    """cc -std=c99 -Wall -Wextra -Werror -pedantic: no warning; the example's unit mass ends
    pressing the wall with f_d = 2 N (the admittance's rest: f = f_d; the mass's: τ = f)."""
    exe = tmp_path / "demo"
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
    hdr = subprocess.run(["cc", *flags, "-fsyntax-only", "-x", "c", str(cref.HEADER)],
                         capture_output=True, text=True)
    assert hdr.returncode == 0 and hdr.stderr == "", hdr.stderr
    build = subprocess.run(["cc", *flags, "-O2", "-ffp-contract=off",
                            str(cref.C_DIR / "main.c"), "-o", str(exe), "-lm"],
                           capture_output=True, text=True)
    assert build.returncode == 0 and build.stderr == "", build.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    last = out.strip().splitlines()[-1]
    p, tau = (float(x) for x in re.search(r"p=(\S+) p_d=\S+ tau=(\S+)", last).groups())
    assert len(out.strip().splitlines()) == 11
    assert abs(tau - 2.0) < 0.05
    assert abs(1e4 * (p - 0.01) - 2.0) < 0.05


def _closed_loop_1dof(lib, name, variant, retune="paper", switch=None):
    """Exp. I with the C in the loop; returns (max |Δτ|/F, max |Δp_d|, saturated fraction)."""
    pr = load_preset(name)
    lane = build_lanes(pr, variants=[variant])[0]
    lane.reset()
    s, a, plant = lane.servo, lane.admittance, lane.plant
    s.set_retune(retune)
    c = cref.CServo(lib, variant, s.gains, pr.dt, 1, retune)
    ca = cref.CAdmittance(lib, a.m, a.b, pr.dt, 1)
    p0 = plant.position()
    c.reset(p0, p0)
    ca.reset(p0)
    F = float(s.effective_gains.F)
    n = int(round(pr.scenario.duration / pr.dt))
    dtau = dpd = 0.0
    sat = 0
    for k in range(n):
        t = k * pr.dt
        if switch is not None and k == switch[0]:
            s.gains = switch[1]
            c.set_gains(switch[1])
        p, f, f_d = plant.position(), plant.measured_force(), lane.f_d(t)
        pd_py, pd_c = a.step(f, f_d), ca.step(f, f_d)
        tau_py, tau_c = s.step(pd_py, p), c.step(pd_c, p)
        plant.step(tau_c)
        dtau = max(dtau, float(abs(tau_py - tau_c)[0]) / F)
        dpd = max(dpd, float(abs(pd_py - pd_c)[0]))
        sat += abs(tau_c[0]) >= F
    return dtau, dpd, sat / n


@pytest.mark.parametrize("name", ["exp1-pole", "exp1-rubber"])
def test_exp1_closed_loop_c_equals_python(lib, name):
    worst = 0.0
    sat_any = []
    for variant in VARIANTS:
        dtau, dpd, sat = _closed_loop_1dof(lib, name, variant)
        assert dtau <= TOL and dpd <= TOL, (variant, dtau, dpd)
        worst = max(worst, dtau)
        sat_any.append(sat)
    assert max(sat_any) > 0.2  # saturated runs: the bound is active most of the time somewhere
    assert min(sat_any) > 0.0


@pytest.mark.parametrize("retune", ["paper", "bumpless"])
def test_exp1_retune_c_equals_python(lib, retune):
    g = Gains(K=120000.0, B=1000.0, L=45000.0, M=10.0, H=0.4, J=0.04, F=15.0)
    for variant in ("psmc2+aff", "psmc", "spid+aff"):
        dtau, dpd, _ = _closed_loop_1dof(lib, "exp1-rubber", variant, retune, (1250, g))
        assert dtau <= TOL and dpd <= TOL, (variant, dtau, dpd)


def test_exp4_six_joints_c_equals_python(lib):
    """Exp. IV's UR5 (Table I, per-joint gains), virtual object in the URDF limits."""
    setup = exp4_setup(vo_limits=True)
    circle = setup.circle
    dt = 1e-3
    for variant in ("psmc2+aff", "psmc+aff", "spid+aff"):
        lane = setup.lanes([variant])[0]
        lane.reset()
        s, a, arm = lane.servo, lane.admittance, lane.plant
        lo, hi, vm = a.limits
        assert np.isfinite(hi).all()
        c = cref.CServo(lib, variant, s.gains, dt, 6)
        ca = cref.CAdmittance(lib, a.m, a.b, dt, 6, lower=lo, upper=hi, v_max=vm)
        p0 = arm.position()
        c.reset(p0, p0)
        ca.reset(p0)
        F = np.asarray(s.effective_gains.F)
        dtau = dpd = 0.0
        sat = 0
        for k in range(3500):
            arm.hand_target = circle.target(k * dt)
            p, f = arm.position(), arm.measured_force()
            pd_py, pd_c = a.step(f, 0.0), ca.step(f, np.zeros(6))
            tau_py, tau_c = s.step(pd_py, p), c.step(pd_c, p)
            arm.step(tau_c)
            dtau = max(dtau, float(np.max(np.abs(tau_py - tau_c) / F)))
            dpd = max(dpd, float(np.max(np.abs(pd_py - pd_c))))
            sat += int(np.sum(np.abs(tau_c) >= F))
        assert dtau <= TOL and dpd <= TOL, (variant, dtau, dpd)
        assert sat > 0, variant  # the bound is reached on some joint


@pytest.mark.filterwarnings("ignore::controllers.GainWarning")
@settings(max_examples=40, deadline=None)
@given(
    variant=st.sampled_from(VARIANTS),
    retune=st.sampled_from(["paper", "bumpless"]),
    n=st.integers(1, 6),
    seed=st.integers(0, 2**31 - 1),
    switch=st.integers(1, 150),
)
def test_random_gains_bounds_and_inputs(lib, variant, retune, n, seed, switch):
    """Random gains, bounds F, virtual object and its limits, inputs; at ``switch`` new
    gains (retuned as ``retune`` says) and a new virtual object and limits."""
    rng = np.random.default_rng(seed)

    def gains():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return Gains(**{k: 10.0 ** rng.uniform(lo, hi, n) * (rng.random(n) > z)
                            for k, lo, hi, z in (("K", 1, 6, 0.1), ("B", 0, 4, 0.1),
                                                 ("L", 1, 6, 0.2), ("M", -1, 2, 0.2),
                                                 ("H", -3, 0, 0.1), ("J", -4, -1, 0.2))},
                         F=10.0 ** rng.uniform(-1, 2, n))

    g = gains()
    if np.any(np.asarray(g.B) + np.asarray(g.K) * 1e-3 + np.asarray(g.L) * 1e-6 <= 0):
        g = g.replace(B=np.asarray(g.B) + 1.0)
    dt = float(rng.choice([1e-4, 1e-3, 4e-3]))
    lo = -rng.uniform(0.01, 1.0, n)
    hi = rng.uniform(0.01, 1.0, n)
    vm = np.where(rng.random(n) > 0.5, rng.uniform(0.1, 5.0, n), np.inf)
    m, b = rng.uniform(0.05, 10.0, n), rng.uniform(0.0, 10.0, n)
    py, c, a_py, a_c = _pair(lib, variant, g, dt, n, (m, b), retune, (lo, hi, vm))
    p0 = rng.uniform(-0.5, 0.5, n)
    py.reset(p0, p0), c.reset(p0, p0), a_py.reset(p0), a_c.reset(p0)
    F = np.asarray(py.effective_gains.F)
    g2 = gains()
    if np.any(np.asarray(g2.B) + np.asarray(g2.K) * dt + np.asarray(g2.L) * dt * dt <= 0):
        g2 = g2.replace(B=np.asarray(g2.B) + 1.0)
    p = p0.copy()
    for k in range(300):
        if k == switch:
            py.gains = g2
            c.set_gains(g2)
            F = np.maximum(F, np.asarray(py.effective_gains.F))
            m2, b2 = rng.uniform(0.05, 10.0, n), rng.uniform(0.0, 10.0, n)
            lo2, hi2 = lo * rng.uniform(0.5, 2.0, n), hi * rng.uniform(0.5, 2.0, n)
            a_py.set_params(m2, b2)
            a_py.set_limits(lo2, hi2, vm)
            a_c.set_params(m2, b2, lo2, hi2, vm)
        p = p + rng.normal(0.0, 0.01, n)
        f, f_d = rng.normal(0.0, 20.0, n), rng.normal(0.0, 5.0, n)
        pd_py, pd_c = a_py.step(f, f_d), a_c.step(f, f_d)
        np.testing.assert_array_less(np.abs(pd_py - pd_c), TOL + 1e-300)
        tau_py, tau_c = py.step(pd_py, p), c.step(pd_c, p)
        assert np.all(np.abs(tau_py - tau_c) / F <= TOL), (k, tau_py, tau_c)
        assert np.all(np.abs(tau_c) <= np.asarray(py.effective_gains.F))


def test_nan_input_gives_zero_flag_and_keeps_the_state(lib):
    """A NaN sample on joint 0 gives τ = 0 there and PSMC2_NONFINITE, and that joint skips
    the sample: afterwards it goes on exactly as a servo that never saw it, while joint 1
    goes on as a servo that saw every sample. The admittance holds p_d on a NaN force."""
    g = Gains()
    two = cref.CServo(lib, "psmc2+aff", g, 1e-3, 2)
    skip, full = (cref.CServo(lib, "psmc2+aff", g, 1e-3, 1) for _ in range(2))
    two.reset([0.0, 0.0], [0.0, 0.0]), skip.reset([0.0], [0.0]), full.reset([0.0], [0.0])
    rng = np.random.default_rng(1)
    for k in range(300):
        pd, p = rng.normal(0, 2e-3, 2), rng.normal(0, 2e-3, 2)
        bad = np.nan if k == 100 else (np.inf if k == 200 else None)
        tau = two.step([pd[0] if bad is None else bad, pd[1]], p)
        assert np.all(np.isfinite(tau))
        assert tau[1] == full.step(pd[1:], p[1:])[0]
        if bad is None:
            assert two.status & cref.NONFINITE == 0
            assert tau[0] == skip.step(pd[:1], p[:1])[0]
        else:
            assert two.status & cref.NONFINITE and tau[0] == 0.0
    adm = cref.CAdmittance(lib, 1.0, 1.0, 1e-3, 1)
    adm.reset([0.25])
    assert adm.step([np.nan], [0.0])[0] == 0.25 and adm.status & cref.NONFINITE
    assert adm.step([-1.0], [0.0])[0] > 0.25 and adm.status == 0


def test_overflow_gives_zero_and_flag(lib):
    c = cref.CServo(lib, "psmc2+aff", Gains(), 1e-3, 1)
    c.reset([0.0], [0.0])
    assert c.step([1e308], [-1e308])[0] == 0.0 and c.status & cref.OVERFLOW
    assert np.isfinite(c.step([1e-3], [0.0])[0]) and c.status & cref.OVERFLOW == 0


@pytest.mark.parametrize(
    "field,value,expected",
    [("K", -1.0, "K"), ("B", -1e-9, "B"), ("L", np.nan, "L"), ("M", -1.0, "M"),
     ("H", np.inf, "H"), ("J", -0.1, "J"), ("F", 0.0, "F"), ("F", -5.0, "F")],
)
def test_check_names_the_field(lib, field, value, expected):
    row = cref.CGains(*(getattr(Gains(), k) for k in ("K", "B", "L", "M", "H", "J", "F")))
    assert lib.x_check(row, 1e-3) == 0
    setattr(row, field, value)
    code = lib.x_check(row, 1e-3)
    assert code != 0 and lib.x_field_name(code).decode() == expected
    with pytest.raises(GainError, match=f"field {expected} refused"):
        cref.CServo(lib, "psmc2+aff", Gains(), 1e-3, 1).set_gains(_FakeGains(field, value))


class _FakeGains:
    """A gains set that bypasses Python validation (to reach the C check)."""

    def __init__(self, field, value):
        self.d = {k: getattr(Gains(), k) for k in ("K", "B", "L", "M", "H", "J", "F")}
        self.d[field] = value

    def as_dict(self):
        return self.d


def test_check_zero_pid_and_bad_dt(lib):
    row = cref.CGains(0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 1.0)
    assert lib.x_field_name(lib.x_check(row, 1e-3)).decode() == "K, B, L (D)"
    row = cref.CGains(1.0, 1.0, 1.0, 1.0, 0.1, 0.0, 1.0)
    assert lib.x_field_name(lib.x_check(row, 0.0)).decode() == "dt"
    c = cref.CServo(lib, "psmc2+aff", Gains(), 1e-3, 1)
    c.reset([0.0], [0.0])
    before = c.step([1e-3], [0.0])
    with pytest.raises(GainError):
        c.set_gains(_FakeGains("F", 0.0))
    ref = cref.CServo(lib, "psmc2+aff", Gains(), 1e-3, 1)  # refused: old gains in force
    ref.reset([0.0], [0.0])
    assert ref.step([1e-3], [0.0])[0] == before[0]
    assert c.step([2e-3], [0.0])[0] == ref.step([2e-3], [0.0])[0]


def test_bench_section_reports_the_c_next_to_the_python():
    ctx = BenchContext(quick=True, repeats=1, scale=0.01)
    rows = c_step.c_reference_section(ctx)
    names = [r.name for r in rows]
    assert names[0] == "C psmc2_step, 6 joints" and "Python step() on (6,) arrays" in names
    assert all(r.value is not None and r.value > 0 and r.unit == "ns/joint-smp" for r in rows)
    assert ctx.figures["c_step_ns_per_joint"] == rows[0].value


def test_the_c_files_ship_and_setup_installs_a_compiler():
    """package-data ships controllers/c/*.h and *.c; `.ci/setup test` installs gcc when
    there is no cc (as it does chromium)."""
    import fnmatch
    from pathlib import Path

    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    root = Path(__file__).resolve().parents[1]
    data = tomllib.loads((root / "pyproject.toml").read_text())
    patterns = data["tool"]["setuptools"]["package-data"]["controllers"]
    files = sorted(p.relative_to(root / "controllers").as_posix()
                   for p in (root / "controllers" / "c").iterdir())
    assert files == ["c/main.c", "c/psmc2.h"]
    assert all(any(fnmatch.fnmatch(f, pat) for pat in patterns) for f in files)
    setup = (root / ".ci" / "setup").read_text()
    assert "command -v cc" in setup and "debs+=(gcc" in setup


def test_header_compiles_as_cpp17_when_a_cpp_compiler_is_there():
    """ros2_control is C++: the header has extern "C" and compiles as C++17 warning-free.
    (`.ci/setup test` installs a C compiler only; without c++ this check cannot run.)"""
    import shutil

    if shutil.which("c++") is None:
        pytest.skip("no c++ on PATH")
    out = subprocess.run(["c++", "-std=c++17", "-Wall", "-Wextra", "-Werror", "-pedantic",
                          "-fsyntax-only", "-x", "c++", str(cref.HEADER)],
                         capture_output=True, text=True)
    assert out.returncode == 0 and out.stderr == "", out.stderr


@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_the_reference_calls_nothing_but_fabs(tmp_path, opt):
    """Real-time contract: every function of the header (the shim calls each) compiles to
    code that references no outside symbol but libm's fabs, fmin, fmax, sqrt: no malloc,
    no I/O, no locks, no other libm."""
    src = tmp_path / "shim.c"
    src.write_text(cref.SHIM)
    obj = tmp_path / "shim.o"
    subprocess.run(["cc", opt, "-std=c99", "-ffp-contract=off", "-c", f"-I{cref.C_DIR}",
                    str(src), "-o", str(obj)], check=True)
    undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True,
                               check=True).stdout.split()
    names = {u for u in undefined if u != "U"}
    assert names <= {"fabs", "fmin", "fmax", "sqrt"}, names
