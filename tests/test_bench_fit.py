"""The bench's *fit* section runs the fit on recorded logs and reports its time."""

from __future__ import annotations

from app.bench import fit
from app.bench.runner import EXTENSION_MODULES, BenchContext


def test_fit_section_times_both_plants():
    rows = fit.fit_section(BenchContext(quick=True, repeats=1, scale=0.01))
    assert [r.section for r in rows] == ["fit", "fit"]
    assert all(r.value > 0 and r.unit == "s" and "(--quick)" in r.name for r in rows)
    assert "1-DOF" in rows[0].name and "UR5" in rows[1].name
    assert "delay 1" in rows[0].note  # the recorded lag is found even on 2 s
    assert "app.bench.fit" in EXTENSION_MODULES
