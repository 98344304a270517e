"""Logs in: the CSV, MCAP and .rrd readers, their one-line refusals, the resampling rule,
``log record`` / ``log show`` / ``log replay`` on the command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.io.presets import load_preset
from app.logs import Log, LogError, read_log, resample
from app.logs.csvlog import write_csv
from app.logs.log import check_against
from app.logs.mcaplog import FLOAT64, JOINT_STATE, MSGDEFS, WRENCH, write_mcap
from app.logs.record import RecordOptions, record
from app.logs.replay import replay
from app.run.loop import Trace
from app.traces.recording import read_rrd_scalars, save_traces_rrd

ROOT = Path(__file__).resolve().parents[1]


def _csv(tmp_path, text: str, name: str = "log.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _simple_rows(n=10, dt=0.001):
    return [(k * dt, 0.1 * k, 1.0, 2.0) for k in range(n)]


def _write_rows(tmp_path, header, rows, name="log.csv"):
    body = "\n".join(",".join(repr(x) for x in r) for r in rows)
    return _csv(tmp_path, header + "\n" + body + "\n", name)


# ------------------------------------------------------------------------------- CSV


def test_csv_header_units_and_values(tmp_path):
    rows = [(k * 2.0, 10.0 * k, 5.0, -1.0 * k, 0.5, 0.25, -3.0) for k in range(6)]
    p = _write_rows(tmp_path, "# a comment\nt[ms],q1[deg],v1[deg/s],tau1[N·m],fx,fy,fz", rows)
    log = read_log(p)
    assert log.position_unit == "rad" and log.f_kind == "wrench"
    np.testing.assert_allclose(log.t, np.arange(6) * 2e-3)
    np.testing.assert_allclose(log.q[:, 0], np.radians(10.0 * np.arange(6)))
    np.testing.assert_allclose(log.v[:, 0], np.radians(5.0))
    np.testing.assert_allclose(log.tau[:, 0], -np.arange(6.0))
    np.testing.assert_allclose(log.f, np.tile([0.5, 0.25, -3.0], (6, 1)))


@pytest.mark.parametrize(
    "header, rows, expect",
    [
        ("t,q1,tau1", [(0.0, 0.0, 0.0), (0.001, float("nan"), 0.0), (0.002, 0.0, 0.0)],
         "q1 is NaN or infinite at sample 1 (t = 0.001 s)"),
        ("t,q1,tau1", [(0.0, 0, 0), (0.002, 0, 0), (0.001, 0, 0), (0.003, 0, 0)],
         "time is not increasing at sample 2"),
        ("t,q1,tau1", [(k * 0.001 + (0.05 if k >= 5 else 0.0), 0, 0) for k in range(10)],
         "gap of 0.051 s after t = 0.004 s (sample 4)"),
        ("t,q1[m],tau1[N·m]", _simple_rows(5)[:5] and [(k * 1e-3, 0, 0) for k in range(5)],
         "unit mismatch: 'q1[m]' is a length unit, 'tau1[N·m]' an angle's"),
        ("t,q1[furlong],tau1", [(k * 1e-3, 0, 0) for k in range(5)],
         "unit 'furlong' is not a unit of q"),
        ("t,q1,q3", [(k * 1e-3, 0, 0) for k in range(5)], "q2 is missing"),
        ("t,q1,torque", [(k * 1e-3, 0, 0) for k in range(5)], "column 3 'torque' is not one of"),
        ("t,q1,q2,v1", [(k * 1e-3, 0, 0, 0) for k in range(5)],
         "v has 1 columns but q has 2 joints"),
    ],
)
def test_csv_refusals_say_what_and_where(tmp_path, header, rows, expect):
    p = _write_rows(tmp_path, header, rows)
    with pytest.raises(LogError) as info:
        read_log(p)
    msg = str(info.value)
    assert expect in msg and "\n" not in msg and msg.startswith("log.csv: ")


def test_csv_bad_cell_and_short_row(tmp_path):
    p = _csv(tmp_path, "t,q1\n0,0\n0.001,abc\n")
    with pytest.raises(LogError, match=r"line 3, column 'q1': 'abc' is not a number"):
        read_log(p)
    p = _csv(tmp_path, "t,q1\n0,0\n0.001\n")
    with pytest.raises(LogError, match="line 3 has 1 values, the header has 2"):
        read_log(p)


def test_joint_count_and_plant_unit_mismatch():
    t = np.arange(5) * 1e-3
    log = Log(t=t, q=np.zeros((5, 2)), source="x.csv", position_unit="m")
    with pytest.raises(LogError, match="x.csv: the log has 2 joint"):
        check_against(log, 1, "m", "the preset's plant")
    log = Log(t=t, q=np.zeros((5, 6)), source="x.csv", position_unit="m")
    with pytest.raises(LogError, match="positions are in m, the arm moves in rad"):
        check_against(log, 6, "rad", "the arm")
    check_against(Log(t=t, q=np.zeros((5, 6))), 6, "rad", "the arm")  # unstated: accepted


# ------------------------------------------------------------------------- resampling


def test_resample_rule_interpolates_and_holds_tau():
    t = np.arange(6) * 2e-3  # 2 ms log
    q = (3.0 * t + 1.0)[:, None]  # linear: interpolation is exact
    tau = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])[:, None]
    out = resample(Log(t=t, q=q, tau=tau), 1e-3)
    np.testing.assert_allclose(out.t, np.arange(11) * 1e-3)
    np.testing.assert_allclose(out.q[:, 0], 3.0 * out.t + 1.0, rtol=1e-12)
    # zero-order hold: the last log sample at or before t_k
    np.testing.assert_array_equal(out.tau[:, 0], [1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6])
    np.testing.assert_allclose(out.v[:, 0], 3.0, rtol=1e-9)  # differentiated


def test_resample_keeps_a_log_on_the_grid_unchanged():
    t = np.arange(5) * 1e-3
    q = np.random.default_rng(1).normal(size=(5, 2))
    out = resample(Log(t=t, q=q, v=q * 2), 1e-3)
    np.testing.assert_array_equal(out.q, q)


# ------------------------------------------------------------------------------ MCAP


def _write_bag(path: Path, n=50, dt=0.002, two_joint_topics=False):
    """A bag written directly with mcap_ros2's writer: JointState, WrenchStamped, Float64,
    and topics that the reader must ignore (a String, a second Float64 on request)."""
    from mcap_ros2.writer import Writer

    t0 = 1_650_000_000_000_000_000
    with open(path, "wb") as fh:
        w = Writer(fh)
        js = w.register_msgdef(JOINT_STATE, MSGDEFS[JOINT_STATE])
        ws = w.register_msgdef(WRENCH, MSGDEFS[WRENCH])
        fs = w.register_msgdef(FLOAT64, MSGDEFS[FLOAT64])
        ss = w.register_msgdef("std_msgs/msg/String", "string data\n")
        for k in range(n):
            ns = t0 + int(round(k * dt * 1e9))
            st = {"sec": ns // 10**9, "nanosec": ns % 10**9}
            w.write_message("/arm/joint_states", js, {
                "header": {"stamp": st, "frame_id": ""}, "name": ["a", "b"],
                "position": [0.01 * k, -0.02 * k], "velocity": [5.0, -10.0],
                "effort": [float(k), 2.0]}, log_time=ns)
            if two_joint_topics:
                w.write_message("/gripper/joint_states", js, {
                    "header": {"stamp": st, "frame_id": ""}, "name": ["g"],
                    "position": [0.0], "velocity": [], "effort": []}, log_time=ns)
            if k % 2 == 0:  # the wrench at half the rate: interpolated onto the joint states
                w.write_message("/ft_sensor", ws, {
                    "header": {"stamp": st, "frame_id": "tool0"},
                    "wrench": {"force": {"x": 1.0 * k, "y": 0.0, "z": -2.0},
                               "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}}, log_time=ns)
            w.write_message("/f_d", fs, {"data": -5.0}, log_time=ns)
            w.write_message("/rosout_text", ss, {"data": f"message {k}"}, log_time=ns)
        w.finish()


def test_mcap_reader_on_a_bag_with_several_topics(tmp_path):
    p = tmp_path / "robot.mcap"
    _write_bag(p)
    log = read_log(p)
    k = np.arange(50)
    np.testing.assert_allclose(log.t, k * 0.002, atol=1e-12)
    np.testing.assert_allclose(log.q, np.column_stack([0.01 * k, -0.02 * k]))
    np.testing.assert_allclose(log.v, np.tile([5.0, -10.0], (50, 1)))
    np.testing.assert_allclose(log.tau[:, 0], k)
    assert log.f_kind == "wrench" and log.joint_names == ["a", "b"]
    # the force was logged on even samples only: linear in k, so interpolation gives k
    np.testing.assert_allclose(log.f[:-1, 0], k[:-1], atol=1e-9)
    np.testing.assert_allclose(log.f[:, 2], -2.0)
    np.testing.assert_allclose(log.f_d, -5.0)


def test_mcap_topic_guess_needs_a_unique_topic(tmp_path):
    p = tmp_path / "two.mcap"
    _write_bag(p, two_joint_topics=True)
    with pytest.raises(LogError, match=r"several sensor_msgs/msg/JointState topics "
                       r"\(/arm/joint_states, /gripper/joint_states\); choose one with "
                       r"--joint-topic"):
        read_log(p)
    log = read_log(p, joint_topic="/arm/joint_states")
    assert log.n_joints == 2
    with pytest.raises(LogError, match="no topic '/nope'"):
        read_log(p, joint_topic="/nope")
    with pytest.raises(LogError, match="topic '/f_d' is std_msgs/msg/Float64, not"):
        read_log(p, joint_topic="/f_d")


def test_mcap_garbage_is_one_line(tmp_path):
    p = tmp_path / "bad.mcap"
    p.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(LogError, match="bad.mcap: not a readable MCAP file"):
        read_log(p)


def test_csv_and_mcap_writers_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    n = 40
    log = Log(t=np.arange(n) * 1e-3, q=rng.normal(size=(n, 1)), v=rng.normal(size=(n, 1)),
              tau=rng.normal(size=(n, 1)), f=rng.normal(size=(n, 1)), f_d=rng.normal(size=n),
              joint_names=["base"], position_unit="m")
    a = read_log(write_csv(log, tmp_path / "a.csv"))
    b = read_log(write_mcap(log, tmp_path / "b.mcap"))
    for got in (a, b):
        for name in ("q", "v", "tau", "f"):
            np.testing.assert_allclose(getattr(got, name), getattr(log, name), rtol=1e-9)
        np.testing.assert_allclose(got.f_d, log.f_d, rtol=1e-9)
        np.testing.assert_allclose(got.t, log.t, atol=1e-12)


# ------------------------------------------------------------------------------- .rrd


def test_rrd_reader_reads_a_lane_this_tool_wrote(tmp_path):
    n = 30
    t = np.arange(n) * 1e-3
    p = np.column_stack([np.sin(t), np.cos(t)])
    tau = np.column_stack([t, -t])

    def tr(name, scale):
        z = np.zeros((n, 2))
        return Trace(name, t, scale * p, z, scale * tau, z, z, z, z)

    path = save_traces_rrd([tr("PSMC2+AFF", 1.0), tr("SPID", 2.0)], tmp_path / "run.rrd")
    with pytest.raises(LogError, match="several lanes"):
        read_log(path)
    log = read_log(path, lane="spid")
    np.testing.assert_allclose(log.q, 2.0 * p)
    np.testing.assert_allclose(log.tau, 2.0 * tau)
    np.testing.assert_allclose(log.t, t, atol=1e-9)


# ----------------------------------------------------------------------- replay, CLI


def test_open_loop_replay_of_a_clean_log_reproduces_it():
    """Same plant, same τ, same start: the replay is the log (the plant is deterministic)."""
    preset = load_preset("exp1-pole")
    log = record(preset, RecordOptions(duration=2.0))
    res = replay(log, preset, "open")
    np.testing.assert_allclose(res.sim_q, log.q, atol=1e-12)
    assert res.rms["p"][0] < 1e-12
    other = preset.replace(plant=dict(preset.plant, mass=5.0))
    assert replay(log, other, "open").rms["p"][0] > 1e-3  # a wrong plant does not


def _run(*args, cwd=None):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "app", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=300)


def test_cli_record_show_replay_and_bad_logs(tmp_path):
    r = _run("log", "record", "--preset", "exp1-pole", "--duration", "1", "--out",
             str(tmp_path / "rec"))
    assert r.returncode == 0, r.stderr
    r = _run("log", "show", str(tmp_path / "rec" / "log.mcap"))
    assert r.returncode == 0 and "1000 samples" in r.stdout
    r = _run("log", "show", str(tmp_path / "rec" / "log.csv"), "--preset", "default")
    assert r.returncode == 2
    assert r.stderr.strip() == ("psmc-tuner log: log.csv: the log has 1 joint(s), "
                                "default's plant has 6"), r.stderr
    r = _run("log", "replay", str(tmp_path / "rec" / "log.csv"), "--preset", "exp1-pole",
             "--out", str(tmp_path / "rp"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "rp" / "replay.rrd").is_file() and (tmp_path / "rp" / "replay.png").is_file()

    ents = read_rrd_scalars(tmp_path / "rp" / "replay.rrd")
    assert "/log/j1/p" in ents and "/sim/j1/p" in ents
    bad = _csv(tmp_path, "t,q1,tau1\n0,0,0\n0.001,nan,0\n0.002,0,0\n", "bad.csv")
    for args in (("log", "show", str(bad)),
                 ("log", "replay", str(tmp_path / "rec" / "log.csv"), "--preset", "default"),
                 ("fit", "--log", str(bad), "--preset", "exp1-pole", "--params", "mass"),
                 ("fit", "--log", str(tmp_path / "rec" / "log.csv"), "--preset", "exp1-pole",
                  "--params", "mass,rotor_inertia")):
        r = _run(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
