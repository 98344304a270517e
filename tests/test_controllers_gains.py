"""Gains validation: clear one-line ValueErrors naming the field and its allowed range."""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest

from controllers import (
    GAIN_FIELDS,
    VARIANTS,
    Admittance,
    GainError,
    Gains,
    GainWarning,
    make_controller,
)

NONNEG = ["K", "B", "L", "M", "H", "J"]


@pytest.mark.parametrize("name", NONNEG)
@pytest.mark.parametrize("value", [-1.0, -1e-12, [1.0, -2.0]])
def test_negative_gain_raises_naming_field_and_range(name, value):
    with pytest.raises(ValueError) as exc:
        Gains(**{name: value})
    msg = str(exc.value)
    assert isinstance(exc.value, GainError)
    assert re.match(rf"^{name}\b", msg), msg
    assert "[0, inf)" in msg and "\n" not in msg


@pytest.mark.parametrize("value", [0.0, -5.0, [20.0, 0.0]])
def test_nonpositive_F_raises(value):
    with pytest.raises(GainError, match=r"^F\b.*\(0, inf\)"):
        Gains(F=value)


@pytest.mark.parametrize("name", list(GAIN_FIELDS))
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, [1.0, math.nan]])
def test_nonfinite_gain_raises(name, value):
    with pytest.raises(GainError, match=rf"^{name} must be finite.*inf\)"):
        Gains(**{name: value})


@pytest.mark.parametrize("value", ["abc", None, [[1.0], [2.0, 3.0]]])
def test_non_numeric_gain_raises(value):
    with pytest.raises(GainError, match=r"^K must be (a number|finite)"):
        Gains(K=value)


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf, [1e-3, 1e-3]])
@pytest.mark.parametrize("variant", VARIANTS)
def test_bad_dt_raises(variant, dt):
    with pytest.raises(GainError, match=r"^dt\b"):
        make_controller(variant, Gains(), dt=dt, dof=1)


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan])
def test_bad_dt_raises_for_admittance(dt):
    with pytest.raises(GainError, match=r"^dt\b"):
        Admittance(1.0, 1.0, dt=dt)


def test_gain_error_is_a_value_error_and_valid_gains_are_kept():
    assert issubclass(GainError, ValueError)
    g = Gains(K=1.0, B=0.0, L=0.0, M=0.0, H=0.0, J=0.0, F=1e-9)
    assert (g.K, g.B, g.F) == (1.0, 0.0, 1e-9)
    g = Gains(K=[1.0, 2.0])
    assert isinstance(g.K, np.ndarray) and not g.K.flags.writeable


def test_j_above_h2_over_4_warns_but_works():
    with pytest.warns(GainWarning, match=r"J = .*H²/4"):
        g = Gains(H=0.2, J=0.02)  # H²/4 = 0.01
    ctrl = make_controller("psmc2+aff", g, 1e-3, 1)
    ctrl.reset(np.zeros(1), np.zeros(1))
    taus = [float(ctrl.step(np.array([1e-3]), np.zeros(1))[0]) for _ in range(100)]
    assert all(abs(t) <= g.F for t in taus) and max(abs(t) for t in taus) > 1.0


def test_j_at_h2_over_4_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error", GainWarning)
        Gains(H=0.4, J=0.04)
        Gains(H=0.2, J=0.0)


def test_unknown_variant_lists_the_valid_ones():
    with pytest.raises(ValueError) as exc:
        make_controller("psmc3", Gains())
    msg = str(exc.value)
    assert "psmc3" in msg
    for v in VARIANTS:
        assert v in msg
    with pytest.raises(ValueError, match="valid variants"):
        make_controller(None, Gains())  # type: ignore[arg-type]


@pytest.mark.parametrize("variant", [v for v in VARIANTS if v.startswith("psmc")])
def test_k_b_l_all_zero_raises(variant):
    with pytest.raises(GainError, match=r"K, B and L"):
        make_controller(variant, Gains(K=0.0, B=0.0, L=0.0), 1e-3, 1)
    ctrl = make_controller(variant, Gains(), 1e-3, 1)
    with pytest.raises(GainError, match=r"K, B and L"):
        ctrl.gains = Gains(K=0.0, B=0.0, L=0.0)
    assert ctrl.gains == Gains()  # a refused retune leaves the old gains in force


def test_gains_must_be_gains():
    with pytest.raises(GainError, match="controllers.Gains"):
        make_controller("psmc", {"K": 1.0})  # type: ignore[arg-type]


@pytest.mark.parametrize("dof", [0, -1, 1.5])
def test_bad_dof_raises(dof):
    with pytest.raises(ValueError, match="dof"):
        make_controller("psmc", Gains(), 1e-3, dof)


def test_replace_revalidates():
    with pytest.raises(GainError, match=r"^H\b"):
        Gains().replace(H=-0.1)
