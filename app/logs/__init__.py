"""Your data: read robot logs (CSV, MCAP ROS 2 bags, this tool's .rrd), record them from
the simulator, replay them through a preset, and fit the preset's plant to them."""

from __future__ import annotations

from pathlib import Path

from app.logs.log import Log, LogError, check_log, resample

FORMATS = ("csv", "mcap", "rrd")


def read_log(path: str | Path, fmt: str | None = None, **topics) -> Log:
    """Read a log by its suffix (``.csv``, ``.mcap``, ``.rrd``) or ``fmt``, then check it.

    ``topics``: ``joint_topic``, ``wrench_topic``, ``fd_topic`` (MCAP), ``lane`` (rrd).
    """
    path = Path(path)
    kind = fmt or path.suffix.lower().lstrip(".")
    if kind not in FORMATS:
        raise LogError(f"{path.name}: unknown log format {kind!r} (allowed: {', '.join(FORMATS)})")
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    if kind == "csv":
        from app.logs.csvlog import read_csv

        log = read_csv(path)
    elif kind == "mcap":
        from app.logs.mcaplog import read_mcap

        log = read_mcap(path, **{k: v for k, v in topics.items() if k != "lane"})
    else:
        from app.logs.rrdlog import read_rrd

        log = read_rrd(path, topics.get("lane"))
    return check_log(log)


__all__ = ["FORMATS", "Log", "LogError", "check_log", "read_log", "resample"]
