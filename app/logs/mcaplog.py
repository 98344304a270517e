"""MCAP ROS 2 bags: read with ``mcap`` + ``mcap-ros2-support`` (no hand-written CDR), and
written with ``mcap_ros2.writer`` (the real message definitions).

Topics used:

- ``sensor_msgs/msg/JointState``: ``position`` → q, ``velocity`` → v, ``effort`` → τ
  (ROS units: rad or m, rad/s or m/s, N·m or N). Its times are the log's time base.
- ``geometry_msgs/msg/WrenchStamped`` (optional): ``wrench.force`` → the Cartesian force
  from the robot to the environment; on a 1-DOF plant ``force.x`` is the force along the
  joint. Interpolated linearly onto the joint states' times.
- ``std_msgs/msg/Float64`` (optional): f_d, interpolated likewise.

A topic is chosen by flag (``--joint-topic``, ``--wrench-topic``, ``--fd-topic``) or, without
one, guessed when exactly one topic of that type is in the bag; other topics are ignored.
Times are the message's ``header.stamp``, or the log time where the stamp is zero.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

from app.logs.log import Log, LogError

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH = "geometry_msgs/msg/WrenchStamped"
FLOAT64 = "std_msgs/msg/Float64"

_SEP = "=" * 80
_HEADER = """MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
""" + _SEP + """
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
#: The message definitions as ROS 2 stores them in a bag (dependencies appended).
MSGDEFS = {
    JOINT_STATE: "std_msgs/Header header\nstring[] name\nfloat64[] position\n"
    "float64[] velocity\nfloat64[] effort\n" + _SEP + "\n" + _HEADER,
    WRENCH: "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n" + _SEP + "\n" + _HEADER
    + _SEP + "\nMSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\n"
    "geometry_msgs/Vector3 torque\n" + _SEP + "\nMSG: geometry_msgs/Vector3\n"
    "float64 x\nfloat64 y\nfloat64 z\n",
    FLOAT64: "float64 data\n",
}


def _topics(path: Path, src: str) -> dict[str, str]:
    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except OSError as exc:
        raise LogError(f"{src}: cannot read ({exc.strerror or exc})") from None
    except (McapError, ValueError, EOFError, Exception) as exc:  # noqa: BLE001 (any bad file)
        raise LogError(f"{src}: not a readable MCAP file ({type(exc).__name__})") from None
    if summary is None:
        raise LogError(f"{src}: MCAP file without a summary (was it closed properly?)")
    return {
        ch.topic: summary.schemas[ch.schema_id].name
        for ch in summary.channels.values()
        if ch.schema_id in summary.schemas
    }


def _choose(topics: dict[str, str], kind: str, flag: str, chosen: str | None, src: str,
            required: bool) -> str | None:
    if chosen is not None:
        if chosen not in topics:
            raise LogError(
                f"{src}: no topic {chosen!r} (topics: {', '.join(sorted(topics)) or 'none'})"
            )
        if topics[chosen] != kind:
            raise LogError(f"{src}: topic {chosen!r} is {topics[chosen]}, not {kind}")
        return chosen
    found = sorted(t for t, k in topics.items() if k == kind)
    if len(found) > 1:
        raise LogError(f"{src}: several {kind} topics ({', '.join(found)}); choose one with {flag}")
    if not found:
        if required:
            raise LogError(f"{src}: no {kind} topic in the bag")
        return None
    return found[0]


def _stamp(msg, log_time_ns: int) -> int:
    st = msg.header.stamp
    ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    return ns if ns else int(log_time_ns)


def read_mcap(
    path: str | Path,
    joint_topic: str | None = None,
    wrench_topic: str | None = None,
    fd_topic: str | None = None,
) -> Log:
    """Read a ROS 2 bag into a :class:`Log` (time from the first joint state)."""
    path = Path(path)
    src = path.name
    topics = _topics(path, src)
    jt = _choose(topics, JOINT_STATE, "--joint-topic", joint_topic, src, True)
    wt = _choose(topics, WRENCH, "--wrench-topic", wrench_topic, src, False)
    ft = _choose(topics, FLOAT64, "--fd-topic", fd_topic, src, False)
    t, q, v, e, names = [], [], [], [], None
    fh = None
    wt_t, wt_f, fd_t, fd_v = [], [], [], []
    try:
        fh = open(path, "rb")
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, record, msg in reader.iter_decoded_messages(
            topics=[x for x in (jt, wt, ft) if x], log_time_order=True
        ):
            topic = channel.topic
            if topic == jt:
                if names is None:
                    names = list(msg.name)
                elif list(msg.name) != names:
                    raise LogError(
                        f"{src}: {jt} message {len(t)} names joints {list(msg.name)}, "
                        f"the first named {names}"
                    )
                n = len(msg.position)
                if n == 0:
                    raise LogError(f"{src}: {jt} message {len(t)} has no positions")
                t.append(_stamp(msg, record.log_time))
                q.append(list(msg.position))
                v.append(list(msg.velocity))
                e.append(list(msg.effort))
            elif topic == wt:
                wt_t.append(_stamp(msg, record.log_time))
                f = msg.wrench.force
                wt_f.append((f.x, f.y, f.z))
            else:
                fd_t.append(int(record.log_time))
                fd_v.append(msg.data)
    except LogError:
        raise
    except Exception as exc:  # noqa: BLE001 (a corrupt bag, whatever the decoder raises)
        raise LogError(f"{src}: cannot decode {jt}: {type(exc).__name__}: {exc}") from None
    finally:
        if fh is not None:
            fh.close()
    if len(t) < 3:
        raise LogError(f"{src}: {jt} has {len(t)} messages, needs at least 3")
    nj = len(q[0])
    for name, rows in (("position", q), ("velocity", v), ("effort", e)):
        lens = {len(r) for r in rows}
        if name != "position" and lens == {0}:
            continue
        if lens != {nj}:
            i = next(i for i, r in enumerate(rows) if len(r) != nj)
            raise LogError(
                f"{src}: {jt} message {i} has {len(rows[i])} {name} values, "
                f"message 0 has {nj} positions"
            )
    ns0 = t[0]
    t_arr = np.array([x - ns0 for x in t], dtype=float) * 1e-9  # exact in ns, then seconds
    log = Log(
        t=t_arr,
        q=np.array(q, float),
        v=np.array(v, float) if v[0] else None,
        tau=np.array(e, float) if e[0] else None,
        source=src,
        joint_names=names or [f"j{i + 1}" for i in range(nj)],
    )
    if wt_t:
        log.f = _onto(t_arr, (np.array(wt_t) - ns0) * 1e-9, np.array(wt_f), src, wt)
        if nj == 1:
            log.f = log.f[:, :1]
        else:
            log.f_kind = "wrench"
    if fd_t:
        fd_s = (np.array(fd_t) - ns0) * 1e-9
        log.f_d = _onto(t_arr, fd_s, np.array(fd_v)[:, None], src, ft)[:, 0]
    return log


def _onto(t: np.ndarray, ts: np.ndarray, values: np.ndarray, src: str, topic: str) -> np.ndarray:
    order = np.argsort(ts, kind="stable")
    ts, values = ts[order], values[order]
    if len(ts) < 2:
        raise LogError(f"{src}: {topic} has {len(ts)} message(s), needs at least 2")
    return np.column_stack([np.interp(t, ts, values[:, j]) for j in range(values.shape[1])])


def write_mcap(
    log: Log,
    path: str | Path,
    joint_topic: str = "/joint_states",
    wrench_topic: str = "/wrench",
    fd_topic: str = "/f_d",
    t0_ns: int = 1_700_000_000_000_000_000,
) -> Path:
    """Write ``log`` as a ROS 2 bag: JointState, WrenchStamped (if f is a Cartesian force or
    the log has one joint; per-joint forces of an arm have no standard message and are left
    out), Float64 (if f_d)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = log.n_joints
    with open(path, "wb") as fh:
        w = Writer(fh)
        js = w.register_msgdef(JOINT_STATE, MSGDEFS[JOINT_STATE])
        wrench = log.f is not None and (log.f_kind == "wrench" or n == 1)
        ws = w.register_msgdef(WRENCH, MSGDEFS[WRENCH]) if wrench else None
        fs = w.register_msgdef(FLOAT64, MSGDEFS[FLOAT64]) if log.f_d is not None else None
        names = log.joint_names or [f"j{i + 1}" for i in range(n)]
        for k, tk in enumerate(log.t):
            ns = t0_ns + int(round(tk * 1e9))
            stamp = {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
            header = {"stamp": stamp, "frame_id": ""}
            w.write_message(joint_topic, js, {
                "header": header,
                "name": names,
                "position": [float(x) for x in log.q[k]],
                "velocity": [] if log.v is None else [float(x) for x in log.v[k]],
                "effort": [] if log.tau is None else [float(x) for x in log.tau[k]],
            }, log_time=ns, sequence=k)
            if ws is not None:
                fk = np.zeros(3)
                row = np.asarray(log.f[k], float).ravel()
                fk[: min(3, row.size)] = row[:3]
                w.write_message(wrench_topic, ws, {
                    "header": {"stamp": stamp, "frame_id": "tool0"},
                    "wrench": {"force": {"x": fk[0], "y": fk[1], "z": fk[2]},
                               "torque": {"x": 0.0, "y": 0.0, "z": 0.0}},
                }, log_time=ns, sequence=k)
            if fs is not None:
                w.write_message(fd_topic, fs, {"data": float(log.f_d[k])}, log_time=ns,
                                sequence=k)
        w.finish()
    return path
