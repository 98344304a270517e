"""Rerun traces of the closed loop: .rrd files of whole runs and a live stream for the server.

Every signal of every lane is logged at full rate as its own scalar entity::

    /<lane>/<joint>/{tau, f, f_d, p, p_d, sigma, saturated}

``lane`` is the lane's name made path-safe (``"PSMC2+AFF"`` -> ``psmc2_aff``) and ``joint`` is
the joint's name or ``j1, j2, ...``. Time is the duration timeline ``time`` in [s] (saved files
also carry the sequence timeline ``step``, the sample index k; in a live stream ``time`` is the
simulation time plus an offset that grows at each reset, so runs do not draw over each other).
``saturated`` is 1.0 while ``|τ| = F`` and 0.0 otherwise. Units follow the plant: [N], [m] for
the 1-DOF arc, [N·m], [rad] per arm joint.

Samples are sent column-wise, never one ``rr.log`` per sample: ``save_traces_rrd`` calls
``rr.RecordingStream.send_columns`` once per entity; the live stream sends one Arrow record batch
per lane and send (``send_record_batch``), which rerun splits into one chunk per entity. That
carries the same columns as ``send_columns`` (same component descriptors) at about half the cost.
It runs on a worker thread that merges the queued blocks of each lane and sends at most every
``send_interval_s``: rerun's cost is per chunk, nearly independent of the number of samples, so
the simulation loop only pays for a copy of each block.

The blueprint overlays the lanes: one ``TimeSeriesView`` per signal (f with f_d as the grey
reference, τ, p with p_d, σ, saturated), grouped in one tab per joint, so PSMC2 vs PSMC vs SPID
reads like the paper's Fig. 5, 6 and 8.

Each recording has its own ``rr.RecordingStream``; the global recording is never touched.

Modules: ``common`` (signal names, entity paths, the ``--rerun`` modes and errors),
``blueprint`` (the layout and the legend styles), ``recording`` (.rrd files of whole runs, and
reading them back), ``live`` (:class:`LiveStream`, the server's sink), ``log_queue`` (its
queue of blocks and the worker that sends them), ``viewer_process`` (ports and the viewer's
processes). What logging costs is
measured in :mod:`app.bench.traces`.
"""

from app.traces.blueprint import LANE_COLORS, REFERENCE_COLOR, VIEWS, make_blueprint
from app.traces.common import (
    DEFAULT_SERVER_MEMORY,
    MODES,
    SIGNALS,
    RerunMemoryError,
    RerunMode,
    RerunModeError,
    RerunUnavailableError,
    entity_path,
    joint_keys,
    lane_key,
    lane_keys,
    parse_memory_limit,
    parse_rerun_mode,
)
from app.traces.live import RESET_GAP_S, LiveStream
from app.traces.log_queue import LiveStats
from app.traces.recording import read_rrd_scalars, save_traces_rrd
from app.traces.viewer_process import free_port, viewer_url

__all__ = [
    "DEFAULT_SERVER_MEMORY",
    "RerunMemoryError",
    "parse_memory_limit",
    "LANE_COLORS",
    "MODES",
    "REFERENCE_COLOR",
    "RESET_GAP_S",
    "SIGNALS",
    "VIEWS",
    "LiveStats",
    "LiveStream",
    "RerunMode",
    "RerunModeError",
    "RerunUnavailableError",
    "entity_path",
    "free_port",
    "joint_keys",
    "lane_key",
    "lane_keys",
    "make_blueprint",
    "parse_rerun_mode",
    "read_rrd_scalars",
    "save_traces_rrd",
    "viewer_url",
]
