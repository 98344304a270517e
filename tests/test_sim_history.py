"""The in-page plots' history ring stays in time order (issue: after missed samples the
τ, f, p plots drew lines from the newest samples back to samples ~10 s older).

Cause: the sim thread reads blocks for rerun (``History.since`` -> ``flush``) without the
simulation's lock while the display thread reads the plots (``history()`` -> ``flush``).
Two flushes of the same queue each advanced the write index by the chunk, so a chunk of
rows one ring length old stayed inside the window. A loaded machine (the one that missed
samples) makes the overlap likely.
"""

from __future__ import annotations

import threading

import numpy as np
from browser_util import free_port

from app.run.arm_lanes import KernelSample
from app.run.loop import StepSample
from app.server.app import TunerApp
from app.server.panel import PanelMixin
from app.server.panel_ranges import PLOT_SIGNALS, PLOT_WINDOW
from app.sim import History, SimConfig, Simulation

DT = 1e-3


def sample(k: int, dof: int = 2) -> StepSample:
    z = np.full(dof, float(k))
    return StepSample(z, z, z, z, z, z, np.zeros(dof, bool))


class Interrupting:
    """A sample whose ``p`` runs another flush while the first is copying: the exact
    interleaving of the display thread's flush inside the sim thread's."""

    def __init__(self, inner: StepSample, history: History) -> None:
        self._inner, self._history, self._fired = inner, history, False

    def __getattr__(self, name):
        if name == "p" and not self._fired:
            self._fired = True
            self._history.flush()
        return getattr(self._inner, name)


def assert_time_axis(t: np.ndarray, window: float) -> None:
    assert t.size > 1
    assert np.all(np.diff(t) > 0), "time axis goes back"
    assert t[-1] - t[0] <= window + 1e-9, f"spans {t[-1] - t[0]:.3f} s > {window} s"


def test_a_flush_inside_a_flush_writes_each_sample_once():
    cap = 1000
    h = History(cap, 2)
    k = 0
    for _ in range(3 * cap + 500):  # wrap the ring several times first
        h.append(k * DT, sample(k))
        k += 1
    for _ in range(20):
        for i in range(History.CHUNK - 1):
            s = sample(k)
            h.append(k * DT, Interrupting(s, h) if i == 5 else s)
            k += 1
        h.append(k * DT, sample(k))  # the chunk is full: flush
        k += 1
    assert h.count == k
    t, d, end = h.since(0)
    assert end == k
    np.testing.assert_array_equal(t, np.arange(k - cap, k) * DT)
    np.testing.assert_array_equal(d["p"][:, 0], np.arange(k - cap, k))
    t5, _ = h.last(0.5, DT)
    assert_time_axis(t5, 0.5)


class NullLive:
    """A live stream that takes the blocks and does nothing (rerun off, reads kept)."""

    def __init__(self) -> None:
        self.blocks = 0

    def reset_blueprint(self, lanes, joints) -> None:
        pass

    def log_block(self, lane, t, signals) -> None:
        self.blocks += 1
        assert np.all(np.diff(t) > 0)


def test_plotted_time_axis_increases_and_spans_the_window_while_the_sim_runs_behind():
    """The sim thread runs at 10× real time (more than this machine can: it misses
    samples) and logs to a live stream while this thread reads the plots' history, as
    the display thread does, and feeds it to the panel's plot code."""
    class Plot:
        def __init__(self) -> None:
            self.data = None
            self.series = ({"label": "t"}, {}, {}, {})
            self.scales = {}

    class Panel(PanelMixin):
        def __init__(self) -> None:
            self.plot_joint = type("D", (), {"value": "1"})()
            self.plots = {s: Plot() for s in ("tau", "f", "p")}

    live = NullLive()
    sim = Simulation(live=live, config=SimConfig(history_seconds=2.0, rerun_block_seconds=0.01))
    panel = Panel()
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.speed = 10.0
    sim.start()
    sim.play()
    reads = 0
    try:
        for _ in range(400):
            h = sim.history(1.0, ("tau", "f", "p"))
            (lane,) = h.values()
            if lane["t"].size > 1:
                assert_time_axis(lane["t"], 1.0)
                panel.update_plots(h)
                x = panel.plots["tau"].data[0]  # seconds before the newest sample
                assert_time_axis(x, 1.0)
                assert x[-1] == 0.0
                reads += 1
            threading.Event().wait(0.002)
    finally:
        sim.stop()
    assert reads > 100 and live.blocks > 10


def test_the_page_plots_a_fixed_window_ending_now():
    """The x axis the page draws is fixed to [-window, 0] (time before the newest sample):
    viser's uPlot keeps an auto-ranged x axis at relative bounds that drift when the chart
    is re-created, so an auto range could show far more than the window."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    sim = Simulation()
    try:
        app = TunerApp(server, sim, start_thread=False)
        sim.hand_displacement = [0.05, 0.0, 0.0]
        sim.advance(7.0)
        app.update_plots(sim.history(PLOT_WINDOW, PLOT_SIGNALS))
        for plot in app.plots.values():
            x_scale = plot.scales["x"]
            assert x_scale["auto"] is False and tuple(x_scale["range"]) == (-PLOT_WINDOW, 0.0)
            x = np.asarray(plot.data[0])
            assert_time_axis(x, PLOT_WINDOW)
            assert x[-1] == 0.0 and x[0] >= -PLOT_WINDOW
            assert x[-1] - x[0] > 0.9 * PLOT_WINDOW  # the whole window is drawn
    finally:
        sim.stop()
        server.stop()


def test_kernel_samples_are_stacked_block_by_block_to_the_same_rows():
    """Samples of the compiled arm lanes carry their signals as one block; the ring stacks
    the blocks and stores the same rows as it does from plain samples of the same values."""
    rng = np.random.default_rng(3)
    fast, plain = History(300, 4), History(300, 4)
    for k in range(700):  # wraps the ring twice, in chunks and a partial chunk
        block = rng.normal(size=(8, 4))
        block[7] = rng.random(4) < 0.5
        s = KernelSample(block)
        fast.append(k * 1e-3, s)
        plain.append(k * 1e-3, StepSample(*(block[i].copy() for i in range(6)), block[7] != 0))
    assert fast.pending_bounded(10.0) == plain.pending_bounded(10.0)
    t1, d1 = fast.last(0.3, 1e-3)
    t2, d2 = plain.last(0.3, 1e-3)
    np.testing.assert_array_equal(t1, t2)
    for name in History.SIGNALS:
        np.testing.assert_array_equal(d1[name], d2[name], err_msg=name)
    assert d1["saturated"].dtype == bool and d1["saturated"].any()
