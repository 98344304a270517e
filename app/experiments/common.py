"""What Experiments I-III share: lanes for the 1-DOF robot, the fast loop, schedules, output.

:func:`run_1dof` is :func:`app.run.loop.run` on the plain-float fast paths
(``servo.step_scalar``, ``admittance.step_scalar``, ``plant.step_scalar``), or on their
fused form :func:`app.run.fast1dof.run_fused` where it applies. It follows the
same order at each sample (docs/design.md), so it returns the same traces to the last bit;
``tests/test_experiments.py`` checks that.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from app.run.fast1dof import fused_reason, run_fused
from app.run.loop import DivergedError, Lane, Trace
from controllers import LABELS, Admittance, Gains, make_controller
from plants.contact import NoContact, RubberSheet, Wall
from plants.hand import SpringHand1D
from plants.joint1dof import Joint1DOF, Joint1DOFParams
from plants.sensor import ForceSensor, SensorParams

DT = 1e-3
#: Sec. V-A's servo gains.
PAPER_GAINS = Gains(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=20.0)
#: Sec. V-A's virtual objects (m [kg], b [N·s/m]) per environment.
VIRTUAL_OBJECT = {"pole": (5.0, 5.0), "rubber": (1.0, 1.0)}
ENV_LABELS = {"pole": "aluminium pole", "rubber": "rubber sheet", "free": "free space"}


def make_environment(kind: str):
    """``"pole"`` -> :class:`Wall` (surface at 0), ``"rubber"`` -> :class:`RubberSheet`
    (surface at -0.137 m), ``"free"`` -> :class:`NoContact`; all with documented defaults."""
    if kind == "pole":
        return Wall()
    if kind == "rubber":
        return RubberSheet()
    if kind == "free":
        return NoContact()
    raise ValueError(f"environment = {kind!r} is not one of: pole, rubber, free")


def contact_position(env, force: float) -> float:
    """Position [m] at which ``env`` pushes back with ``force`` [N] >= 0 at rest."""
    if isinstance(env, Wall):
        return env.surface - force / env.stiffness
    if isinstance(env, RubberSheet):
        return env.surface - env.indentation_for(force)
    return 0.0


class SquareSchedule:
    """``f_d(t)``: ``first`` for ``period`` seconds, then ``second``, alternating (Exp. I)."""

    def __init__(self, first: float = -8.0, second: float = -3.0, period: float = 0.5) -> None:
        if not (math.isfinite(first) and math.isfinite(second)) or not period > 0:
            raise ValueError(f"period = {period!r} is out of range; allowed (0, inf)")
        self.first, self.second, self.period = float(first), float(second), float(period)

    def __call__(self, t: float) -> float:
        # A small epsilon keeps k*dt from landing on the wrong side of a switch by rounding.
        return self.first if int((t + 1e-9) // self.period) % 2 == 0 else self.second


class ConstantSchedule:
    """``f_d(t) = value``."""

    def __init__(self, value: float) -> None:
        self.value = float(value)

    def __call__(self, t: float) -> float:
        return self.value


def make_lane(
    variant: str,
    gains: Gains,
    environment,
    virtual_object: tuple[float, float],
    p0: float,
    f_d: Callable[[float], float],
    *,
    name: str | None = None,
    plant_params: Joint1DOFParams | None = None,
    sensor: SensorParams | None = None,
    hand: SpringHand1D | None = None,
    dt: float = DT,
) -> Lane:
    """One 1-DOF lane: servo ``variant`` + virtual object + a fresh plant at rest at ``p0``."""
    plant = Joint1DOF(
        plant_params,
        environment=environment,
        sensor=ForceSensor(sensor or SensorParams(), dt),
        hand=hand,
        dt=dt,
    )
    plant.reset(p0)
    m, b = virtual_object
    return Lane(
        name=name or LABELS.get(variant, variant),
        servo=make_controller(variant, gains, dt, 1),
        admittance=Admittance(m, b, dt, 1),
        plant=plant,
        f_d=f_d,
    )


def run_1dof(
    lanes: Sequence[Lane],
    duration: float,
    dt: float = DT,
    hand_motion=None,
    progress: bool | str = False,
    reset: bool = True,
    record_extra: bool = False,
    check_every: int = 50,
    on_diverge: str = "raise",
    bar=None,
    fused: bool = True,
) -> list[Trace]:
    """Run 1-DOF lanes on the scalar fast paths; same traces as :func:`app.run.loop.run`.

    Args:
        lanes: lanes whose plants are :class:`~plants.joint1dof.Joint1DOF` (placed by the
            caller with ``plant.reset``) and whose servos have scalar gains.
        duration: simulated time in [s].
        dt: sample time in [s].
        hand_motion: an object with ``target(t)`` (e.g. :class:`~plants.hand.BackAndForth`);
            every plant's ``hand_target`` is set to it before each sample, as a
            ``before_step`` would with :func:`app.run.loop.run`.
        progress: show a tqdm bar (a string is its description).
        reset: reset servo and virtual object at the plant's position first (Lane.reset).
        record_extra: also record ``p_link``, ``f_env`` and ``f_hand`` in ``Trace.extra``.
        check_every: test the plants for divergence every this many samples.
        on_diverge: ``"raise"`` (as :func:`app.run.loop.run`) or ``"stop"``: end that lane,
            set ``lane.diverged``, fill the rest of its trace with NaN and go on.
        bar: an open tqdm bar to advance instead of making one (for several runs).
        fused: run a lane with :func:`app.run.fast1dof.run_fused` (one loop, all laws inlined,
            same traces and final state) when :func:`app.run.fast1dof.fused_reason` allows;
            False always takes the per-call path.

    Raises:
        DivergedError: a plant's state became non-finite or ran away (``on_diverge="raise"``).
    """
    if on_diverge not in ("raise", "stop"):
        raise ValueError(f"on_diverge = {on_diverge!r} is not one of: raise, stop")
    n = int(round(duration / dt))
    if reset:
        for lane in lanes:
            lane.reset()
    times = [k * dt for k in range(n)]
    targets = [hand_motion.target(t) for t in times] if hand_motion is not None else None
    traces = []
    own_bar = bar is None and bool(progress)
    if own_bar:
        from tqdm import tqdm

        bar = tqdm(
            total=n * len(lanes),
            desc=progress if isinstance(progress, str) else "simulating",
            unit="step",
            unit_scale=True,
            leave=False,
            mininterval=0.25,
        )
    for lane in lanes:
        traces.append(
            _run_lane(
                lane,
                times,
                targets,
                dt,
                record_extra,
                check_every,
                bar,
                on_diverge == "raise",
                fused,
            )
        )
    if own_bar:
        bar.close()
    return traces


def run_groups(
    name: str,
    groups: dict[str, Sequence[Lane]],
    duration: float,
    dt: float,
    progress: bool,
    metric: Callable[[Trace], dict],
    title: Callable[[str], str],
    columns: Sequence[tuple[str, str, str]],
) -> tuple[dict[str, list[Trace]], dict[str, dict[str, dict]], str]:
    """Run each group's lanes by :func:`run_1dof` (a lane that diverges stops, the others go
    on) under one progress bar named ``name``.

    Returns:
        the traces and the metrics (``metric(trace)`` by lane name) of each group, and the
        groups' tables (:func:`format_table` of ``title(group)`` and ``columns``).
    """
    bar = None
    if progress:
        from tqdm import tqdm

        total = int(round(duration / dt)) * sum(len(lanes) for lanes in groups.values())
        bar = tqdm(total=total, desc=name, unit="step", unit_scale=True, leave=False,
                   mininterval=0.25)
    traces, all_metrics, tables = {}, {}, []
    try:
        for group, lanes in groups.items():
            traces[group] = run_1dof(lanes, duration, dt, on_diverge="stop", bar=bar)
            all_metrics[group] = {tr.name: metric(tr) for tr in traces[group]}
            tables.append(format_table(title(group), all_metrics[group], columns))
    finally:
        if bar is not None:
            bar.close()
    return traces, all_metrics, "\n\n".join(tables)


def _run_lane(
    lane: Lane, times, targets, dt, record_extra, check_every, bar, strict, fused=True
) -> Trace:
    plant, servo, adm = lane.plant, lane.servo, lane.admittance
    F = float(np.asarray(servo.effective_gains.F).reshape(-1)[0])
    F_sat = F * (1 - 1e-12)
    f_ds = [float(lane.f_d(t)) for t in times]
    n = len(times)
    P, PD, TAU, FF, SIG = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
    PL, FE, FH = ([0.0] * n, [0.0] * n, [0.0] * n) if record_extra else (None, None, None)
    pos, meas, astep, sstep, pstep = (
        plant.position_scalar,
        plant.measured_force_scalar,
        adm.step_scalar,
        servo.step_scalar,
        plant.step_scalar,
    )
    chunk = max(1, int(check_every))
    end = n
    if fused and fused_reason(servo, adm, plant) is None:  # app/run/fast1dof.py: same traces
        extra_bufs = (PL, FE, FH) if record_extra else None
        end = run_fused(servo, adm, plant, f_ds, targets, (P, PD, TAU, FF, SIG), extra_bufs,
                        chunk, bar)
        if end < n:
            lane.diverged = True
            if strict:
                t_end = times[min(n, end + chunk) - 1]
                raise DivergedError(f"lane {lane.name!r} diverged by t = {t_end:.3f} s")
    else:
        for k0 in range(0, n, chunk):
            for k in range(k0, min(n, k0 + chunk)):
                if targets is not None:
                    plant.hand_target = targets[k]
                p = pos()
                f = meas()
                if record_extra:
                    PL[k], FE[k], FH[k] = plant.link_position, plant.f_env, plant.f_hand
                p_d = astep(f, f_ds[k])
                tau = sstep(p_d, p)
                pstep(tau)
                P[k], PD[k], TAU[k], FF[k], SIG[k] = p, p_d, tau, f, servo.sigma_scalar
            if bar is not None:
                bar.update(min(n, k0 + chunk) - k0)
            if not plant.is_finite():
                lane.diverged = True
                t_end = times[min(n, k0 + chunk) - 1]
                if strict:
                    raise DivergedError(f"lane {lane.name!r} diverged by t = {t_end:.3f} s")
                end = k0
                break
    if end < n:
        nan = [math.nan] * (n - end)
        for buf in (P, PD, TAU, FF, SIG) + ((PL, FE, FH) if record_extra else ()):
            buf[end:] = nan
        if bar is not None:
            bar.update(n - end)

    def col(x):
        return np.asarray(x, dtype=float).reshape(n, 1)

    tau_arr = col(TAU)
    extra = {}
    if record_extra:
        extra = {"p_link": col(PL), "f_env": col(FE), "f_hand": col(FH)}
    if end < n:
        extra["diverged_at"] = times[end]
    return Trace(
        name=lane.name,
        t=np.asarray(times, dtype=float),
        p=col(P),
        p_d=col(PD),
        tau=tau_arr,
        f=col(FF),
        f_d=col(f_ds),
        sigma=col(SIG),
        saturated=np.abs(tau_arr) >= F_sat,
        extra=extra,
    )


# -- results and output --------------------------------------------------------------------
@dataclasses.dataclass
class ExperimentResult:
    """What an experiment returns: its traces by group, metrics by group and lane, a table."""

    name: str
    traces: dict[str, list[Trace]]
    metrics: dict[str, dict[str, dict[str, float]]]
    params: dict
    table: str = ""
    files: dict[str, str] = dataclasses.field(default_factory=dict)

    def to_json(self) -> dict:
        """Metrics and parameters as plain JSON data."""
        return {"experiment": self.name, "params": self.params, "metrics": self.metrics}


#: The 1-DOF experiments' metrics as table columns: (metric key, header, format); each
#: experiment picks its own with :func:`columns`.
METRIC_COLUMNS = [
    ("rms_err", "rms err N", ".2f"), ("rms_f", "rms|f| N", ".2f"),
    ("peak_f", "peak|f| N", ".1f"), ("osc", "osc N", ".2f"),
    ("lost", "lost", ".3f"), ("sat", "sat", ".3f"), ("reversals", "±F rev", ".0f"),
    ("max_jump", "max Δτ N", ".2f"), ("roughness", "df/dt N/s", ".0f"),
    ("stroke", "stroke m", ".3f"), ("t_contact", "t contact", ".3f"),
    ("bounces", "bounces", ".0f"), ("settled_std", "std last1s", ".3f"),
]


def columns(*keys: str) -> list[tuple[str, str, str]]:
    """The :data:`METRIC_COLUMNS` of ``keys``, in that order (for :func:`format_table`)."""
    by_key = {c[0]: c for c in METRIC_COLUMNS}
    return [by_key[k] for k in keys]


def save_figure(fig, path, title: str, top: float | None = None,
                tick_size: float | None = None) -> None:
    """Title ``fig``, lay it out below the title at ``top`` (None: as drawn), write it to
    ``path`` (PNG, 110 dpi) and close it; with ``tick_size``, every axis's tick labels in
    that size first."""
    import matplotlib.pyplot as plt

    if tick_size is not None:
        for ax in fig.axes:
            ax.tick_params(labelsize=tick_size)
    fig.suptitle(title, fontsize=10)
    if top is not None:
        fig.tight_layout(rect=(0, 0, 1, top))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_table(
    title: str, rows: dict[str, dict[str, float]], columns: Sequence[tuple[str, str, str]]
) -> str:
    """A fixed-width text table: ``columns`` = (metric key, header, format)."""
    name_w = max([len("scheme")] + [len(r) for r in rows])
    heads = [h for _, h, _ in columns]
    widths = [max(len(h), 9) for h in heads]
    lines = [
        title,
        "  ".join(["scheme".ljust(name_w)] + [h.rjust(w) for h, w in zip(heads, widths)]),
    ]
    for name, m in rows.items():
        cells = []
        for (key, _, fmt), w in zip(columns, widths):
            v = m.get(key, float("nan"))
            cells.append(format(v, fmt).rjust(w))
        lines.append("  ".join([name.ljust(name_w)] + cells))
    return "\n".join(lines)


def parser(name: str, description: str, default_duration: float) -> argparse.ArgumentParser:
    """The shared command line: ``--json --png --rrd --out --duration --quick --no-progress``."""
    ap = argparse.ArgumentParser(prog=f"psmc-tuner experiment {name}", description=description)
    ap.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    ap.add_argument("--png", metavar="FILE", help="write the figure (PNG)")
    ap.add_argument("--rrd", metavar="FILE", help="save the traces as a rerun recording")
    ap.add_argument(
        "--out",
        metavar="DIR",
        help=f"write {name}.json, {name}.png (and {name}.rrd with --rrd-out) into DIR",
    )
    ap.add_argument("--rrd-out", action="store_true", help=f"with --out, also write {name}.rrd")
    ap.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help=f"simulated seconds per run (default {default_duration:g})",
    )
    ap.add_argument("--quick", action="store_true", help="shorter runs (for a smoke test)")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return ap


def check_duration(value: float | None, default: float) -> float:
    """Validate ``--duration`` (finite, in (0, 600] s)."""
    if value is None:
        return default
    if not math.isfinite(value) or not 0.0 < value <= 600.0:
        raise ValueError(f"duration = {value!r} is out of range; allowed (0, 600] s")
    return float(value)


def output_paths(args: argparse.Namespace, name: str) -> dict[str, Path]:
    """Where to write json/png/rrd, from ``--json/--png/--rrd`` and ``--out``."""
    paths: dict[str, Path] = {}
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        paths["json"] = out / f"{name}.json"
        paths["png"] = out / f"{name}.png"
        if args.rrd_out:
            paths["rrd"] = out / f"{name}.rrd"
    for kind in ("json", "png", "rrd"):
        if getattr(args, kind):
            paths[kind] = Path(getattr(args, kind))
    return paths


def write_json(result: ExperimentResult, path: Path) -> None:
    """Write :meth:`ExperimentResult.to_json` (NaN/inf become null)."""

    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, (float, np.floating)):
            return float(x) if math.isfinite(x) else None
        if isinstance(x, np.integer):
            return int(x)
        return x

    Path(path).write_text(json.dumps(clean(result.to_json()), indent=2) + "\n")


def write_rrd(result: ExperimentResult, path: Path) -> None:
    """Save all traces (lanes prefixed by their group) via :mod:`app.traces`."""
    from app.traces import save_traces_rrd

    traces = []
    for group, lanes in result.traces.items():
        for tr in lanes:
            traces.append(dataclasses.replace(tr, name=f"{group}/{tr.name}"))
    save_traces_rrd(traces, str(path), app_id=f"psmc-tuner-{result.name}")


def finish(
    result: ExperimentResult, paths: dict[str, Path], plot: Callable[[ExperimentResult, Path], None]
) -> int:
    """Print the table, write the requested files; returns the exit code."""
    print(result.table)
    if "json" in paths:
        write_json(result, paths["json"])
        result.files["json"] = str(paths["json"])
    if "png" in paths:
        plot(result, paths["png"])
        result.files["png"] = str(paths["png"])
    if "rrd" in paths:
        try:
            write_rrd(result, paths["rrd"])
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        result.files["rrd"] = str(paths["rrd"])
    for kind, path in result.files.items():
        print(f"wrote {kind}: {path}")
    return 0


def cli(
    name: str,
    description: str,
    default_duration: float,
    run: Callable[..., ExperimentResult],
    plot: Callable[[ExperimentResult, Path], None],
    argv: Sequence[str] | None,
    plant_options: bool = False,
) -> int:
    """Parse the shared options, run, print and write. Bad input: one line, exit code 2.

    With ``plant_options`` (the 1-DOF experiments) ``--mass KG`` and ``--elastic`` change
    the :class:`~plants.joint1dof.Joint1DOFParams` passed to ``run(plant=...)``.
    """
    ap = parser(name, description, default_duration)
    if plant_options:
        ap.add_argument(
            "--mass",
            type=float,
            default=None,
            metavar="KG",
            help="robot mass M_r along the arc (default 10 kg)",
        )
        ap.add_argument(
            "--elastic",
            action="store_true",
            help="model the harmonic drive as two masses and a spring",
        )
    args = ap.parse_args(list(argv) if argv is not None else None)
    try:
        duration = check_duration(args.duration, default_duration)
        paths = output_paths(args, name)
        kwargs = {}
        if plant_options and (args.mass is not None or args.elastic):
            pp = Joint1DOFParams(elastic=args.elastic)
            if args.mass is not None:
                pp = dataclasses.replace(
                    pp, mass=args.mass, motor_mass=min(pp.motor_mass, 0.6 * args.mass)
                )
            kwargs["plant"] = pp
        result = run(
            duration=duration,
            quick=args.quick and args.duration is None,
            progress=not args.no_progress,
            **kwargs,
        )
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except DivergedError as exc:
        print(f"error: simulation diverged: {exc}", file=sys.stderr)
        return 1
    return finish(result, paths, plot)


def experiment_main(name: str, description: str, default_duration: float,
                    run: Callable[..., ExperimentResult],
                    plot: Callable[[ExperimentResult, Path], None],
                    plant_options: bool = False) -> Callable[[Sequence[str] | None], int]:
    """An experiment's ``main(argv)``: :func:`cli` with these arguments."""

    def main(argv: Sequence[str] | None = None) -> int:
        return cli(name, description, default_duration, run, plot, argv, plant_options)

    main.__doc__ = (f"``psmc-tuner experiment {name} [--json FILE] [--png FILE] [--rrd FILE] "
                    "[--out DIR] ...``.")
    return main
