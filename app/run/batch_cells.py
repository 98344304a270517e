"""A map's cells as rows of one batch of the 1-DOF loop (:mod:`app.run.batch1dof`), without
a controller object per cell: the preset's lane is packed once and its row repeated, and the
servo's and virtual object's coefficient columns are computed once over the cells' values.
Every row equals what :func:`app.run.batch1dof.pack` makes of that cell's own lane
(``tests/test_pack_cells.py``)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from app.run.batch1dof import (
    BD,
    BT,
    C1,
    C2,
    C3,
    CA,
    CB,
    CS,
    DD,
    E1,
    FF,
    HT,
    JT2,
    KP,
    LI,
    MT2,
    SPIDF,
    TS,
    Batch,
    pack,
)
from app.run.loop import Lane
from controllers import SPID, Admittance, make_controller


def _servo_columns_vec(servo, N: int) -> np.ndarray:
    """:func:`_servo_columns` of a servo whose gains are ``(N,)`` rows: ``(N, 16)``, one row
    per cell, the same coefficient arithmetic done once on arrays (IEEE +, -, ×, ÷ give
    each element what the scalar path gives that cell)."""
    col = np.zeros((N, 16))

    def row(x):
        return np.broadcast_to(np.asarray(x, dtype=float).reshape(-1), (N,))

    if isinstance(servo, SPID):
        col[:, SPIDF] = 1.0
        for j, x in zip((MT2, BT, KP, LI, FF), servo.coefficient_arrays):
            col[:, j] = row(x)
        col[:, TS] = servo.dt
    else:
        for j, x in zip((CS, C1, C2, C3, DD, MT2, HT, JT2, E1, BD, FF),
                        servo.coefficient_arrays):
            col[:, j] = row(x)
        col[:, TS] = servo.T2
    return col


def pack_cells(
    lane: Lane,
    variant: str,
    duration: float,
    dt: float = 1e-3,
    hand_motion=None,
    f_d: Sequence[float] | None = None,
    gains: dict | None = None,
    virtual_object: dict | None = None,
) -> Batch:
    """One :class:`Batch` row per cell of a parameter grid, without an object per cell.

    ``lane`` (for which :func:`batch_reason` is None) is packed once as :func:`pack` packs
    it; its row is repeated, and the servo's coefficient columns are replaced by those of
    ``make_controller(variant, lane's gains with gains[name] = values, dt, N)``, one servo
    whose gains are ``(N,)`` rows (validated once), and the virtual object's ``(c_a, c_b)``
    by those of ``Admittance(m, b, dt, N)`` when ``virtual_object`` gives ``m`` and/or
    ``b``. Every row equals what :func:`pack` makes of that cell's own lane (the servo and
    admittance state after ``reset`` does not depend on the gains, m or b), so each cell
    runs as ``run_1dof`` runs it, to the bit (``tests/test_pack_cells.py``).

    Args:
        gains: ``{gain name: (N,) values}`` for the gain axes (others stay the lane's).
        virtual_object: ``{"m" and/or "b": (N,) values}``.

    Raises:
        ValueError: the rows do not all have N values; GainError for a value out of range.
    """
    gains, virtual_object = dict(gains or {}), dict(virtual_object or {})
    sizes = {np.size(v) for v in (*gains.values(), *virtual_object.values())}
    if len(sizes) != 1:
        raise ValueError(f"pack_cells needs one (N,) row per parameter, got sizes {sorted(sizes)}")
    (N,) = sizes
    one = pack([lane], duration, dt, hand_motion, f_d=f_d)
    C = np.repeat(one.C, N, axis=0)
    S = np.repeat(one.S, N, axis=0)
    base = lane.servo.gains
    g = base.replace(**{k: np.asarray(v, dtype=float).reshape(N) for k, v in gains.items()})
    servo = make_controller(variant, g, dt, N) if gains else lane.servo
    if gains:
        if type(servo) is not type(lane.servo):
            raise ValueError(f"variant {variant!r} is not the lane's {type(lane.servo).__name__}")
        C[:, :16] = _servo_columns_vec(servo, N)
    F = np.broadcast_to(np.asarray(servo.effective_gains.F, dtype=float).reshape(-1), (N,)).copy()
    if virtual_object:
        adm = lane.admittance
        m = np.asarray(virtual_object.get("m", adm.m), dtype=float).reshape(-1)
        b = np.asarray(virtual_object.get("b", adm.b), dtype=float).reshape(-1)
        cells_adm = Admittance(np.broadcast_to(m, (N,)).copy(), np.broadcast_to(b, (N,)).copy(),
                               dt, N)
        ca, cb = cells_adm.coefficient_arrays
        C[:, CA] = np.broadcast_to(ca, (N,))
        C[:, CB] = np.broadcast_to(cb, (N,))
    db = np.repeat(one.db, N, axis=0) if one.db is not None else None
    z = np.zeros(N, np.int64)
    return Batch(C, S, one.fd, z + one.fd_row[0], one.hoff, z + one.h_row[0], one.noise,
                 z + one.z_row[0], [lane.name] * N, F, db)
