"""The web app's *Robust* tab: the current gains over a box of plants, and the tuner.

As the Map tab, it runs on the **base joint as the 1-DOF robot**
(:func:`app.io.base_joint.to_1dof_preset`) with the current scheme, gains and scenario.
The box is set as factors on the plant's nominal values (mass, Coulomb and viscous
friction, the contact's stiffness: a wall's k or the rubber's φ), starting from the
preset's ``[uncertainty]`` where it has one and from the issue's plausible box otherwise
(M_r ×0.6–1, friction ×0.5–1.5, viscous ×0.5–4, stiffness ×0.5–2). A range whose two
factors are equal is not varied.

* *check robustness* runs the samples (:func:`app.robust.compute.compute_robust`) in
  worker processes (:class:`app.map.executors.LocalExecutor`, started at the first use and
  kept) while the simulation keeps running, and reports the fraction stable and the worst
  sample.
* *tune* runs :func:`app.robust.tune.run_tune` (optuna, the same worker processes) in a
  background thread, with its progress and the best trial so far; *load tuned gains* puts
  the best gains in the sliders (joint 1, converted by the arc radius as the Map tab does).

:class:`ContactNotice` is the Map tab's notice: when the scenario has no contact and no
force input, a map of it is uniformly stable and says nothing; the notice says so and
offers the ``arm-base-joint`` preset (Exp. I's f_d switching against the pole).
"""

from __future__ import annotations

import logging
import tempfile
import threading
import traceback
from pathlib import Path

import numpy as np

from app.io.base_joint import to_1dof_preset
from app.io.presets import load_preset
from app.map.executors import LocalExecutor
from app.robust.compute import compute_robust
from app.robust.tune import TuneSetup, run_tune
from app.robust.uncertainty import make_samples, nominal
from app.server.panel_ranges import GAIN_SLIDERS

log = logging.getLogger(__name__)

#: name -> (label, default factor range) of the box, as factors on the nominal.
FACTORS = {
    "mass": ("robot mass M_r", (0.6, 1.0)),
    "coulomb": ("Coulomb friction", (0.5, 1.5)),
    "viscous": ("viscous friction", (0.5, 4.0)),
    "contact": ("contact stiffness", (0.5, 2.0)),
}
TUNE_OVER = ("K", "B", "L", "M", "H", "J", "m", "b")
NOTICE_PERIOD = 1.0
CONTACT_PRESET = "arm-base-joint"


def has_input(preset) -> bool:
    """Does the 1-DOF scenario touch an environment or get a force input (f_d, a hand)?"""
    sc = preset.scenario
    wants = any(v != 0.0 for v in (sc.f_d, *sc.f_d_switch))
    return (preset.environment.get("kind") != "none" and wants) or sc.hand_motion != "none"


def box_from_factors(preset, factors: dict[str, tuple[float, float]]) -> dict:
    """The ``[uncertainty]`` box (1-DOF names, absolute values) of factor ranges."""
    box = {}
    env = preset.environment.get("kind")
    for name, (lo, hi) in factors.items():
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or lo > hi:
            raise ValueError(f"{FACTORS[name][0]}: need 0 < from <= to, got ×{lo:g} … ×{hi:g}")
        if lo == hi:
            continue
        if name == "contact":
            if env == "wall":
                n = nominal(preset, "stiffness")
                box["stiffness"] = (lo * n, hi * n)
            elif env == "rubber":
                box["rubber_factor"] = (lo, hi)
            continue
        n = nominal(preset, name)
        box[name] = (lo * n, hi * n)
    return box


def factors_from_table(preset) -> dict[str, tuple[float, float]]:
    """The preset's ``[uncertainty]`` (1-DOF) as factors; the defaults where it has none."""
    out = {k: v[1] for k, v in FACTORS.items()}
    for name, (lo, hi) in preset.uncertainty.items():
        key = {"stiffness": "contact", "rubber_factor": "contact"}.get(name, name)
        if key not in out:
            continue
        n = 1.0 if name == "rubber_factor" else nominal(preset, name)
        if n > 0:
            out[key] = (lo / n, hi / n)
    return out


class RobustTab:
    """Widgets and workers of the Robust tab (built inside the tab's ``with`` block).

    Handles kept for tests: ``from_numbers`` / ``to_numbers`` (per name of
    :data:`FACTORS`), ``samples_number``, ``check_button``, ``budget_number``,
    ``tune_button``, ``progress``, ``status``, ``load_button``; ``result`` (the last
    :class:`~app.robust.compute.RobustResult`), ``tuned`` (the last tune.json data).
    """

    def __init__(self, app, workers: int | None = None) -> None:
        self.app, self.sim = app, app.sim
        self.workers = workers
        self.result = None
        self.tuned = None
        self.factors: dict[str, float] = {}
        self._executor = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        gui = app.server.gui
        gui.add_markdown("The current gains over a box of plants (the base joint as the "
                         "1-DOF robot); factors on the nominal plant, equal = not varied.")
        self.from_numbers, self.to_numbers = {}, {}
        for name, (label, (lo, hi)) in FACTORS.items():
            self.from_numbers[name] = gui.add_number(f"{label} from ×", lo, step=0.05,
                                                     min=0.01, max=100.0)
            self.to_numbers[name] = gui.add_number(f"{label} to ×", hi, step=0.05,
                                                   min=0.01, max=100.0)
        self.reload_button = gui.add_button("ranges from the preset",
                                            hint="the loaded preset's [uncertainty] table")
        self.samples_number = gui.add_number("samples", 32, step=1, min=1, max=512,
                                             hint="the nominal, the box's corners, a Latin "
                                                  "hypercube")
        self.check_button = gui.add_button("check robustness")
        self.budget_number = gui.add_number("tune trials", 40, step=1, min=1, max=2000)
        self.tune_button = gui.add_button(
            "tune", hint="optuna over K, B, L, M, H, J, m, b (×0.25-4): stable on every "
                         "sample, then the smallest worst-case force error")
        self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        self.status = gui.add_markdown("Set the ranges and press *check robustness*.")
        self.load_button = gui.add_button("load tuned gains", visible=False)
        app.bind(self.reload_button, lambda e: self.reload_ranges())
        app.bind(self.check_button, self._on_check)
        app.bind(self.tune_button, self._on_tune)
        app.bind(self.load_button, lambda e: self.load_tuned())
        self.reload_ranges()

    # ------------------------------------------------------------------ inputs
    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _preset(self):
        arm = self.sim.to_preset()
        one = to_1dof_preset(arm)
        r = float(one.plant.get("radius", 1.0)) if arm.plant.get("kind") == "arm" else 1.0
        self.factors = {n: r * r for n in ("K", "B", "L", "M", "m", "b")}
        self.factors.update(H=1.0, J=1.0, F=r)
        return one

    def reload_ranges(self) -> None:
        loaded = getattr(self.sim, "loaded_preset", None) or self.sim.to_preset()
        for name, (lo, hi) in factors_from_table(to_1dof_preset(loaded)).items():
            self.from_numbers[name].value = round(float(lo), 6)
            self.to_numbers[name].value = round(float(hi), 6)

    def setup(self):
        """The 1-DOF preset, box and samples of the current inputs (ValueError: refused)."""
        preset = self._preset()
        factors = {n: (float(self.from_numbers[n].value), float(self.to_numbers[n].value))
                   for n in FACTORS}
        box = box_from_factors(preset, factors)
        if not box:
            raise ValueError("nothing varies: give at least one range with from < to")
        n = self.samples_number.value
        if int(n) != n:
            raise ValueError(f"samples must be a whole number, got {n:g}")
        return preset, box, make_samples(preset, box, int(n))

    def _get_executor(self):
        if self._executor is None:
            self._executor = LocalExecutor(self.workers)
        return self._executor

    def _start(self, target, *args) -> None:
        if self.busy:
            raise ValueError("a robustness job is running; wait for it to finish")
        self.progress.value, self.progress.visible = 0.0, True
        self.check_button.disabled = self.tune_button.disabled = True
        self._thread = threading.Thread(target=self._guard, args=(target, *args),
                                        name="psmc-robust", daemon=True)
        self._thread.start()

    def _guard(self, target, *args) -> None:
        try:
            target(*args)
        except Exception as exc:  # noqa: BLE001 - report, keep the app up
            log.error("robust tab:\n%s", traceback.format_exc())
            self.status.content = f"**failed**: {type(exc).__name__}: {exc}"
            self.app.notify("Robustness failed", f"{type(exc).__name__}: {exc}", color="red")
        finally:
            self.progress.visible = False
            self.check_button.disabled = self.tune_button.disabled = False

    # ------------------------------------------------------------------ check
    def _on_check(self, event) -> None:
        preset, box, samples = self.setup()
        self.status.content = f"running {len(samples)} samples of {', '.join(box)}…"
        self._start(self._check, preset, box, samples, self.sim.variant)

    def _check(self, preset, box, samples, variant) -> None:

        def progress(done, total):
            self.progress.value = 100.0 * done / total

        res = compute_robust(preset, box, samples, [variant], None, self._get_executor(),
                             progress=progress)
        with self._lock:
            self.result = res
        self.status.content = summary_text(res, variant)

    # ------------------------------------------------------------------ tune
    def _on_tune(self, event) -> None:
        preset, box, samples = self.setup()
        budget = self.budget_number.value
        if int(budget) != budget or not 1 <= budget <= 2000:
            raise ValueError(f"tune trials = {budget:g}; allowed whole numbers 1..2000")
        setup = TuneSetup(preset, box, samples, TUNE_OVER, (0.25, 4.0), self.sim.variant,
                          preset.scenario.duration, int(budget), 0, len(samples))
        self.load_button.visible = False
        self.status.content = f"tuning: {int(budget)} trials of {len(samples)} samples…"
        self._start(self._tune, setup)

    def _tune(self, setup) -> None:

        def on_trial(study, trial):
            self.progress.value = 100.0 * (trial.number + 1) / setup.budget
            try:
                best = study.best_trial
            except ValueError:
                return
            self.status.content = (
                f"tuning: trial {trial.number + 1} / {setup.budget}; best #{best.number}: "
                f"objective {best.value:.3g}, stable on "
                f"{100 * best.user_attrs.get('fraction_stable', 0.0):.0f}% of the samples")

        with tempfile.TemporaryDirectory(prefix="psmc-tune-") as tmp:
            data = run_tune(setup, Path(tmp), executor=self._get_executor(), progress=False,
                            on_trial=on_trial)
        with self._lock:
            self.tuned = data
        best, h = data["best"], data["holdout"]
        sc = ", ".join(f"{k} ×{v:.2g}" for k, v in best["scales"].items())
        self.status.content = (
            f"tuned ({len(data['trials'])} trials): objective {best['value']:.3g}, stable on "
            f"{100 * best['robust_margin']['fraction_stable']:.0f}% of the samples; held-out "
            f"{h['samples']}: tuned {100 * h['tuned']:.0f}%, current gains "
            f"{100 * h['preset']:.0f}%. ({sc})")
        self.load_button.visible = True

    def load_tuned(self) -> None:
        """Put the best tuned gains into the sliders (joint 1 on the arm)."""
        data = self.tuned
        if data is None or "best" not in data:
            raise ValueError("tune first")
        gains, vo = {}, {}
        for name, value in data["best"]["gains"].items():
            v = float(np.ravel(value)[0]) * self.factors.get(name, 1.0)
            if name in ("m", "b"):
                vo[name] = v
                continue
            lo, hi, _ = GAIN_SLIDERS[name]
            if not lo <= v <= hi:
                raise ValueError(f"tuned {name} = {v:g} (joint units) is outside the slider's "
                                 f"range [{lo:g}, {hi:g}]; not applied")
            gains[name] = v
        joint = 0 if self.sim.dof > 1 else None
        self.sim.set_gains(joint=joint, **gains)
        if vo:
            self.sim.set_virtual_object(joint=0, **vo)
        self.app.sync_panel()
        self.app.notify("Tuned gains loaded", "into the sliders", auto_close=3.0)

    def close(self) -> None:
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._executor is not None:
            self._executor.close()
            self._executor = None


def summary_text(res, variant: str) -> str:
    frac = res.fraction(variant)
    w = res.worst(variant)
    vals = ", ".join(f"{k} = {v:.3g}" for k, v in res.samples.sample(w).items())
    return (f"**{100 * frac['stable']:.0f}% stable** over {len(res.samples)} samples ("
            + ", ".join(f"{k} {100 * f:.0f}%" for k, f in frac.items() if k != "stable")
            + f"); nominal **{res.labels[variant][0]}**; worst: **{res.labels[variant][w]}** "
            f"at {vals} (RMS error {res.metrics[variant]['rms_err'][w]:.2f} N).")


class ContactNotice:
    """The Map tab's notice for a scenario with no contact and no force input."""

    def __init__(self, app) -> None:
        self.app, self.sim = app, app.sim
        gui = app.server.gui
        self.text = gui.add_markdown("", visible=False)
        self.button = gui.add_button(f"load {CONTACT_PRESET} (Exp. I against the pole)",
                                     visible=False)
        app.bind(self.button, self._on_load)
        self._stop = threading.Event()
        self.update()
        self._thread = threading.Thread(target=self._loop, name="psmc-map-notice", daemon=True)
        self._thread.start()

    def update(self) -> bool:
        """Show or hide the notice for the current scenario; True when shown."""
        try:
            show = not has_input(to_1dof_preset(self.sim.to_preset()))
        except Exception:  # noqa: BLE001 - a scenario the translation refuses: no notice
            show = False
        if show:
            self.text.content = (
                "**This scenario has no contact and no force input** (free space, nothing "
                "scripted): every cell would be stable, and the map says nothing. Load a "
                "scenario that does, e.g. the base joint against the pole with Exp. I's "
                "f_d switching.")
        if self.text.visible != show:
            self.text.visible = self.button.visible = show
        return show

    def _loop(self) -> None:
        while not self._stop.wait(NOTICE_PERIOD):
            try:
                self.update()
            except Exception:  # noqa: BLE001 - never stop the app
                log.debug("map notice:\n%s", traceback.format_exc())

    def _on_load(self, event) -> None:
        self.sim.apply_preset(load_preset(CONTACT_PRESET))
        self.app.sync_panel()
        self.update()
        self.app.notify("Loaded", f"preset {CONTACT_PRESET}", auto_close=3.0)

    def close(self) -> None:
        self._stop.set()
