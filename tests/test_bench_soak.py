"""``psmc-tuner bench --soak``: the machinery, on a short run (a real soak takes 10 min and is
not part of pytest)."""

from __future__ import annotations

import pytest

from app.bench import runner, soak
from app.traces.viewer_process import stop_process


def test_soak_samples_a_real_serve_process_and_reports_rows():
    result = soak.soak(3.0, rerun="off", interval=0.5)
    assert result.rerun == "--rerun off" and result.memory == "default"
    s = result.samples
    assert len(s) >= 3 and s[0].t == pytest.approx(0.0, abs=0.5) and s[-1].t >= 3.0
    assert all(x.rss > 50e6 for x in s)  # python + numpy + pinocchio + viser: far above 50 MB
    assert s[-1].cpu > s[0].cpu  # it simulates while sampled
    rows = soak.soak_rows(result, limit_bytes=None)
    names = [r.name for r in rows]
    assert names[:3] == ["RSS at start (server answers)", "RSS at end", "RSS growth, start to end"]
    assert rows[0].value == pytest.approx(s[0].rss / 1e6)
    assert rows[2].value == pytest.approx((s[-1].rss - s[0].rss) / 1e6)


@pytest.mark.parametrize("memory, expected", [
    (None, 256 * 2**20), ("1GiB", 2**30), ("500MB", 500e6), ("10%", None),
])
def test_limit_in_bytes(memory, expected):
    assert soak.limit_in_bytes(memory) == expected


def test_soak_flag_rejects_bad_values(capsys):
    for argv in (["--soak", "0"], ["--soak", "60", "--soak-rerun-memory", "lots"]):
        with pytest.raises(SystemExit) as exc:
            runner.main(argv)
        assert exc.value.code == 2
    assert "is not a size" in capsys.readouterr().err


def _child(ignore_term: bool):
    """A python child that says 'ready' once its SIGTERM handling is set, then sleeps."""
    import subprocess
    import sys

    code = ("import signal, sys, time\n"
            + ("signal.signal(signal.SIGTERM, signal.SIG_IGN)\n" if ignore_term else "")
            + "print('ready', flush=True)\ntime.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def test_stop_process_signals_then_kills_one_that_ignores_the_signal():
    import signal

    polite = _child(ignore_term=False)
    stop_process(polite, signal.SIGTERM, timeout=20.0)
    assert polite.returncode == -signal.SIGTERM  # it ended by the signal, not killed
    stubborn = _child(ignore_term=True)
    stop_process(stubborn, signal.SIGTERM, timeout=0.5)
    assert stubborn.returncode == -signal.SIGKILL
    stop_process(stubborn)  # a process that has ended: nothing to do, no error
    assert stubborn.returncode == -signal.SIGKILL
    for p in (polite, stubborn):
        p.stdout.close()
