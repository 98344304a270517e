"""``psmc-tuner log show|record|replay`` and ``psmc-tuner fit``: one-line errors, exit 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _topic_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=("csv", "mcap", "rrd"), default=None,
                   help="log format (default: from the suffix)")
    p.add_argument("--joint-topic", default=None, help="MCAP: the sensor_msgs/JointState topic")
    p.add_argument("--wrench-topic", default=None,
                   help="MCAP: the geometry_msgs/WrenchStamped topic")
    p.add_argument("--fd-topic", default=None, help="MCAP: the std_msgs/Float64 topic of f_d")
    p.add_argument("--lane", default=None, help=".rrd: the lane to read")


def _read(args):
    from app.logs import read_log

    return read_log(args.file, args.format, joint_topic=args.joint_topic,
                    wrench_topic=args.wrench_topic, fd_topic=args.fd_topic, lane=args.lane)


def _preset(name):
    from app.io.presets import load_preset

    return load_preset(name)


def _log_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="psmc-tuner log",
                                description="read, record and replay robot logs")
    sub = p.add_subparsers(dest="cmd")
    s = sub.add_parser("show", help="check a log and print what it holds")
    s.add_argument("file")
    s.add_argument("--preset", default=None,
                   help="also check the log against this preset's plant (joints, units)")
    _topic_args(s)
    r = sub.add_parser("record", help="record an identification log from the simulator "
                       "(CSV and MCAP)")
    r.add_argument("--preset", default="exp1-pole", help="preset name or file (its plant)")
    r.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    r.add_argument("--amplitude", type=float, default=None,
                   help="excitation amplitude [m or rad] (default 0.3 m / 0.5 rad)")
    r.add_argument("--noise-q", type=float, default=0.0, help="position noise std")
    r.add_argument("--noise-v", type=float, default=0.0, help="velocity noise std")
    r.add_argument("--delay", type=int, default=0, help="measurements lag τ by N samples")
    r.add_argument("--stribeck", default=None, metavar="RATIO:VS",
                   help="Stribeck friction: breakaway RATIO·F_c, falling to F_c above VS")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--plant-set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a [plant] value of the preset (repeatable), e.g. mass=7.3 "
                   "or coulomb=3.6,5,2.4,0.8,1.2,0.9: the 'real robot' the log comes from")
    r.add_argument("--out", default="out/log", help="folder for log.csv and log.mcap")
    rp = sub.add_parser("replay", help="replay a log through a preset; .rrd, figure, RMS")
    rp.add_argument("file")
    rp.add_argument("--preset", required=True)
    rp.add_argument("--mode", choices=("open", "closed"), default="open",
                    help="open: the recorded τ; closed: the recorded f, f_d through the "
                    "preset's controller")
    rp.add_argument("--out", default="out/replay")
    _topic_args(rp)
    return p


def _fit_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="psmc-tuner fit",
                                description="fit the preset's plant to a log")
    p.add_argument("--log", dest="file", required=True, help="CSV, MCAP or .rrd log")
    p.add_argument("--preset", required=True)
    p.add_argument("--params", required=True,
                   help="comma-separated: mass,coulomb,viscous (1-DOF) or "
                   "rotor_inertia,coulomb,viscous (arm)")
    p.add_argument("--window", type=float, default=0.2, help="replay window [s] (default 0.2)")
    p.add_argument("--delay", default="auto",
                   help="samples the measurements lag τ: auto (default, 0..3 tried) or N")
    p.add_argument("--bootstrap", type=int, default=0,
                   help="σ from N refits on resampled windows (default: from the Jacobian)")
    p.add_argument("--margin", type=float, default=0.0, metavar="PERCENT",
                   help="[uncertainty] at least ± PERCENT of each estimate (model error the "
                   "± 2σ of the noise does not cover; default 0)")
    p.add_argument("--no-figure", action="store_true")
    p.add_argument("--out", default="out/fit")
    _topic_args(p)
    return p


def _parse(parser: argparse.ArgumentParser, argv):
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed its one-line usage error
        raise _Exit(int(exc.code or 0)) from None


class _Exit(Exception):
    def __init__(self, code: int) -> None:
        self.code = code


def _record(args) -> int:
    from app.logs.csvlog import write_csv
    from app.logs.mcaplog import write_mcap
    from app.logs.record import RecordOptions, record

    stribeck = None
    if args.stribeck:
        try:
            ratio, vs = (float(x) for x in args.stribeck.split(":"))
        except ValueError:
            raise ValueError(
                f"--stribeck {args.stribeck!r}: give RATIO:VS, e.g. 1.5:0.01"
            ) from None
        if not (ratio >= 1.0 and vs > 0):
            raise ValueError(f"--stribeck {args.stribeck!r}: RATIO >= 1 and VS > 0")
        stribeck = (ratio, vs)
    for name in ("duration", "noise_q", "noise_v"):
        val = getattr(args, name)
        if not (val >= 0) or val != val or val == float("inf"):
            raise ValueError(f"--{name.replace('_', '-')} {val!r}: must be a finite number >= 0")
    if args.amplitude is not None and not (0 < args.amplitude < 10):
        raise ValueError(f"--amplitude {args.amplitude!r}: allowed (0, 10)")
    if not (0 <= args.delay <= 100):
        raise ValueError(f"--delay {args.delay}: allowed 0..100 samples")
    preset = _with_plant(_preset(args.preset), args.plant_set)
    log = record(preset, RecordOptions(args.duration, args.amplitude, args.noise_q,
                                       args.noise_v, args.delay, stribeck, args.seed))
    out = Path(args.out)
    for path in (write_csv(log, out / "log.csv"), write_mcap(log, out / "log.mcap")):
        print(f"wrote {path}")
    return 0


def _with_plant(preset, settings):
    """``preset`` with ``KEY=VALUE`` overrides of its plant, validated by the preset loader."""
    if not settings:
        return preset
    plant = dict(preset.plant)
    for item in settings:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--plant-set {item!r}: give KEY=VALUE, e.g. mass=7.3")
        try:
            values = [float(x) for x in text.split(",")]
        except ValueError:
            value = {"true": True, "false": False}.get(text.strip().lower(), text.strip())
        else:
            value = values[0] if len(values) == 1 else values
        plant[key.strip()] = value
    return preset.replace(plant=plant)


def log_main(argv) -> int:
    args = _parse(_log_parser(), argv)
    if args.cmd is None:
        _log_parser().print_usage(sys.stderr)
        return 2
    if args.cmd == "record":
        return _record(args)
    log = _read(args)
    if args.cmd == "show":
        if args.preset:
            from app.logs.log import check_against

            preset = _preset(args.preset)
            unit = "rad" if preset.plant.get("kind") == "arm" else "m"
            check_against(log, preset.dof, unit, f"{preset.name}'s plant")
        print(log.summary())
        return 0
    from app.logs.replay import replay, write_outputs

    res = replay(log, _preset(args.preset), args.mode)
    paths = write_outputs(res, Path(args.out))
    print(res.table())
    for path in paths.values():
        print(f"wrote {path}")
    return 0


def fit_main(argv) -> int:
    from app.logs.fit import MAX_DELAY, fit, parse_params, prepare, write_outputs

    args = _parse(_fit_parser(), argv)
    if not (args.window > 0):
        raise ValueError(f"--window {args.window!r}: must be > 0 s")
    if args.delay == "auto":
        delay = None
    else:
        try:
            delay = int(args.delay)
        except ValueError:
            raise ValueError(f"--delay {args.delay!r}: auto or 0..{MAX_DELAY}") from None
        if not (0 <= delay <= 100):
            raise ValueError(f"--delay {delay}: allowed 0..100 samples")
    if not (0 <= args.margin <= 100):
        raise ValueError(f"--margin {args.margin!r}: allowed 0..100 %")
    if not (0 <= args.bootstrap <= 1000):
        raise ValueError(f"--bootstrap {args.bootstrap}: allowed 0..1000")
    preset = _preset(args.preset)
    names = parse_params(args.params, preset.plant.get("kind") == "arm")
    log = _read(args)
    prob = prepare(log, preset)
    result = fit(prob, names, window=args.window, bootstrap=args.bootstrap, delay=delay)
    print(result.table())
    paths = write_outputs(prob, result, Path(args.out), figure=not args.no_figure,
                          margin=args.margin / 100.0)
    for path in paths.values():
        print(f"wrote {path}")
    return 0


def main(argv, command: str) -> int:
    """``command`` is ``log`` or ``fit``; every ValueError is one line on stderr, exit 2."""
    try:
        return (log_main if command == "log" else fit_main)(list(argv))
    except _Exit as exc:
        return exc.code
    except BrokenPipeError:  # stdout closed early (| head): nothing more to say
        return 0
    except ValueError as exc:
        print(f"psmc-tuner {command}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"psmc-tuner {command}: {exc.strerror or exc}: {exc.filename or ''}",
              file=sys.stderr)
        return 2
