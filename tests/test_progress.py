"""The compute helpers shared by the map, the robust run and the robust map: the executor a
compute owns or borrows (app.map.executors.executor_for) and its progress (Progress)."""

from __future__ import annotations

import io

import pytest

from app.map import executors
from app.map.executors import Progress, SerialExecutor, executor_for


def test_progress_calls_back_with_the_running_count():
    seen = []
    with Progress(lambda done, total: seen.append((done, total)), 7) as prog:
        for n in (3, 0, 4):
            prog.add(n)
    assert seen == [(3, 7), (3, 7), (7, 7)]
    assert prog.done == 7


def test_progress_off_and_bar():
    with Progress(False, 5) as prog:
        prog.add(5)
    assert prog.done == 5
    with Progress(True, 2, desc="t", file=io.StringIO()) as bar:  # a tqdm bar, drawn aside
        bar.add(1)
        bar.add(1)
    assert bar._bar.n == 2


@pytest.fixture
def tracked(monkeypatch):
    """SerialExecutor replaced by one that records its close() calls in ``tracked.closed``."""

    class Tracked(SerialExecutor):
        closed: list = []

        def close(self):
            Tracked.closed.append(self)

    monkeypatch.setattr(executors, "SerialExecutor", Tracked)
    return Tracked


def test_a_named_executor_is_closed_a_given_one_kept_open(tracked):
    with executor_for("serial") as ex:
        assert isinstance(ex, tracked) and not tracked.closed
    assert tracked.closed == [ex]
    mine = tracked()
    with executor_for(mine) as ex2:
        assert ex2 is mine
    assert tracked.closed == [ex]  # not closed: the caller's


def test_a_named_executor_is_closed_when_the_compute_raises(tracked):
    with pytest.raises(RuntimeError, match="boom"):
        with executor_for("serial"):
            raise RuntimeError("boom")
    assert len(tracked.closed) == 1
