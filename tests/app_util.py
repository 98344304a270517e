"""Helpers the web app's tests share: a TunerApp on a free port driven by a test
(:class:`Tuner`), and small readers of the simulation's state."""

from __future__ import annotations

import numpy as np
import viser
from browser_util import FakeViserClient, free_port, wait_until

from app.server.app import TunerApp
from app.sim import Simulation


def lane_snap(sim, i: int = 0) -> dict:
    return sim.snapshot()["lanes"][i]


def gains_dict(g) -> dict:
    return {k: np.array(v, dtype=float) for k, v in g.as_dict().items()}


def joint_values(value, dof: int) -> np.ndarray:
    """A gain or virtual-object value (scalar or per joint) as one value per joint."""
    return np.broadcast_to(np.asarray(value, dtype=float), (dof,)).copy()


def assert_same_gains(a, b) -> None:
    da, db = gains_dict(a), gains_dict(b)
    assert da.keys() == db.keys()
    for k in da:
        np.testing.assert_array_equal(da[k], db[k], err_msg=f"gain {k}")


class Tuner:
    """A TunerApp on a free port (rerun off), its Simulation stepped by the test."""

    def __init__(self, preset=None) -> None:
        self.port = free_port()
        self.server = viser.ViserServer(host="127.0.0.1", port=self.port, verbose=False)
        self.sim = Simulation(preset)
        self.app = TunerApp(self.server, self.sim)  # with its 30 Hz display thread
        self.clients: list[FakeViserClient] = []

    def client(self) -> FakeViserClient:
        c = FakeViserClient(self.port)
        self.clients.append(c)
        wait_until(lambda: len(self.server.get_clients()) >= len(self.clients), 20,
                   "the tab to connect")
        return c

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.app.close()
        self.sim.stop()
        self.server.stop()


def uuid(handle) -> str:
    return handle._impl.uuid
