"""The ``psmc-tuner`` command line (also ``python -m app``).

Subcommands:
    serve (default)   start the web app on http://127.0.0.1:8080
    experiment NAME   run a headless reproduction of Experiments I-IV (exp1..exp4), or
                      task: Exp. IV's circle with a task-space virtual object
    bench             print the performance figures
    map               a stability map over two parameters (map.png, map.json)
    robust            a gain set over samples of the plant's uncertainty (robust.json)
    tune              gains stable over those samples (optuna; tuned.toml, tune.json)
    preset ...        list, show, check, convert, export presets
    log ...           show, record (CSV + MCAP), replay robot logs
    fit               fit the preset's plant to a log (fitted.toml, fit.json, fit.png)
    warm              compile the numba kernels into numba's cache (done by .ci/setup)
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

EXPERIMENTS = ("exp1", "exp2", "exp3", "exp4", "task")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="psmc-tuner",
        description="Tune Kikuuwe's PSMC2 admittance servo in the browser, or reproduce the "
        "paper's experiments headless.",
    )
    sub = p.add_subparsers(dest="command")

    s = sub.add_parser("serve", help="start the web app (default)")
    _serve_args(s)

    e = sub.add_parser("experiment", help="run a headless experiment (exp1..exp4, task)",
                       add_help=False)
    e.add_argument("name", nargs="?", help=" | ".join(EXPERIMENTS))
    e.add_argument("rest", nargs=argparse.REMAINDER)

    b = sub.add_parser("bench", help="print the performance figures", add_help=False)
    b.add_argument("rest", nargs=argparse.REMAINDER)

    m = sub.add_parser("map", help="stability map over two parameters (map.png, map.json)",
                       add_help=False)
    m.add_argument("rest", nargs=argparse.REMAINDER)
    r = sub.add_parser("robust", help="a gain set over samples of the plant's uncertainty",
                       add_help=False)
    r.add_argument("rest", nargs=argparse.REMAINDER)
    t = sub.add_parser("tune", help="gains stable over samples of the plant's uncertainty",
                       add_help=False)
    t.add_argument("rest", nargs=argparse.REMAINDER)

    pr = sub.add_parser("preset", help="list, show, check and convert presets")
    psub = pr.add_subparsers(dest="preset_command")
    psub.add_parser("list", help="names of the shipped presets")
    c = psub.add_parser("check", help="validate a preset: prints OK or the problem (exit 2)")
    c.add_argument("file", nargs="+", help="preset file(s) or shipped preset name(s)")
    sh = psub.add_parser("show", help="print a preset as normalized TOML (all defaults filled in)")
    sh.add_argument("file")
    cv = psub.add_parser("convert", help="normalize a preset and write it to OUT")
    cv.add_argument("file")
    cv.add_argument("out")
    ex = psub.add_parser("export", help="write a preset as toml, json, a ros2_control-style "
                         "yaml parameter file or a C header for controllers/c/psmc2.h")
    ex.add_argument("file")
    ex.add_argument("out")
    ex.add_argument("--format", default=None, help="toml | json | yaml | c (default: from "
                    "OUT's suffix, .toml .json .yaml .h)")
    psub.add_parser("schema", help="list every section's keys and defaults")
    sub.add_parser("warm", help="compile the numba kernels into numba's cache (done by setup)")
    return p


def _serve_args(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1; use 0.0.0.0 only if you mean it)",
    )
    s.add_argument("--port", type=int, default=8080, help="viser port (default 8080)")
    s.add_argument(
        "--token",
        default=None,
        help="access token a tab must enter before it may change anything (default: none on "
        "127.0.0.1, a generated one, printed, on any other --host)",
    )
    s.add_argument(
        "--robot", default=None,
        help="the arm: an example-robot-data name (ur5 default, ur10, panda), a URDF file or "
        "an MJCF file (README, 'Your robot')",
    )
    s.add_argument(
        "--package-path", action="append", default=[], metavar="DIR",
        help="where package:// and relative meshes of a URDF are also looked for, after the "
        "file's folder and its parents (repeatable)",
    )
    s.add_argument(
        "--tool-frame", default=None, metavar="FRAME",
        help="the robot's tool frame (default: the preset's, else the robot's last link)",
    )
    s.add_argument("--preset", default=None, help="preset name or TOML file (default: 'default')")
    s.add_argument("--rerun", default="serve", help="serve (default) | spawn | save:FILE.rrd | off")
    s.add_argument(
        "--compare",
        action="store_true",
        help="start with the preset's three compare lanes side by side (the panel's switch)",
    )
    s.add_argument(
        "--rerun-memory",
        default=None,
        metavar="SIZE",
        help="rerun history kept for viewers that connect late, e.g. 256MiB (default), 1GiB, 10%%; "
        "the oldest samples are dropped beyond it",
    )


def _preset_cmd(args) -> int:
    from app.io.presets import PresetError, list_presets, load_preset, preset_to_toml, schema_text

    cmd = args.preset_command
    if cmd in (None, "list"):
        for name in list_presets():
            p = load_preset(name)
            print(f"{name:16s} {p.description}")
        return 0
    if cmd == "schema":
        print(schema_text())
        return 0
    if cmd == "check":
        status = 0
        for f in args.file:
            try:
                load_preset(f)
                print(f"{f}: OK")
            except PresetError as exc:
                print(str(exc), file=sys.stderr)
                status = 2
        return status
    try:
        preset = load_preset(args.file)
    except PresetError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    if cmd == "export":
        from app.io.export import export_format, write_export

        try:
            out = write_export(preset, export_format(args.format, args.out), args.out)
        except PresetError as exc:
            print(str(exc), file=sys.stderr)
            return 2
        print(f"wrote {out}")
        return 0
    text = preset_to_toml(preset)
    if cmd == "show":
        print(text, end="")
        return 0
    out = Path(args.out)
    try:
        out.write_text(text)
    except OSError as exc:
        print(f"cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["serve", *argv]
    if argv[0] == "bench":  # argparse's REMAINDER refuses a leading option such as --quick
        from app.bench import main as bench_main

        return bench_main(argv[1:]) or 0
    if argv[0] in ("log", "fit"):  # logs: read, record, replay; fit the plant (app/logs)
        from app.logs.cli import main as logs_main

        return logs_main(argv[1:], argv[0])
    if argv[0] == "map":  # its own parser (options first, as for bench)
        from app.map.cli import main as map_main

        return map_main(argv[1:]) or 0
    if argv[0] == "robust":  # its own parser, as map
        from app.robust.cli import main as robust_main

        return robust_main(argv[1:]) or 0
    if argv[0] == "tune":
        from app.robust.tune import main as tune_main

        return tune_main(argv[1:]) or 0
    args = _parser().parse_args(argv)
    try:
        if args.command == "serve":
            from app.server.app import serve

            return (
                serve(
                    host=args.host,
                    port=args.port,
                    preset=args.preset,
                    robot=args.robot,
                    package_paths=args.package_path,
                    tool_frame=args.tool_frame,
                    rerun=args.rerun,
                    compare=args.compare,
                    rerun_memory=args.rerun_memory,
                    token=args.token,
                )
                or 0
            )
        if args.command == "experiment":
            if args.name not in EXPERIMENTS:
                print(
                    f"psmc-tuner experiment: choose one of {', '.join(EXPERIMENTS)}"
                    + (f" (got {args.name!r})" if args.name else ""),
                    file=sys.stderr,
                )
                return 2
            module = importlib.import_module(f"app.experiments.{args.name}")
            return module.main(args.rest) or 0
        if args.command == "bench":
            from app.bench import main as bench_main

            return bench_main(args.rest) or 0
        if args.command == "preset":
            return _preset_cmd(args)
        if args.command == "warm":
            from app.run.warm import main as warm_main

            return warm_main()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except ValueError as exc:  # validation errors carry a user-facing message
        print(f"psmc-tuner: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
