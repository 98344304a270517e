"""CSV logs: the documented header, read and written.

Header (one line, comma-separated, any column order; lines starting with ``#`` are
comments)::

    t, q1..qn, [v1..vn], [tau1..taun], [f1..fn | fx, fy, fz], [f_d]

A name may carry its unit in brackets, ``q1[deg]``. Units accepted (converted to SI):
``t``: s, ms, us, ns; ``q``: rad, deg, m, mm; ``v``: rad/s, deg/s, m/s, mm/s; ``tau`` and
``f``: N, N·m (also ``Nm``, ``N*m``); ``f_d``: N, N·m. Without a unit a column is SI
(s, rad or m, N or N·m) and positions are taken to be in the plant's unit. Positions and
velocities in length units with torques in N·m (or angles with N) are a unit mismatch,
as are joints with different units.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

from app.logs.log import Log, LogError

_TIME = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_POS = {"rad": ("rad", 1.0), "deg": ("rad", np.pi / 180), "m": ("m", 1.0), "mm": ("m", 1e-3)}
_VEL = {f"{k}/s": v for k, v in _POS.items()}
_FORCE = {"n": ("m", 1.0), "nm": ("rad", 1.0), "n·m": ("rad", 1.0), "n*m": ("rad", 1.0),
          "n.m": ("rad", 1.0)}
_NAME = re.compile(r"^(t|q|v|tau|f|fx|fy|fz|f_d)(\d*)$")


def _parse_header(cells: list[str], src: str):
    cols = []
    for i, raw in enumerate(cells):
        m = re.fullmatch(r"\s*([A-Za-z_]+\d*)\s*(?:\[([^\]]*)\])?\s*", raw)
        name, unit = (m.group(1), (m.group(2) or "").strip()) if m else (raw.strip(), "")
        nm = _NAME.match(name)
        if not m or not nm or (nm.group(1) in ("q", "v", "tau", "f") and not nm.group(2)) or (
            nm.group(1) in ("t", "fx", "fy", "fz", "f_d") and nm.group(2)
        ):
            raise LogError(
                f"{src}: column {i + 1} {raw.strip()!r} is not one of t, q1..qn, v1..vn, "
                "tau1..taun, f1..fn, fx fy fz, f_d"
            )
        cols.append((nm.group(1), int(nm.group(2)) if nm.group(2) else 0, unit, raw.strip()))
    names = [c[3].split("[")[0].strip() for c in cols]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise LogError(f"{src}: column {sorted(dup)[0]!r} appears twice")
    return cols


def _scale(kind: str, unit: str, src: str, col: str):
    """(SI factor, implied position unit or None) of a column's unit."""
    u = unit.lower().replace(" ", "")
    if kind == "t":
        if u == "":
            return 1.0, None
        if u in _TIME:
            return _TIME[u], None
    elif kind == "q":
        if u == "":
            return 1.0, None
        if u in _POS:
            return _POS[u][1], _POS[u][0]
    elif kind == "v":
        if u == "":
            return 1.0, None
        if u in _VEL:
            return _VEL[u][1], _VEL[u][0]
    else:
        if u == "":
            return 1.0, None
        if u in _FORCE:
            return 1.0, (_FORCE[u][0] if kind in ("tau", "f") else None)
    raise LogError(f"{src}: column {col!r}: unit {unit!r} is not a unit of {kind}")


def read_csv(path: str | Path) -> Log:
    """Read a CSV log (header above); every problem is one :class:`LogError` line."""
    path = Path(path)
    src = path.name
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{src}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    rows = [r for r in csv.reader(line for line in text.splitlines()
                                  if line.strip() and not line.lstrip().startswith("#"))]
    if not rows:
        raise LogError(f"{src}: empty (no header line)")
    cols = _parse_header(rows[0], src)
    data = np.empty((len(rows) - 1, len(cols)))
    for r, row in enumerate(rows[1:]):
        if len(row) != len(cols):
            raise LogError(
                f"{src}: line {r + 2} has {len(row)} values, the header has {len(cols)}"
            )
        for c, cell in enumerate(row):
            try:
                data[r, c] = float(cell)
            except ValueError:
                raise LogError(
                    f"{src}: line {r + 2}, column {cols[c][3]!r}: {cell.strip()!r} is not a number"
                ) from None
    by = {}
    units = set()
    for c, (kind, idx, unit, raw) in enumerate(cols):
        factor, pos_unit = _scale(kind, unit, src, raw)
        if pos_unit is not None:
            units.add((pos_unit, kind, raw))
        by.setdefault(kind, {})[idx] = data[:, c] * factor
    if "t" not in by or "q" not in by:
        raise LogError(f"{src}: the header needs t and q1..qn")
    pos_units = {u for u, _, _ in units}
    if len(pos_units) > 1:
        length = [raw for u, _, raw in units if u == "m"][0]
        angle = [raw for u, _, raw in units if u == "rad"][0]
        raise LogError(f"{src}: unit mismatch: {length!r} is a length unit, {angle!r} an angle's")

    def joints(kind: str):
        if kind not in by:
            return None
        d = by[kind]
        want = list(range(1, len(d) + 1))
        if sorted(d) != want:
            missing = sorted(set(range(1, max(d) + 1)) - set(d))
            raise LogError(
                f"{src}: {kind}{missing[0]} is missing (columns {kind}1..{kind}{max(d)})"
            )
        return np.column_stack([d[i] for i in want])

    q = joints("q")
    f = joints("f")
    f_kind = "joint"
    cart = [k for k in ("fx", "fy", "fz") if k in by]
    if cart:
        if f is not None:
            raise LogError(f"{src}: both f1..fn and fx fy fz; give one of them")
        if len(cart) != 3:
            raise LogError(f"{src}: a Cartesian force needs fx, fy and fz (got {', '.join(cart)})")
        f = np.column_stack([by[k][0] for k in ("fx", "fy", "fz")])
        f_kind = "wrench"
    return Log(
        t=by["t"][0],
        q=q,
        v=joints("v"),
        tau=joints("tau"),
        f=f,
        f_d=by["f_d"][0] if "f_d" in by else None,
        source=src,
        joint_names=[f"j{i + 1}" for i in range(q.shape[1])],
        position_unit=pos_units.pop() if pos_units else None,
        f_kind=f_kind,
    )


def write_csv(log: Log, path: str | Path) -> Path:
    """Write ``log`` with the documented header, units in brackets."""
    path = Path(path)
    pu = log.position_unit or "rad"
    fu = "N" if pu == "m" else "N·m"
    n = log.n_joints
    names = ["t[s]"] + [f"q{i + 1}[{pu}]" for i in range(n)]
    cols = [log.t[:, None], log.q]
    if log.v is not None:
        names += [f"v{i + 1}[{pu}/s]" for i in range(n)]
        cols.append(log.v)
    if log.tau is not None:
        names += [f"tau{i + 1}[{fu}]" for i in range(n)]
        cols.append(log.tau)
    if log.f is not None:
        if log.f_kind == "wrench":
            names += ["fx[N]", "fy[N]", "fz[N]"]
        else:
            names += [f"f{i + 1}[{fu}]" for i in range(n)]
        cols.append(log.f.reshape(len(log.t), -1))
    if log.f_d is not None:
        names.append(f"f_d[{fu}]")
        cols.append(np.asarray(log.f_d).reshape(-1, 1))
    data = np.hstack(cols)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g",
               encoding="utf-8")
    return path
