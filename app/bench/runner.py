"""The bench runner: sections, timing helpers and the table ``psmc-tuner bench`` prints.

Extension point
---------------
Other parts add their own sections (arm costs, the serve loop, ...) without touching
this file's sections::

    from app.bench.runner import Row, BenchContext, register

    @register
    def arm_section(ctx: BenchContext) -> list[Row]:
        s = ctx.per_step(lambda n: run_n_steps(n), n=ctx.steps(2000))  # seconds per step
        return [Row("arm", "aba", s * 1e6, "µs/step", target="...", status="PASS")]

and put the defining module's name in :data:`EXTENSION_MODULES` (it is imported, if it
exists, before the sections run; :mod:`app.bench.core`, :mod:`app.bench.arm` and
:mod:`app.bench.server` are there). A section returns a list of :class:`Row`; it can read
figures of earlier sections from ``ctx.figures`` (e.g. ``ctx.figures["floor_s"]``) and
publish its own there. A section that raises becomes an ``n/a`` row, never a crash.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import importlib
import json
import math
import os
import platform
import sys
import time
import warnings
from typing import Callable, Sequence

from app.bench.rows import Row

#: Modules imported (when they exist) so that their ``@register`` sections run, in this order.
EXTENSION_MODULES: list[str] = ["app.bench.core", "app.bench.arm", "app.bench.task",
                               "app.bench.server", "app.bench.batch", "app.bench.c_step",
                               "app.bench.robust", "app.bench.fit"]


@dataclasses.dataclass
class BenchContext:
    """What a section gets: the run's options, timing helpers and shared figures."""

    quick: bool = False
    repeats: int = 5
    scale: float = 1.0  #: multiplies every step count (tests use a tiny one)
    figures: dict[str, float] = dataclasses.field(default_factory=dict)
    wall: dict[str, float] = dataclasses.field(default_factory=dict)  # last per_step_many

    def steps(self, n: int) -> int:
        """``n`` for a full run, a fifth of it (at least 100) with ``--quick``."""
        n = max(100, n // 5) if self.quick else n
        return max(2, int(n * self.scale))

    def per_step(self, loop: Callable[[int], object], n: int) -> float:
        """Seconds per step of ``loop(n)`` (which runs ``n`` steps), best of the repeats."""
        return self.per_step_many({"": loop}, n)[""]

    def per_step_many(self, loops: dict[str, Callable[[int], object]], n: int) -> dict[str, float]:
        """Like :meth:`per_step` for several loops, timed in interleaved rounds.

        The figure is CPU time of this thread (``time.thread_time``), best round: on a
        shared machine wall time mostly measures the other processes. Interleaving makes
        a burst of load hit every candidate of a round alike, so their ratios hold. The
        wall-clock figures go to ``self.wall`` for the record.
        """
        for loop in loops.values():
            loop(max(1, n // 20))  # warm caches and lazy imports
        best = dict.fromkeys(loops, math.inf)
        best_wall = dict.fromkeys(loops, math.inf)
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            for _ in range(self.repeats):
                for name, loop in loops.items():
                    w0, c0 = time.perf_counter(), time.thread_time()
                    loop(n)
                    c1, w1 = time.thread_time(), time.perf_counter()
                    best[name] = min(best[name], c1 - c0)
                    best_wall[name] = min(best_wall[name], w1 - w0)
        finally:
            if gc_was_enabled:
                gc.enable()
        self.wall.update({name: t / n for name, t in best_wall.items()})
        return {name: t / n for name, t in best.items()}

    def ratio_to_floor(self, seconds_per_step: float) -> float | None:
        floor = self.figures.get("floor_s")
        return seconds_per_step / floor if floor else None


Section = Callable[[BenchContext], list[Row]]

#: The sections, run in order. Add yours with :func:`register`.
SECTIONS: list[Section] = []


def register(section: Section) -> Section:
    """Add ``section`` to :data:`SECTIONS` (once); usable as a decorator."""
    if section not in SECTIONS:
        SECTIONS.append(section)
    return section


def na_row(section: str, name: str, reason: str) -> Row:
    return Row(section, name, None, "", status="n/a", note=reason)


# ---------------------------------------------------------------------------------------
# Running and printing
# ---------------------------------------------------------------------------------------


def _load_extensions(names: Sequence[str]) -> list[Row]:
    rows = []
    for name in names:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name and not name.startswith(f"{exc.name}."):
                rows.append(na_row("extensions", name, f"import failed: {exc}"))
        except Exception as exc:  # noqa: BLE001 - report, never fail the bench
            rows.append(na_row("extensions", name, f"import failed: {type(exc).__name__}: {exc}"))
    return rows


def run_sections(ctx: BenchContext, sections: Sequence[Section] | None = None) -> list[Row]:
    """Run ``sections`` (default :data:`SECTIONS`); a failing section becomes an n/a row."""
    rows: list[Row] = []
    for section in list(SECTIONS if sections is None else sections):
        try:
            rows.extend(section(ctx))
        except Exception as exc:  # noqa: BLE001 - report, never fail the bench
            name = getattr(section, "__name__", repr(section))
            rows.append(na_row(name, name, f"{type(exc).__name__}: {exc}"))
    return rows


def _fmt_value(row: Row) -> str:
    if row.value is None:
        return "n/a"
    v = row.value
    if row.unit == "lane-steps/s" or abs(v) >= 1e5:
        return f"{v:.3g}"
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"


def format_table(rows: Sequence[Row]) -> str:
    """The rows as a fixed-width table, grouped by section."""
    name_w = max([len(r.name) for r in rows] + [20])
    lines = []
    header = f"{'':2}{'item':<{name_w}}  {'value':>10}  {'unit':<13} {'x floor':>8}  " \
             f"{'target':<14} {'status':<6} note"
    current = None
    for r in rows:
        if r.section != current:
            current = r.section
            lines.append("")
            lines.append(f"== {current} ==")
            lines.append(header)
        ratio = f"{r.ratio:.2f}" if r.ratio is not None else ""
        lines.append(
            f"{'':2}{r.name:<{name_w}}  {_fmt_value(r):>10}  {r.unit:<13} {ratio:>8}  "
            f"{r.target:<14} {r.status:<6} {r.note}".rstrip()
        )
    return "\n".join(lines)


def _summary(rows: Sequence[Row]) -> str:
    targets = [r for r in rows if r.target]
    if not targets:
        return "targets: none measured"
    parts = [f"{r.section} / {r.name}: {r.status}" for r in targets]
    n_pass = sum(r.status == "PASS" for r in targets)
    return f"targets: {n_pass}/{len(targets)} PASS\n  " + "\n  ".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the bench and print the table; always returns 0 (speed is reported, not enforced)."""
    parser = argparse.ArgumentParser(prog="psmc-tuner bench", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a fifth of the samples, 2 repeats")
    parser.add_argument("--repeats", type=int, default=None,
                        help="timing rounds, best one kept (default 5; 2 with --quick)")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    parser.add_argument("--only", metavar="WORD",
                        help="run only sections whose function name contains WORD")
    parser.add_argument("--soak", metavar="SECONDS", type=float, default=None,
                        help="instead of the sections: run `psmc-tuner serve` that long (600 or "
                        "more for a real soak) and report its RSS at start and end")
    parser.add_argument("--soak-rerun", metavar="MODE", default="serve",
                        help="--rerun of the soaked server (default serve)")
    parser.add_argument("--soak-rerun-memory", metavar="SIZE", default=None,
                        help="--rerun-memory of the soaked server (default: its default)")
    parser.add_argument("--soak-compare", action="store_true",
                        help="soak the server in compare mode (3 lanes)")
    args = parser.parse_args(list(argv) if argv is not None else None)
    repeats = args.repeats if args.repeats is not None else (2 if args.quick else 5)
    if repeats < 1:
        parser.error("--repeats must be >= 1")
    ctx = BenchContext(quick=args.quick, repeats=repeats)
    if args.soak is not None:
        return _soak_main(args, parser)

    t0 = time.perf_counter()
    rows = _load_extensions(EXTENSION_MODULES)
    sections = [s for s in SECTIONS if not args.only or args.only in getattr(s, "__name__", "")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows += run_sections(ctx, sections)
    elapsed = time.perf_counter() - t0

    import numpy

    load = ", ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    print(f"psmc-tuner bench  (python {platform.python_version()}, numpy {numpy.__version__}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs, load average {load}; "
          f"{'quick' if args.quick else 'full'} run, CPU time, best of {repeats} rounds)")
    print(format_table(rows))
    print()
    print(_summary(rows))
    print(f"bench time: {elapsed:.1f} s")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"rows": [dataclasses.asdict(r) for r in rows], "figures": ctx.figures,
                       "quick": args.quick, "repeats": repeats}, fh, indent=2)
        print(f"wrote {args.json}")
    sys.stdout.flush()
    return 0


def _soak_main(args, parser) -> int:
    from app.bench import soak

    if not args.soak > 0:
        parser.error("--soak must be a number of seconds > 0")
    try:
        limit = soak.limit_in_bytes(args.soak_rerun_memory)
    except ValueError as exc:
        parser.error(str(exc))
    print(f"psmc-tuner bench --soak: serving for {args.soak:.0f} s (no tab open)...", flush=True)
    try:
        result = soak.soak(args.soak, rerun=args.soak_rerun, rerun_memory=args.soak_rerun_memory,
                           compare=args.soak_compare,
                           progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    except (OSError, RuntimeError) as exc:
        print(f"psmc-tuner bench --soak: {exc}", file=sys.stderr)
        return 2
    rows = soak.soak_rows(result, limit if args.soak_rerun == "serve" else None)
    print(format_table(rows))
    print()
    print(_summary(rows))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"rows": [dataclasses.asdict(r) for r in rows],
                       "samples": [s._asdict() for s in result.samples]}, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
