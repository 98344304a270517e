"""The ranges a parameter dataclass declares at its fields (``plants/validate.py``): each one
is the range its docstring states, and each one is enforced at its bound."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from app.sim.lanes import SimConfig
from plants.arm_params import ArmParams
from plants.contact import RubberSheet, Wall
from plants.hand import BackAndForth, Circle, HandParams
from plants.joint1dof import Joint1DOFParams
from plants.validate import RANGE

CLASSES = (Joint1DOFParams, Wall, RubberSheet, HandParams, BackAndForth, Circle, ArmParams,
           SimConfig)
RANGED = [(cls, f.name, f.metadata[RANGE]) for cls in CLASSES for f in dataclasses.fields(cls)
          if RANGE in f.metadata]


def _stated_range(cls: type, name: str):
    """``(low, strict)`` as the class docstring's ``name:`` line states it (``> 0``, ``>= 0``,
    ``(> 1)``), or None where it states none."""
    line = re.search(rf"^\s+{name}: (.*)$", cls.__doc__ or "", re.M)
    if line is None:
        return None
    bound = re.search(r"(>=|>) (-?[0-9.]+)", line.group(1))
    return None if bound is None else (float(bound.group(2)), bound.group(1) == ">")


def test_the_declared_ranges_are_the_documented_ones():
    stated = [(cls.__name__, name, rng, _stated_range(cls, name)) for cls, name, rng in RANGED]
    documented = [s for s in stated if s[3] is not None]
    assert len(documented) >= 20, "the docstrings state too few ranges to compare"
    wrong = [(c, n, rng, doc) for c, n, rng, doc in documented if tuple(rng) != doc]
    assert not wrong, f"declared range differs from the docstring: {wrong}"


@pytest.mark.parametrize(("cls", "name", "rng"), RANGED,
                         ids=[f"{c.__name__}.{n}" for c, n, _ in RANGED])
def test_each_declared_range_is_enforced_at_its_bound(cls, name, rng):
    low, strict = rng
    for bad in (math.nan, math.inf, "x"):
        with pytest.raises(ValueError, match=rf"^{name} "):
            cls(**{name: bad})
    if low == -math.inf:
        assert getattr(cls(**{name: -1e6}), name) == -1e6
        return
    with pytest.raises(ValueError, match=rf"^{name} = .* is out of range"):
        cls(**{name: np.nextafter(low, -math.inf)})
    above = np.nextafter(low, math.inf)
    assert getattr(cls(**{name: above}), name) == above
    if strict:
        with pytest.raises(ValueError, match=rf"allowed range \({low:g}, inf\)"):
            cls(**{name: low})
    else:
        assert getattr(cls(**{name: low}), name) == low


def test_checked_fields_are_stored_as_floats_and_checked_in_declaration_order():
    hand = HandParams(stiffness=np.float32(5.0), damping=3)
    assert type(hand.stiffness) is float and type(hand.damping) is float
    with pytest.raises(ValueError, match="^stiffness "):
        Wall(stiffness=-1.0, damping=-1.0)  # stiffness is declared first
    with pytest.raises(ValueError, match="^damping "):
        Wall(damping=-1.0, surface=math.nan)
