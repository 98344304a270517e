"""``psmc-tuner map``: a stability map over two parameters, written as map.png and map.json.

Example (the defaults)::

    psmc-tuner map --preset exp1-rubber --x K:1e4:3e5:32 --y L:1e4:3e5:32 --out .

Bad input (an unknown axis, a range out of bounds, a missing Dask) is one line on stderr
and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from pathlib import Path
from typing import Sequence

from app.map.outputs import write_outputs
from controllers import VARIANTS

DEFAULT_X = "K:1e4:3e5:32"
DEFAULT_Y = "L:1e4:3e5:32"


def add_run_options(ap: argparse.ArgumentParser, stem: str, duration_help: str,
                    executors: Sequence[str], executor_help: str) -> None:
    """The options ``map`` and ``robust`` share: ``--variant``, ``--duration`` (its help
    given), ``--out`` (``STEM.png`` and ``STEM.json``), ``--executor`` (one of
    ``executors``, the first the default), ``--scheduler``, ``--workers``, ``--no-progress``."""
    ap.add_argument("--variant", default=None,
                    help=f"{' | '.join(VARIANTS)} | all, or a comma-separated list "
                    "(default: the preset's variant)")
    ap.add_argument("--duration", type=float, default=None, metavar="S", help=duration_help)
    ap.add_argument("--out", default=".", metavar="DIR",
                    help=f"write {stem}.png and {stem}.json into DIR (default: here)")
    ap.add_argument("--executor", default=executors[0], choices=executors, help=executor_help)
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster)")
    ap.add_argument("--workers", type=int, default=None,
                    help="processes (local) or LocalCluster workers (default: one per core)")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def check_run_options(args: argparse.Namespace) -> None:
    """ValueError (one line) on a ``--duration`` or ``--workers`` of :func:`add_run_options`
    out of range."""
    if args.duration is not None and not (math.isfinite(args.duration)
                                          and 0.0 < args.duration <= 60.0):
        raise ValueError(f"--duration {args.duration!r} is out of range; allowed (0, 60] s")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise ValueError(f"--workers {args.workers} is out of range; allowed 1..256")


def parser() -> argparse.ArgumentParser:
    from app.map.axes import AXES_1DOF, AXES_ARM

    ap = argparse.ArgumentParser(
        prog="psmc-tuner map",
        description="Stability map: run the preset's scenario for every cell of a grid over "
        "two parameters and label each cell stable, bouncing, oscillating or diverged.",
        epilog=f"Axis names (1-DOF): {', '.join(AXES_1DOF)}. On an arm preset (exp4) the axes "
        f"are {', '.join(AXES_ARM)} and each value scales the preset's (per-joint) value.",
    )
    ap.add_argument("--preset", default="exp1-rubber",
                    help="shipped preset name or TOML file (default exp1-rubber)")
    ap.add_argument("--x", default=DEFAULT_X, metavar="NAME:LOW:HIGH:COUNT",
                    help=f"horizontal axis (default {DEFAULT_X})")
    ap.add_argument("--y", default=DEFAULT_Y, metavar="NAME:LOW:HIGH:COUNT",
                    help=f"vertical axis (default {DEFAULT_Y})")
    ap.add_argument("--log", action="store_true", help="log-spaced values on both axes")
    add_run_options(ap, "map", "simulated seconds per cell (default 2; 6 on an arm)",
                    ("local", "dask"), "local processes (default) or a Dask cluster")
    ap.add_argument("--vary", action="append", default=[], metavar="NAME:LO:HI",
                    help="a robust map: run each cell on samples of this range (repeatable; "
                    "see psmc-tuner robust) and colour it by the fraction stable")
    ap.add_argument("--samples", type=int, default=16, help="samples per cell with --vary")
    ap.add_argument("--seed", type=int, default=0, help="seed of the samples with --vary")
    return ap


def parse_variants(arg: str | None, preset) -> tuple[str, ...]:
    if arg is None:
        return (preset.variant,)
    if arg == "all":
        return VARIANTS
    names = tuple(dict.fromkeys(v.strip() for v in arg.split(",")))
    for v in names:
        if v not in VARIANTS:
            raise ValueError(f"--variant {v!r} is not one of: {', '.join(VARIANTS)}, all "
                             "(or a comma-separated list)")
    return names


def _import_matplotlib() -> None:
    from matplotlib.backends import backend_agg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, compute, write; returns the exit status (2 on bad input)."""
    args = parser().parse_args(list(argv) if argv is not None else None)
    from app.io.presets import PresetError, load_preset
    from app.map.axes import parse_axis
    from app.map.compute import compute_map
    from app.map.executors import ExecutorError

    try:
        preset = load_preset(args.preset)
        x = parse_axis(args.x, args.log, preset)
        y = parse_axis(args.y, args.log, preset)
        if x.name == y.name:
            raise ValueError(f"--x and --y are both {x.name}; choose two different axes")
        variants = parse_variants(args.variant, preset)
        check_run_options(args)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        # matplotlib loads while the worker processes start (they take longer)
        threading.Thread(target=_import_matplotlib, daemon=True).start()
        if args.vary:
            from app.robust.maps import main_robust_map

            return main_robust_map(args, preset, x, y, variants, out)
        result = compute_map(preset, x, y, variants, args.duration, args.executor,
                             args.scheduler, args.workers, progress=not args.no_progress)
    except (ValueError, PresetError, ExecutorError, OSError) as exc:
        print(f"psmc-tuner map: error: {exc}", file=sys.stderr)
        return 2
    from app.map.figure import plot_map

    lines = [f"{preset.name}: {x.name} × {y.name} ({x.count} × {y.count} cells, "
             f"{result.duration:g} s each) in {result.seconds:.1f} s on {result.executor}"]
    for v in variants:
        counts = ", ".join(f"{k} {n}" for k, n in result.counts(v).items())
        lines.append(f"  {v:10s} {counts}")
    write_outputs(out, "map", result, plot_map, "\n".join(lines))
    return 0
