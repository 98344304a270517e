"""rerun ``.rrd`` files that this tool wrote (``experiment --rrd``, ``log replay``,
``--rerun save:``): one lane's ``/<lane>/<joint>/{p,tau,f,f_d}`` on the ``time`` timeline.

``p`` becomes q, ``tau`` τ, ``f`` the per-joint force, ``f_d`` (the first joint's) f_d; there
are no velocities (they are differentiated when resampled). The lane is chosen by
``lane`` or taken when the file has only one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.logs.log import Log, LogError
from app.traces.recording import read_rrd_scalars

_SIGNALS = ("p", "tau", "f", "f_d")


def read_rrd(path: str | Path, lane: str | None = None) -> Log:
    """One lane of a psmc-tuner ``.rrd`` as a :class:`Log`."""
    path = Path(path)
    src = path.name
    if not path.is_file():
        raise LogError(f"{src}: no such file")
    try:
        scalars = read_rrd_scalars(path)
    except Exception as exc:  # noqa: BLE001 (whatever rerun raises on a foreign file)
        raise LogError(f"{src}: not a readable .rrd file ({type(exc).__name__})") from None
    lanes: dict[str, dict[str, dict[str, tuple]]] = {}
    for entity, series in scalars.items():
        parts = entity.strip("/").split("/")
        if len(parts) == 3 and parts[2] in _SIGNALS:
            lanes.setdefault(parts[0], {}).setdefault(parts[1], {})[parts[2]] = series
    lanes = {k: v for k, v in lanes.items() if any("p" in s for s in v.values())}
    if not lanes:
        raise LogError(f"{src}: no /<lane>/<joint>/p entities (not written by psmc-tuner?)")
    if lane is None:
        if len(lanes) > 1:
            raise LogError(
                f"{src}: several lanes ({', '.join(sorted(lanes))}); choose one with --lane"
            )
        lane = next(iter(lanes))
    if lane not in lanes:
        raise LogError(f"{src}: no lane {lane!r} (lanes: {', '.join(sorted(lanes))})")
    joints = lanes[lane]
    names = sorted(joints, key=lambda j: (len(j), j)) if all(
        j.startswith("j") and j[1:].isdigit() for j in joints) else list(joints)
    t = joints[names[0]]["p"][0]

    def stack(signal):
        cols = []
        for j in names:
            s = joints[j].get(signal)
            if s is None:
                return None
            if len(s[0]) != len(t) or not np.array_equal(s[0], t):
                raise LogError(f"{src}: /{lane}/{j}/{signal} is on another time base than p")
            cols.append(s[1])
        return np.column_stack(cols)

    f_d = stack("f_d")
    return Log(
        t=np.asarray(t, float),
        q=stack("p"),
        tau=stack("tau"),
        f=stack("f"),
        f_d=None if f_d is None else f_d[:, 0],
        source=src,
        joint_names=names,
    )
