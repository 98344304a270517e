"""The parts of ``Simulation`` use only state that is declared (``app/sim/state.py``).

``Simulation``'s methods are grouped by concept in classes it inherits (editing, modes,
snapshot). A part that reads ``self.something`` set elsewhere is a hidden coupling; here each
``self.`` name a part uses must be its own (a method, property or class attribute of the part)
or declared in :class:`app.sim.state.SimulationState`, and every declared name must exist on
a real ``Simulation``.
"""

from __future__ import annotations

import ast
import inspect
import textwrap

import pytest

from app.sim import Simulation
from app.sim.editing import LiveEditing
from app.sim.modes import ModeSwitching
from app.sim.snapshot import Snapshots
from app.sim.state import SimulationState

PARTS = (LiveEditing, ModeSwitching, Snapshots)


def declared() -> set[str]:
    return set(SimulationState.__annotations__)


def self_names(cls) -> set[str]:
    """Every ``self.x`` read or written in the class's own body."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    return {
        node.attr for node in ast.walk(tree)
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
        and node.value.id == "self"
    }


def undeclared(cls) -> set[str]:
    own = set(vars(cls))
    return self_names(cls) - own - declared()


@pytest.mark.parametrize("part", PARTS, ids=lambda c: c.__name__)
def test_a_part_uses_only_its_own_names_and_the_declared_state(part):
    assert issubclass(part, SimulationState)
    assert undeclared(part) == set(), (
        f"{part.__name__} uses self.{sorted(undeclared(part))}: declare them in "
        "app/sim/state.py (SimulationState) or keep them in the part")


def test_every_declared_name_is_provided_by_the_simulation():
    sim = Simulation()
    missing = sorted(n for n in declared() if not hasattr(sim, n))
    assert missing == []


def test_the_check_catches_an_undeclared_name():
    class Leaky(SimulationState):
        def f(self):
            return self.lanes, self.secret_of_init

    assert undeclared(Leaky) == {"secret_of_init"}


def test_every_declared_name_is_used_by_a_part():
    used = set().union(*(self_names(p) for p in PARTS))
    assert sorted(declared() - used) == []
