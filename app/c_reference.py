"""The C reference (``controllers/c/psmc2.h``) from Python: compiled with the system's ``cc``
into a shared library and called through ctypes (the tests and ``psmc-tuner bench``).

The header's functions are ``static inline``; :data:`SHIM` is a small C file that exports
them (and two loops that step a whole recorded run in one call). Flags: ``-O2 -std=c99
-ffp-contract=off`` (no fused multiply-add, so each operation rounds as numpy's does; see
the header), ``-Wall -Wextra -Werror``.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np

import controllers
from controllers import GAIN_FIELDS, GainError
from controllers.errors import PsmcError

C_DIR = Path(controllers.__file__).resolve().parent / "c"  # shipped as package data
HEADER = C_DIR / "psmc2.h"
CFLAGS = ("-O2", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-fPIC")

#: enum psmc2_variant, by the names of :data:`controllers.VARIANTS`.
VARIANT_CODES = {"psmc2+aff": 0, "psmc2": 1, "psmc+aff": 2, "psmc": 3, "spid+aff": 4, "spid": 5}
RETUNE_CODES = {"paper": 0, "bumpless": 1}
NONFINITE, OVERFLOW, SATURATED = 1, 2, 4

SHIM = r"""
#include "psmc2.h"
#ifdef PSMC2_EXTRA_INCLUDE
#include PSMC2_EXTRA_INCLUDE
#endif
size_t x_sizeof_servo(void) { return sizeof(psmc2_servo); }
size_t x_sizeof_joint(void) { return sizeof(psmc2_joint); }
size_t x_sizeof_adm(void) { return sizeof(psmc2_admittance); }
size_t x_sizeof_vo_joint(void) { return sizeof(psmc2_vo_joint); }
int x_check(const psmc2_gains *g, double dt) { return psmc2_check(g, dt); }
const char *x_field_name(int f) { return psmc2_field_name(f); }
int x_init(psmc2_servo *s, psmc2_joint *j, size_t n, int variant, int retune, double dt,
           const psmc2_gains *g, size_t *joint)
{ return psmc2_init(s, j, n, variant, retune, dt, g, joint); }
int x_set_gains(psmc2_servo *s, const psmc2_gains *g, size_t *joint)
{ return psmc2_set_gains(s, g, joint); }
void x_reset(psmc2_servo *s, const double *p_d0, const double *p0) { psmc2_reset(s, p_d0, p0); }
int x_step(psmc2_servo *s, const double *p_d, const double *p, double *tau)
{ return psmc2_step(s, p_d, p, tau); }
int x_adm_init(psmc2_admittance *a, psmc2_vo_joint *j, size_t n, double dt,
               const psmc2_vo_params *v, size_t *joint)
{ return psmc2_adm_init(a, j, n, dt, v, joint); }
void x_adm_reset(psmc2_admittance *a, const double *p_d0) { psmc2_adm_reset(a, p_d0); }
int x_adm_set_params(psmc2_admittance *a, const psmc2_vo_params *v, size_t *joint)
{ return psmc2_adm_set_params(a, v, joint); }
int x_adm_step(psmc2_admittance *a, const double *f, const double *f_d, double *p_d)
{ return psmc2_adm_step(a, f, f_d, p_d); }
/* steps samples of a run: rows of n values; p_d in/out rows when adm is NULL */
int x_run(psmc2_servo *s, psmc2_admittance *a, size_t steps, const double *f,
          const double *f_d, const double *p, double *p_d, double *tau)
{
    size_t k, n = s->n;
    int status = 0;
    for (k = 0; k < steps; ++k) {
        if (a) status |= psmc2_adm_step(a, f + k * n, f_d + k * n, p_d + k * n);
        status |= psmc2_step(s, p_d + k * n, p + k * n, tau + k * n);
    }
    return status;
}
#ifdef PSMC2_PRESET_N
size_t x_preset_n(void) { return PSMC2_PRESET_N; }
double x_preset_dt(void) { return PSMC2_PRESET_DT; }
int x_preset_variant(void) { return PSMC2_PRESET_VARIANT; }
int x_preset_retune(void) { return PSMC2_PRESET_RETUNE; }
static const psmc2_gains x_gains_[PSMC2_PRESET_N] = PSMC2_PRESET_GAINS;
static const psmc2_vo_params x_vo_[PSMC2_PRESET_N] = PSMC2_PRESET_VO;
const psmc2_gains *x_preset_gains(void) { return x_gains_; }
const psmc2_vo_params *x_preset_vo(void) { return x_vo_; }
#endif
"""


class CGains(ctypes.Structure):
    """``psmc2_gains``."""

    _fields_ = [(n, ctypes.c_double) for n in GAIN_FIELDS]


class CVO(ctypes.Structure):
    """``psmc2_vo_params``."""

    _fields_ = [(n, ctypes.c_double) for n in ("m", "b", "lower", "upper", "v_max")]


class CompileError(PsmcError, RuntimeError):
    """No C compiler, or the reference does not compile (the message says which)."""


def compile_library(out_dir: str | Path, include: str | Path | None = None,
                    cc: str = "cc") -> Path:
    """Compile :data:`SHIM` with the header into ``out_dir/libpsmc2.so``; return its path.

    ``include``: an exported preset header (``psmc-tuner preset export --format c``) to
    compile in as well (its values are then readable through ``x_preset_*``).
    """
    if shutil.which(cc) is None:
        raise CompileError(f"no C compiler {cc!r} on PATH (Debian: apt-get install gcc)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    src = out / "psmc2_shim.c"
    src.write_text(SHIM)
    lib = out / ("libpsmc2_preset.so" if include else "libpsmc2.so")
    cmd = [cc, *CFLAGS, "-shared", f"-I{C_DIR}", str(src), "-o", str(lib)]
    if include is not None:
        cmd[1:1] = [f"-DPSMC2_EXTRA_INCLUDE=\"{Path(include).resolve()}\""]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return lib


_P = ctypes.c_void_p
_D = ctypes.POINTER(ctypes.c_double)
_SZ = ctypes.POINTER(ctypes.c_size_t)


def load_library(path: str | Path) -> ctypes.CDLL:
    """Load a library from :func:`compile_library` and declare its functions."""
    lib = ctypes.CDLL(str(path))
    sz = ctypes.c_size_t
    for name in ("x_sizeof_servo", "x_sizeof_joint", "x_sizeof_adm", "x_sizeof_vo_joint"):
        getattr(lib, name).restype = sz
        getattr(lib, name).argtypes = []
    lib.x_check.argtypes = [ctypes.POINTER(CGains), ctypes.c_double]
    lib.x_check.restype = ctypes.c_int
    lib.x_field_name.argtypes, lib.x_field_name.restype = [ctypes.c_int], ctypes.c_char_p
    lib.x_init.argtypes = [_P, _P, sz, ctypes.c_int, ctypes.c_int, ctypes.c_double,
                           ctypes.POINTER(CGains), _SZ]
    lib.x_set_gains.argtypes = [_P, ctypes.POINTER(CGains), _SZ]
    lib.x_reset.argtypes, lib.x_reset.restype = [_P, _D, _D], None
    lib.x_step.argtypes = [_P, _D, _D, _D]
    lib.x_adm_init.argtypes = [_P, _P, sz, ctypes.c_double, ctypes.POINTER(CVO), _SZ]
    lib.x_adm_reset.argtypes, lib.x_adm_reset.restype = [_P, _D], None
    lib.x_adm_set_params.argtypes = [_P, ctypes.POINTER(CVO), _SZ]
    lib.x_adm_step.argtypes = [_P, _D, _D, _D]
    lib.x_run.argtypes = [_P, _P, sz, _D, _D, _D, _D, _D]
    for name in ("x_init", "x_set_gains", "x_step", "x_adm_init", "x_adm_set_params",
                 "x_adm_step", "x_run"):
        getattr(lib, name).restype = ctypes.c_int
    if hasattr(lib, "x_preset_n"):
        lib.x_preset_n.restype, lib.x_preset_dt.restype = sz, ctypes.c_double
        lib.x_preset_variant.restype = lib.x_preset_retune.restype = ctypes.c_int
        lib.x_preset_gains.restype = ctypes.POINTER(CGains)
        lib.x_preset_vo.restype = ctypes.POINTER(CVO)
    return lib


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(_D)


def gains_rows(gains, n: int) -> ctypes.Array:
    """``n`` :class:`CGains` from a :class:`controllers.Gains` (scalars broadcast)."""
    cols = {k: np.broadcast_to(np.asarray(v, float), (n,)) for k, v in gains.as_dict().items()}
    return (CGains * n)(*(CGains(*(float(cols[k][i]) for k in GAIN_FIELDS)) for i in range(n)))


def field_error(lib, code: int, joint: int) -> str:
    """The message for a refused field."""
    return f"psmc2: field {lib.x_field_name(code).decode()} refused (code {code}, joint {joint})"


class CServo:
    """One ``psmc2_servo`` of ``n`` joints, stepped through the library ``lib``."""

    def __init__(self, lib, variant: str, gains, dt: float, n: int, retune: str = "paper"):
        self.lib, self.n = lib, int(n)
        self._s = ctypes.create_string_buffer(lib.x_sizeof_servo())
        self._j = ctypes.create_string_buffer(lib.x_sizeof_joint() * self.n)
        joint = ctypes.c_size_t(0)
        code = lib.x_init(self._s, self._j, self.n, VARIANT_CODES[variant], RETUNE_CODES[retune],
                          float(dt), gains_rows(gains, self.n), ctypes.byref(joint))
        if code != 0:
            raise GainError(field_error(lib, code, joint.value))
        self.tau = np.zeros(self.n)
        self.status = 0

    def set_gains(self, gains) -> None:
        joint = ctypes.c_size_t(0)
        code = self.lib.x_set_gains(self._s, gains_rows(gains, self.n), ctypes.byref(joint))
        if code != 0:
            raise GainError(field_error(self.lib, code, joint.value))

    def reset(self, p_d0, p0) -> None:
        a = np.ascontiguousarray(np.broadcast_to(np.asarray(p_d0, float), (self.n,)))
        b = np.ascontiguousarray(np.broadcast_to(np.asarray(p0, float), (self.n,)))
        self.lib.x_reset(self._s, _ptr(a), _ptr(b))

    def step(self, p_d, p) -> np.ndarray:
        a = np.ascontiguousarray(p_d, dtype=float).reshape(self.n)
        b = np.ascontiguousarray(p, dtype=float).reshape(self.n)
        tau = np.empty(self.n)
        self.status = self.lib.x_step(self._s, _ptr(a), _ptr(b), _ptr(tau))
        return tau


class CAdmittance:
    """One ``psmc2_admittance`` of ``n`` joints (limits ±inf: none)."""

    def __init__(self, lib, m, b, dt: float, n: int, lower=-np.inf, upper=np.inf,
                 v_max=np.inf):
        self.lib, self.n = lib, int(n)
        rows = self._rows(m, b, lower, upper, v_max)
        self._a = ctypes.create_string_buffer(lib.x_sizeof_adm())
        self._j = ctypes.create_string_buffer(lib.x_sizeof_vo_joint() * self.n)
        joint = ctypes.c_size_t(0)
        code = lib.x_adm_init(self._a, self._j, self.n, float(dt), rows, ctypes.byref(joint))
        if code != 0:
            raise GainError(field_error(lib, code, joint.value))
        self.status = 0

    def _rows(self, m, b, lower, upper, v_max):
        cols = [np.broadcast_to(np.asarray(x, float), (self.n,))
                for x in (m, b, lower, upper, v_max)]
        return (CVO * self.n)(*(CVO(*(float(c[i]) for c in cols)) for i in range(self.n)))

    def set_params(self, m, b, lower=-np.inf, upper=np.inf, v_max=np.inf) -> None:
        """``psmc2_adm_set_params``: new m, b and limits, the state kept."""
        joint = ctypes.c_size_t(0)
        code = self.lib.x_adm_set_params(self._a, self._rows(m, b, lower, upper, v_max),
                                         ctypes.byref(joint))
        if code != 0:
            raise GainError(field_error(self.lib, code, joint.value))

    def reset(self, p_d0) -> None:
        a = np.ascontiguousarray(np.broadcast_to(np.asarray(p_d0, float), (self.n,)))
        self.lib.x_adm_reset(self._a, _ptr(a))

    def step(self, f, f_d) -> np.ndarray:
        a = np.ascontiguousarray(np.broadcast_to(np.asarray(f, float), (self.n,)))
        b = np.ascontiguousarray(np.broadcast_to(np.asarray(f_d, float), (self.n,)))
        out = np.empty(self.n)
        self.status = self.lib.x_adm_step(self._a, _ptr(a), _ptr(b), _ptr(out))
        return out


def run(servo: CServo, adm: CAdmittance | None, f, f_d, p, p_d=None):
    """Step a whole recorded run in one C call: rows ``(steps, n)`` of ``f``, ``f_d``, ``p``
    (and ``p_d`` when ``adm`` is None). Returns ``(p_d, tau, status)``."""
    p = np.ascontiguousarray(p, dtype=float)
    steps = p.shape[0]
    f = np.ascontiguousarray(np.broadcast_to(np.asarray(f, float), p.shape))
    f_d = np.ascontiguousarray(np.broadcast_to(np.asarray(f_d, float), p.shape))
    p_d = np.zeros(p.shape) if p_d is None else np.array(p_d, dtype=float, order="C")
    tau = np.empty(p.shape)
    status = servo.lib.x_run(servo._s, adm._a if adm is not None else None, steps, _ptr(f),
                             _ptr(f_d), _ptr(p), _ptr(p_d), _ptr(tau))
    return p_d, tau, status


__all__ = ["CAdmittance", "CServo", "CompileError", "compile_library", "load_library", "run"]
