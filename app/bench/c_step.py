"""``psmc-tuner bench``, section "C reference": the step of ``controllers/c/psmc2.h`` in
nanoseconds per joint-sample, next to the Python's.

- **C**: the header compiled with the system's ``cc`` (``-O2 -std=c99 -ffp-contract=off``,
  :mod:`app.c_reference`), stepping a recorded input sequence in one C loop (``x_run``: no
  ctypes call per sample), PSMC2+AFF alone and with the admittance (40) before it;
- **Python**: :meth:`controllers.PSMC2.step` on ``(6,)`` arrays, and ``step_scalar`` for
  one joint (plain floats);
- **numba**: the arm lanes' compiled admittance + servo sample
  (:class:`app.run.arm_lanes.JointControl`, one call per sample from Python).

The inputs are those of the 1-DOF section (a 1 Hz motion and 5 mm steps, about a quarter
saturated), the same for every joint, with Table I's gains per joint. No target: printed
figures only.
"""

from __future__ import annotations

import tempfile
import warnings

import numpy as np

from app import c_reference as cref
from app.bench.core import DT, bench_inputs
from app.bench.runner import BenchContext, Row, na_row, register
from app.run import joint_servo_kernel as arm_kernel
from controllers import Admittance, Gains, make_controller

SECTION = "C reference (controllers/c/psmc2.h)"
TABLE_I = dict(K=[30000.0, 100000.0, 21000.0, 6000.0, 6000.0, 3000.0],
               B=[200.0, 600.0, 140.0, 40.0, 40.0, 20.0],
               L=[10000.0, 30000.0, 7000.0, 2000.0, 2000.0, 1000.0],
               M=[8.0, 8.0, 8.0, 1.0, 1.0, 1.0], H=0.2, J=0.04,
               F=[15.0, 25.0, 14.0, 20.0, 20.0, 20.0])


@register
def c_reference_section(ctx: BenchContext) -> list[Row]:
    """ns per joint-sample: C, numpy, numba (6 joints) and C vs plain floats (1 joint)."""
    try:
        tmp = tempfile.TemporaryDirectory(prefix="psmc2-bench-")
        lib = cref.load_library(cref.compile_library(tmp.name))
    except cref.CompileError as exc:
        return [na_row(SECTION, "C step", str(exc).splitlines()[0])]
    n = ctx.steps(20_000)
    seq = np.array(bench_inputs(n))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g6 = Gains(**{k: np.array(v) if isinstance(v, list) else v for k, v in TABLE_I.items()})
        g1 = Gains(**{k: v[0] if isinstance(v, list) else v for k, v in TABLE_I.items()})
    pd6 = np.ascontiguousarray(np.repeat(seq[:, :1], 6, axis=1))
    p6 = np.ascontiguousarray(np.repeat(seq[:, 1:], 6, axis=1))
    f6 = np.ascontiguousarray(0.5 * np.sin(np.arange(n) * 0.01)[:, None] * np.ones(6))
    zeros6 = np.zeros((n, 6))

    def c_loop(joints, with_adm):
        servo = cref.CServo(lib, "psmc2+aff", g6 if joints == 6 else g1, DT, joints)
        adm = cref.CAdmittance(lib, 0.3, 0.3, DT, joints) if with_adm else None
        P, PD, F = p6[:, :joints], pd6[:, :joints], f6[:, :joints]
        P, PD, F = (np.ascontiguousarray(x) for x in (P, PD, F))
        Z = np.zeros_like(P)

        def loop(m):
            servo.reset(PD[0], P[0])
            if adm is not None:
                adm.reset(P[0])
            cref.run(servo, adm, F[:m], Z[:m], P[:m], None if adm is not None else PD[:m])
        return loop

    py6 = make_controller("psmc2+aff", g6, DT, 6)
    py1 = make_controller("psmc2+aff", g1, DT, 1)
    rows6 = [(pd6[k], p6[k]) for k in range(n)]
    rows1 = seq.tolist()

    def py6_loop(m):
        py6.reset(rows6[0][0], rows6[0][1])
        for pd, p in rows6[:m]:
            py6.step(pd, p)

    def py1_loop(m):
        py1.reset([rows1[0][0]], [rows1[0][1]])
        for pd, p in rows1[:m]:
            py1.step_scalar(pd, p)

    loops = {"c6": c_loop(6, False), "c6a": c_loop(6, True), "c1": c_loop(1, False),
             "py6": py6_loop, "py1": py1_loop}
    kernel = None
    try:
        from app.run.arm_lanes import JointControl

        if arm_kernel.AVAILABLE:
            adm = Admittance(0.3, 0.3, DT, 6)
            servo = make_controller("psmc2+aff", g6, DT, 6)
            adm.reset(p6[0])
            kernel = JointControl(servo, adm, "numba")

            def numba_loop(m):
                adm.reset(p6[0])
                servo.reset(p6[0], p6[0])
                for k in range(m):
                    kernel.step(p6[k], f6[k], zeros6[k])
            loops["nb6"] = numba_loop
    except Exception as exc:  # noqa: BLE001 - the numba row is optional
        kernel = f"{type(exc).__name__}: {exc}"
    s = ctx.per_step_many(loops, n)
    ns = {k: v * 1e9 for k, v in s.items()}
    ctx.figures["c_step_ns_per_joint"] = ns["c6"] / 6
    rows = [
        Row(SECTION, "C psmc2_step, 6 joints", ns["c6"] / 6, "ns/joint-smp",
            note="PSMC2+AFF (36), Table I gains; one C loop over the samples"),
        Row(SECTION, "C psmc2_adm_step + psmc2_step, 6 joints", ns["c6a"] / 6, "ns/joint-smp",
            note="admittance (40) then the servo"),
        Row(SECTION, "C psmc2_step, 1 joint", ns["c1"], "ns/joint-smp"),
        Row(SECTION, "Python step() on (6,) arrays", ns["py6"] / 6, "ns/joint-smp",
            note=f"{ns['py6'] / ns['c6']:.0f}x the C"),
        Row(SECTION, "Python step_scalar(), 1 joint", ns["py1"], "ns/joint-smp",
            note=f"{ns['py1'] / ns['c1']:.0f}x the C"),
    ]
    if "nb6" in ns:
        rows.append(Row(SECTION, "numba arm kernel (40)+(36), 6 joints", ns["nb6"] / 6,
                        "ns/joint-smp", note="one call per sample from Python "
                        f"(JointControl.step), {ns['nb6'] / ns['c6a']:.0f}x the C"))
    else:
        rows.append(na_row(SECTION, "numba arm kernel (40)+(36), 6 joints",
                        kernel if isinstance(kernel, str) else "numba unavailable"))
    tmp.cleanup()
    return rows
