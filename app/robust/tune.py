"""``psmc-tuner tune``: gains that keep every sample of the plant's box stable.

Trial 0 runs the preset's own gains (every scale 1), so the history starts from them and
the result is never worse on the tuning samples. Each later optuna trial (TPE, seeded)
proposes a **scale** per tuned name (``--over``, any of
K B L M H J F m b), log-uniform in ``--range LO:HI`` (default 0.25:4), applied to the
preset's value (per joint on an arm: Table I's ratios are kept), and runs the preset's
scenario on every tuning sample (:func:`app.robust.compute.compute_robust`, the same
samples for every trial: the nominal, the box's corners and a seeded Latin hypercube).

**The objective** (minimised)::

    10 · (number of samples not labelled stable) + worst error

where *worst error* is the largest error over the samples, each capped at 10: Exp. I's
RMS force error ``rms_err`` [N] (t >= 0.5 s) on the 1-DOF robot, Exp. IV's path RMS [mm]
on an arm; a diverged sample counts 10. So a trial that keeps every sample stable always
beats one that does not, and among those the smaller worst-case error wins. A gain set
the library refuses (e.g. J < 0 after scaling) is a pruned trial, not a crash.

The study lives in ``DIR/tune.journal`` (optuna's journal storage): ``--resume`` goes on
from it up to ``--budget`` trials in all. ``DIR/tune.json`` is rewritten after every
trial (so an interrupted run, Ctrl-C, leaves the trials so far), and at the end holds the
best trial and the **held-out check**: the tuned gains and the preset's own gains run on
``--holdout`` fresh Latin-hypercube samples (another seed, no nominal or corners), each
fraction stable reported. ``DIR/tuned.toml`` is the preset with the best gains (it passes
``psmc-tuner preset check``) and ``DIR/convergence.png`` the objective per trial.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from app.io.presets import Preset, PresetError, load_preset, preset_to_toml
from app.map.executors import ExecutorError, make_executor
from app.robust import uncertainty as unc
from app.robust.compute import compute_robust, default_executor, with_overrides
from controllers import VARIANTS, GainError
from controllers.errors import PsmcError

TUNABLE = ("K", "B", "L", "M", "H", "J", "F", "m", "b")
UNSTABLE_WEIGHT = 10.0
ERROR_CAP = 10.0
HOLDOUT_SEED_OFFSET = 1_000_003


class TuneError(PsmcError, ValueError):
    """Bad tuner input: one line for the user."""


def parse_over(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(n.strip() for n in str(text).split(",") if n.strip()))
    if not names:
        raise TuneError(f"--over needs at least one of {','.join(TUNABLE)}")
    for n in names:
        if n not in TUNABLE:
            raise TuneError(f"--over {n!r} is not one of: {', '.join(TUNABLE)}")
    return names


def parse_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in str(text).split(":"))
    except ValueError:
        raise TuneError(f"--range {text!r} must be LO:HI, e.g. 0.25:4") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise TuneError(f"--range {text!r}: need 0 < LO < HI")
    return lo, hi


def base_value(preset: Preset, name: str):
    src = preset.virtual_object if name in ("m", "b") else preset.gains
    return np.asarray(getattr(src, name), float)


def overrides_for(preset: Preset, scales: dict[str, float]) -> tuple:
    """The absolute values of the scaled names, as :class:`RobustChunk.overrides`."""
    out = []
    for name, s in scales.items():
        v = base_value(preset, name) * float(s)
        out.append((name, tuple(float(x) for x in v) if v.ndim else float(v)))
    return tuple(out)


def objective(result, variant: str) -> tuple[float, int, float]:
    """``(value, samples not stable, worst capped error)`` (see the module docstring)."""
    arm = result.arm
    err = np.asarray(result.metrics[variant]["path_rms" if arm else "rms_err"], float)
    if arm:
        err = err * 1e3
    err = np.where(np.isfinite(err), np.minimum(err, ERROR_CAP), ERROR_CAP)
    bad = sum(1 for lab in result.labels[variant] if lab != "stable")
    worst = float(err.max())
    return UNSTABLE_WEIGHT * bad + worst, bad, worst


@dataclasses.dataclass
class TuneSetup:
    preset: Preset
    box: dict
    samples: unc.Samples
    over: tuple
    scale_range: tuple
    variant: str
    duration: float
    budget: int
    seed: int
    holdout: int
    steps: int = 0  #: > 0: each scale on a log grid of this many values (tests)


def evaluate(setup: TuneSetup, scales: dict, executor, samples=None):
    """Run the samples with the scaled gains: the :class:`RobustResult`."""
    ov = overrides_for(setup.preset, scales)
    with_overrides(setup.preset, ov)  # refused gains raise here (GainError), not in a worker
    samples = samples or setup.samples
    return compute_robust(setup.preset, setup.box, samples, [setup.variant],
                          setup.duration, executor, overrides=ov,
                          chunk_size=split_size(setup.preset, len(samples), executor))


def split_size(preset: Preset, n: int, executor) -> int | None:
    """1-DOF samples per task: a trial's samples cut in one chunk per worker, so every
    worker runs a share of each trial (None: the default, one chunk, or one arm run per
    task)."""
    workers = getattr(executor, "workers", None)
    if preset.plant.get("kind") == "arm" or not workers or workers <= 1:
        return None
    return max(1, math.ceil(n / workers))


def suggest(trial, setup: TuneSetup) -> dict[str, float]:
    lo, hi = setup.scale_range
    if setup.steps:
        grid = np.geomspace(lo, hi, setup.steps)
        return {n: float(grid[trial.suggest_int(n, 0, setup.steps - 1)]) for n in setup.over}
    return {n: trial.suggest_float(n, lo, hi, log=True) for n in setup.over}


def scales_of(setup: TuneSetup, params: dict) -> dict[str, float]:
    if setup.steps:
        grid = np.geomspace(*setup.scale_range, setup.steps)
        return {n: float(grid[int(params[n])]) for n in setup.over}
    return {n: float(params[n]) for n in setup.over}


def run_tune(setup: TuneSetup, out: Path, resume: bool = False, executor="auto",
             progress: bool = True, on_trial=None) -> dict:
    """Run (or resume) the study; write tune.json after every trial, and at the end
    tuned.toml, convergence.png and the held-out check. Returns tune.json's data."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "tune.journal"
    if journal.exists() and not resume:
        journal.unlink()
    if resume and not journal.exists():
        raise TuneError(f"--resume: no study in {journal}")
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    storage = JournalStorage(JournalFileBackend(str(journal)))
    sampler = optuna.samplers.TPESampler(seed=setup.seed)
    study = optuna.create_study(study_name="tune", storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)
    if not study.trials and not setup.steps and setup.scale_range[0] <= 1.0 <= setup.scale_range[1]:
        study.enqueue_trial({n: 1.0 for n in setup.over})  # trial 0: the preset's own gains
    done = len([t for t in study.trials if t.state.is_finished()])
    todo = max(0, setup.budget - done)
    t0 = time.perf_counter()
    own = executor == "auto"
    if own:
        # the whole study's lane-seconds decide: a worker pool's start pays off over trials
        executor = make_executor(default_executor(setup.preset,
                                                  len(setup.samples) * max(1, todo), 1,
                                                  setup.duration))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=setup.budget, initial=done, desc="tune", unit="trial", leave=False)

    def fn(trial):
        scales = suggest(trial, setup)
        try:
            res = evaluate(setup, scales, executor)
        except (GainError, ValueError) as exc:
            trial.set_user_attr("refused", str(exc))
            raise optuna.TrialPruned(str(exc)) from None
        value, bad, worst = objective(res, setup.variant)
        trial.set_user_attr("unstable", bad)
        trial.set_user_attr("worst_error", worst)
        trial.set_user_attr("fraction_stable", res.fraction(setup.variant)["stable"])
        return value

    def callback(study, trial):
        write_json(setup, study, out, time.perf_counter() - t0, final=False)
        if bar is not None:
            bar.update(1)
            try:
                bar.set_postfix(best=f"{study.best_value:.3g}")
            except ValueError:
                pass
        if on_trial is not None:
            on_trial(study, trial)

    interrupted = False
    try:
        if todo:
            study.optimize(fn, n_trials=todo, callbacks=[callback], catch=())
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
    try:
        if interrupted:
            return write_json(setup, study, out, time.perf_counter() - t0, final=False,
                              interrupted=True)
        data = write_json(setup, study, out, time.perf_counter() - t0, final=True,
                          executor=executor)
    finally:
        if own:
            executor.close()
    return data


def tuned_preset(setup: TuneSetup, scales: dict) -> Preset:
    p = with_overrides(setup.preset, overrides_for(setup.preset, scales))
    text = ", ".join(f"{k} ×{v:.3g}" for k, v in scales.items())
    p = dataclasses.replace(
        p, name=f"{setup.preset.name}-tuned",
        description=f"{setup.preset.name} tuned by psmc-tuner tune ({setup.variant}; {text}) "
        f"over {len(setup.samples)} samples of {', '.join(setup.box)}",
        variant=setup.variant, uncertainty=dict(setup.box))
    return p.replace()  # through the TOML path: validated as a file would be


def write_json(setup: TuneSetup, study, out: Path, seconds: float, final: bool,
               interrupted: bool = False, executor=None) -> dict:
    import optuna

    trials = []
    for t in study.trials:
        if not t.state.is_finished():
            continue
        trials.append({"number": t.number, "state": t.state.name,
                       "scales": scales_of(setup, t.params) if t.params else {},
                       "value": t.value, **{k: t.user_attrs[k] for k in sorted(t.user_attrs)}})
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    data = {
        "preset": setup.preset.name, "variant": setup.variant, "over": list(setup.over),
        "range": list(setup.scale_range), "duration": setup.duration,
        "budget": setup.budget, "seed": setup.seed, "sampler": "optuna TPESampler",
        "objective": f"{UNSTABLE_WEIGHT:g} × samples not stable + worst error (capped at "
                     f"{ERROR_CAP:g}; rms_err [N] on the 1-DOF robot, path RMS [mm] on an arm)",
        "box": {k: list(v) for k, v in setup.box.items()},
        "samples": {"count": len(setup.samples), "method": setup.samples.method,
                    "seed": setup.samples.seed},
        "trials": trials, "seconds": round(seconds, 3), "interrupted": interrupted,
        "complete": final,
    }
    if complete:
        best = min(complete, key=lambda t: (t.value, t.number))
        scales = scales_of(setup, best.params)
        data["best"] = {"number": best.number, "value": best.value, "scales": scales,
                        "gains": {k: list(v) if isinstance(v, tuple) else v
                                  for k, v in overrides_for(setup.preset, scales)},
                        "robust_margin": {"fraction_stable":
                                          best.user_attrs.get("fraction_stable"),
                                          "unstable": best.user_attrs.get("unstable"),
                                          "worst_error": best.user_attrs.get("worst_error")}}
        if final:
            tp = tuned_preset(setup, scales)
            (out / "tuned.toml").write_text(preset_to_toml(tp))
            data["holdout"] = holdout(setup, scales, executor)
            plot_convergence(data, out / "convergence.png")
    (out / "tune.json").write_text(json.dumps(data, indent=1) + "\n")
    return data


def holdout_samples(setup: TuneSetup) -> unc.Samples:
    return unc.make_samples(setup.preset, setup.box, setup.holdout,
                            setup.seed + HOLDOUT_SEED_OFFSET, fresh=True)


def holdout(setup: TuneSetup, scales: dict, executor) -> dict:
    """The tuned and the preset's own gains on fresh samples: fraction stable of each."""
    s = holdout_samples(setup)
    ex = executor if executor is not None else "auto"
    tuned = evaluate(setup, scales, ex, s)
    own = compute_robust(setup.preset, setup.box, s, [setup.variant], setup.duration, ex)
    return {"samples": len(s), "seed": s.seed,
            "tuned": tuned.fraction(setup.variant)["stable"],
            "preset": own.fraction(setup.variant)["stable"],
            "tuned_worst_error": objective(tuned, setup.variant)[2],
            "preset_worst_error": objective(own, setup.variant)[2]}


def plot_convergence(data: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    done = [t for t in data["trials"] if t["value"] is not None]
    fig = Figure(figsize=(6.4, 3.6))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    if done:
        x = [t["number"] for t in done]
        y = [t["value"] for t in done]
        ax.scatter(x, y, s=12, c="0.5", label="trial")
        ax.plot(x, np.minimum.accumulate(y), color="#1f4e9c", lw=1.8, label="best so far")
        ax.axhline(UNSTABLE_WEIGHT, color="#8c2d2d", lw=0.8, ls="--",
                   label="below: every sample stable")
        ax.set_yscale("log", nonpositive="clip")
    ax.set_xlabel("trial", fontsize=8)
    ax.set_ylabel("objective", fontsize=8)
    h = data.get("holdout")
    extra = (f"; held-out {h['samples']}: tuned {100 * h['tuned']:.0f}% stable, preset "
             f"{100 * h['preset']:.0f}%") if h else ""
    ax.set_title(f"{data['preset']} {data['variant']}: tuning {','.join(data['over'])}{extra}",
                 fontsize=8)
    ax.legend(fontsize=7)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(str(path), dpi=110)


# -- the command -------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="psmc-tuner tune",
        description="Search gains (optuna TPE) that keep every sample of the plant's box "
        "stable and minimise the worst sample's error; writes tuned.toml, tune.json, "
        "convergence.png, and checks the result on held-out samples.")
    ap.add_argument("--preset", default="exp1-rubber")
    ap.add_argument("--over", default="K,B,L,M,H,J,m,b",
                    help=f"names to tune, comma-separated, any of {','.join(TUNABLE)} "
                    "(scales on the preset's values, per joint on an arm)")
    ap.add_argument("--range", default="0.25:4", metavar="LO:HI",
                    help="the scales' search range (log-uniform; default 0.25:4)")
    ap.add_argument("--vary", action="append", default=[], metavar="NAME:LO:HI")
    ap.add_argument("--samples", type=int, default=32, help="tuning samples (default 32)")
    ap.add_argument("--holdout", type=int, default=64, help="held-out samples (default 64)")
    ap.add_argument("--budget", type=int, default=200, help="trials in all (default 200)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variant", default=None, help="the scheme tuned (default the preset's)")
    ap.add_argument("--duration", type=float, default=None, metavar="S")
    ap.add_argument("--executor", default="auto", choices=("auto", "serial", "local", "dask"))
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS")
    ap.add_argument("--out", default=".", metavar="DIR")
    ap.add_argument("--resume", action="store_true", help="go on from DIR/tune.journal")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(list(argv) if argv is not None else None)

    try:
        if not 1 <= args.budget <= 100_000:
            raise TuneError(f"--budget {args.budget} is out of range; allowed 1..100000")
        if not 1 <= args.holdout <= unc.MAX_SAMPLES:
            raise TuneError(f"--holdout {args.holdout} is out of range; "
                            f"allowed 1..{unc.MAX_SAMPLES}")
        if not 1 <= args.samples <= unc.MAX_SAMPLES:
            raise TuneError(f"--samples {args.samples} is out of range; "
                            f"allowed 1..{unc.MAX_SAMPLES}")
        over = parse_over(args.over)
        rng = parse_range(args.range)
        preset = load_preset(args.preset)
        variant = args.variant or preset.variant
        if variant not in VARIANTS:
            raise TuneError(f"--variant {variant!r} is not one of: {', '.join(VARIANTS)}")
        if args.duration is not None and not (math.isfinite(args.duration)
                                              and 0.0 < args.duration <= 60.0):
            raise TuneError(f"--duration {args.duration!r} is out of range; allowed (0, 60] s")
        box = unc.make_box(preset, args.vary)
        samples = unc.make_samples(preset, box, args.samples, args.seed)
        setup = TuneSetup(preset, box, samples, over, rng, variant,
                          float(args.duration or preset.scenario.duration), args.budget,
                          args.seed, args.holdout)
        out = Path(args.out)
        ex = "auto" if args.executor == "auto" else make_executor(args.executor,
                                                                   args.scheduler)
        try:
            data = run_tune(setup, out, args.resume, ex, progress=not args.no_progress)
        finally:
            if ex != "auto":
                ex.close()
    except (ValueError, PresetError, ExecutorError, OSError) as exc:
        print(f"psmc-tuner tune: error: {exc}", file=sys.stderr)
        return 2
    n = len(data["trials"])
    if data.get("interrupted"):
        print(f"interrupted after {n} trials; {out / 'tune.json'} has them, "
              f"--resume goes on", file=sys.stderr)
        return 130
    best = data.get("best")
    if best is None:
        print(f"psmc-tuner tune: error: no trial of {n} ran (every gain set refused)",
              file=sys.stderr)
        return 2
    h = data["holdout"]
    sc = ", ".join(f"{k} ×{v:.3g}" for k, v in best["scales"].items())
    print(f"{preset.name} {variant}: {n} trials in {data['seconds']:.1f} s; best #{best['number']}"
          f" objective {best['value']:.4g} ({sc})")
    print(f"  tuning samples ({len(samples)}): stable "
          f"{100 * best['robust_margin']['fraction_stable']:.1f}%")
    print(f"  held-out samples ({h['samples']}): tuned {100 * h['tuned']:.1f}% stable, "
          f"the preset's gains {100 * h['preset']:.1f}%")
    print(f"wrote {out / 'tuned.toml'}\nwrote {out / 'tune.json'}\nwrote {out / 'convergence.png'}")
    return 0
