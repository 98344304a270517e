"""``psmc-tuner robust``: run the preset's scenario on every sample of the plant's box of
uncertainty; write robust.json and robust.png.

Example::

    psmc-tuner robust --preset exp4 --vary coulomb:0.5:1.5 --samples 16 --variant all

Bad input (an unknown or inapplicable name, LO > HI, ``--samples 0``, a missing Dask) is
one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from app.map.cli import add_run_options, check_run_options
from app.map.outputs import write_outputs

EXECUTORS = ("auto", "serial", "local", "dask")


def parser() -> argparse.ArgumentParser:
    from app.io.presets import UNCERTAINTY_1DOF, UNCERTAINTY_ARM

    ap = argparse.ArgumentParser(
        prog="psmc-tuner robust",
        description="Robustness of one gain set: run the preset's scenario on samples of "
        "the plant's uncertainty ([uncertainty] and --vary) and report the fraction of "
        "samples per label (the map's labels), the worst sample and the nominal.",
        epilog=f"Names (1-DOF, absolute SI): {', '.join(UNCERTAINTY_1DOF)}. On an arm "
        f"(scales on the preset's values; payload in kg): {', '.join(UNCERTAINTY_ARM)}.",
    )
    ap.add_argument("--preset", default="exp1-rubber",
                    help="shipped preset name or TOML file (default exp1-rubber)")
    ap.add_argument("--vary", action="append", default=[], metavar="NAME:LO:HI",
                    help="a range (repeatable); adds to or replaces the preset's [uncertainty]")
    ap.add_argument("--samples", type=int, default=64,
                    help="number of samples: the nominal, the box's corners and a Latin "
                    "hypercube (default 64)")
    ap.add_argument("--grid", action="store_true",
                    help="a grid of floor(N^(1/d)) values per parameter instead of the "
                    "Latin hypercube (plus the nominal)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the Latin hypercube")
    add_run_options(ap, "robust", "simulated seconds per sample (default: the preset's "
                    "scenario)", EXECUTORS, "auto (serial for a small 1-DOF job, else local), "
                    "serial, local processes or a Dask cluster")
    ap.add_argument("--linear", action="store_true",
                    help="add the linear view: gain and phase margins of the unsaturated "
                    "loops (python-control) per sample, and their Bode plot")
    return ap


def variants_arg(arg: str | None, preset) -> tuple[str, ...]:
    from app.map.cli import parse_variants

    return parse_variants(arg, preset)


def prepare(args) -> tuple:
    """Preset, box, samples and variants from the parsed arguments (ValueError: bad input)."""
    from app.io.presets import load_preset
    from app.robust.uncertainty import MAX_SAMPLES, make_box, make_samples

    if not 1 <= args.samples <= MAX_SAMPLES:
        raise ValueError(f"--samples {args.samples} is out of range; allowed 1..{MAX_SAMPLES}")
    preset = load_preset(args.preset)
    box = make_box(preset, args.vary)
    samples = make_samples(preset, box, args.samples, args.seed, args.grid)
    variants = variants_arg(args.variant, preset)
    check_run_options(args)
    return preset, box, samples, variants


def summary(result) -> str:
    """The printed report: per variant the fractions, the nominal and the worst sample."""
    key = "path_rms" if result.arm else "rms_err"
    unit = "m" if result.arm else "N"
    lines = [f"{result.preset.name}: {len(result.samples)} samples ({result.samples.method}, "
             f"seed {result.samples.seed}) of {', '.join(result.samples.names)}, "
             f"{result.duration:g} s each, in {result.seconds:.1f} s on {result.executor}"]
    for v in result.variants:
        frac = result.fraction(v)
        w = result.worst(v)
        worst = ", ".join(f"{k}={x:.4g}" for k, x in result.samples.sample(w).items())
        nm = result.metrics[v][key][0]
        wm = result.metrics[v][key][w]
        lines.append(f"  {v:10s} " + "  ".join(f"{k} {100 * f:5.1f}%" for k, f in frac.items()))
        lines.append(f"  {'':10s} nominal {result.labels[v][0]} ({key} {nm:.4g} {unit}); "
                     f"worst #{w} {result.labels[v][w]} ({key} {wm:.4g} {unit}) at {worst}")
        if result.linear is not None:
            lin = result.linear[v]
            loop = "contact" if np.isfinite(lin["contact_pm_deg"][0]) else "servo"
            lines.append(f"  {'':10s} linear: {100 * result.linear_fraction(v):.1f}% of the "
                         f"samples stable; nominal {loop} loop GM "
                         f"{lin[loop + '_gm_db'][0]:.1f} dB, PM {lin[loop + '_pm_deg'][0]:.1f}°,"
                         f" lowest PM {np.nanmin(lin[loop + '_pm_deg']):.1f}°")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(list(argv) if argv is not None else None)
    from app.io.presets import PresetError
    from app.map.executors import ExecutorError
    from app.robust.compute import compute_robust

    try:
        preset, box, samples, variants = prepare(args)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        result = compute_robust(preset, box, samples, variants, args.duration, args.executor,
                                args.scheduler, args.workers, progress=not args.no_progress,
                                linear=args.linear)
    except (ValueError, PresetError, ExecutorError, OSError) as exc:
        print(f"psmc-tuner robust: error: {exc}", file=sys.stderr)
        return 2
    from app.robust.figure import plot_robust

    write_outputs(out, "robust", result, plot_robust, summary(result))
    return 0
