"""app/bench/ runs, measures what it says and reports targets; no timing thresholds here."""

from __future__ import annotations

import json
import re

import pytest

from app.bench import core, runner, server, task
from app.bench.runner import BenchContext, Row
from controllers import Gains, make_controller


@pytest.fixture
def tiny():
    return BenchContext(quick=True, repeats=1, scale=0.01)


def test_floor_is_the_same_law_as_the_product(tiny):
    rows = core.controller_section(tiny)
    floor = rows[0]
    assert floor.name.startswith("floor") and floor.value > 0 and floor.ratio == 1.0
    mismatch = float(re.search(r"same τ as psmc2\+aff to (\S+) N", floor.note).group(1))
    assert mismatch <= 1e-9 * core.PAPER_GAINS["F"]
    names = [r.name for r in rows[1:]]
    for v in ("psmc2+aff", "psmc2", "psmc+aff", "psmc", "spid+aff", "spid"):
        assert f"{v}: step_scalar()" in names and f"{v}: step() on (1,) arrays" in names
    assert all(r.value > 0 and r.ratio > 0 for r in rows)
    assert tiny.figures["floor_s"] == pytest.approx(floor.value * 1e-6)


def test_floor_loop_matches_controller_step_scalar():
    seq = core.bench_inputs(3000)
    ctrl = make_controller("psmc2+aff", Gains(**core.PAPER_GAINS), core.DT, 1)
    ctrl.reset([seq[0][0]], [seq[0][1]])
    taus = [ctrl.step_scalar(pd, p) for pd, p in seq]
    last = core._floor_loop(seq, T=core.DT, **core.PAPER_GAINS)
    assert last == pytest.approx(taus[-1], abs=1e-9 * 20.0)
    assert abs(taus[-1]) > 0.1
    saturated = sum(abs(t) >= 20.0 for t in taus) / len(taus)
    assert 0.05 < saturated < 0.95  # both branches of (36d) are timed


def test_closed_loop_and_batch_rows_carry_targets(tiny):
    rows = core.closed_loop_section(tiny) + core.batch_section(tiny)
    with_target = [r for r in rows if r.target]
    assert len(with_target) == 7  # 1 closed loop + 6 batched variants
    for r in with_target:
        assert r.status in ("PASS", "MISS") and r.value > 0
    loop = with_target[0]
    assert loop.ratio == pytest.approx(tiny.figures["closed_loop_floor_ratio"])
    assert (loop.status == "PASS") == (loop.ratio <= core.CLOSED_LOOP_MAX_FLOOR_RATIO)
    for r in with_target[1:]:
        assert r.unit == "lane-steps/s"
        assert (r.status == "PASS") == (r.value >= core.BATCH_MIN_LANE_STEPS)
    assert not any(r.status == "n/a" for r in rows), [r for r in rows if r.status == "n/a"]


def test_register_extension_and_failing_section(monkeypatch, tiny):
    monkeypatch.setattr(runner, "SECTIONS", [])

    @runner.register
    def mine(ctx):
        return [Row("arm", "aba", ctx.per_step(lambda n: sum(range(n)), 100) * 1e6, "µs/step")]

    @runner.register
    def broken(ctx):
        raise RuntimeError("no robot")

    runner.register(mine)  # registering twice keeps one
    assert runner.SECTIONS == [mine, broken]
    rows = runner.run_sections(tiny)
    assert rows[0].name == "aba" and rows[0].value > 0
    assert rows[1].status == "n/a" and "RuntimeError: no robot" in rows[1].note
    table = runner.format_table(rows)
    assert "== arm ==" in table and "n/a" in table


def test_main_prints_table_writes_json_and_exits_0(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "EXTENSION_MODULES", ["app.no_such_bench_module"])
    out = tmp_path / "bench.json"
    assert runner.main(["--quick", "--repeats", "1", "--only", "batch", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "batched servo, 10000 lanes" in text and "targets:" in text
    data = json.loads(out.read_text())
    assert len(data["rows"]) == 6 and data["quick"] is True
    assert all(r["status"] in ("PASS", "MISS") for r in data["rows"])


def test_main_rejects_bad_repeats(capsys):
    with pytest.raises(SystemExit) as exc:
        runner.main(["--repeats", "0"])
    assert exc.value.code == 2


def test_serve_cpu_probe_measures_a_playing_compare_server():
    """The serve-process probe starts serve(compare=True) with no tab open, and what it
    measures is that process simulating its three lanes (CPU time > 0, time advancing)."""
    r = server.serve_cpu("off", compare=True, seconds=1.0, warm=1.0)
    assert r["lanes"] == 3 and r["clients"] == 0 and not r["rerun"]
    assert r["cpu"] > 0.0 and r["wall"] >= 1.0
    assert r["sim"] > 0.0 and r["missed"] >= 0


def test_task_space_section_reports_the_ratio_to_the_joint_step(tiny):
    rows = task.task_section(tiny)
    by_name = {r.name: r for r in rows}
    step = by_name["task-space closed-loop step"]
    assert step.status in ("PASS", "MISS") and step.value > 0
    ratio = tiny.figures["task.step_s"] / tiny.figures["task.joint_step_s"]
    assert f"{ratio:.2f}x joint-space step" in step.note
    assert (step.status == "PASS") == (ratio <= task.TASK_RATIO_MAX)
    assert by_name["bare pinocchio.aba"].value > 0
    assert "app.bench.task" in runner.EXTENSION_MODULES
