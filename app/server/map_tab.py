"""The web app's *Map* tab: a stability map of the current state, computed while the
simulation runs, with the current gains marked and any cell loadable into the sliders.

The app always simulates an arm; the map runs on its **base joint as the 1-DOF robot**
(:func:`app.io.base_joint.to_1dof_preset`: the same physics, seen along the arc, so the
batched 1-DOF kernel computes a 32 × 32 map in seconds). Its axes are in 1-DOF units
(N/m, kg, ...); the arm's joint-1 values are converted by the arc radius both ways (the
marker, and a cell loaded into the sliders). In joint-space mode the map is joint 1's.

The cells run in worker processes (:class:`app.map.executors.LocalExecutor`, started at
the first *compute* and kept), so the simulation thread keeps its pace; a collector
thread here advances the progress bar and draws the heatmap (matplotlib's object API,
:func:`app.map.figure.render_image`). viser's image element has no click events, so a
cell is picked with two sliders (its column and row) and loaded with a button.
"""

from __future__ import annotations

import functools
import logging
import threading
import traceback

import numpy as np

from app.io.base_joint import to_1dof_preset
from app.map.axes import AXES_1DOF, GAIN_AXES, parse_axis, preset_value
from app.map.compute import compute_map
from app.map.executors import LocalExecutor
from app.map.figure import render_image
from app.server.panel_ranges import GAIN_SLIDERS, JOINT_UNITS
from app.server.robust_tab import ContactNotice

log = logging.getLogger(__name__)

#: Axis defaults (1-DOF units) when an axis is picked in the dropdown.
DEFAULT_RANGES = {
    "K": (1e4, 3e5), "B": (100.0, 3000.0), "L": (1e4, 3e5), "M": (0.5, 20.0),
    "H": (0.05, 1.0), "J": (0.002, 0.2), "F": (5.0, 50.0), "m": (0.1, 20.0), "b": (0.1, 20.0),
    "mass": (2.0, 20.0), "friction": (0.5, 20.0), "stiffness": (1e4, 1e6),
}
#: How often the marker (the current gains) is checked for a change [s].
MARKER_PERIOD = 0.5


class MapTab:
    """Widgets and workers of the Map tab (built inside the tab's ``with`` block).

    Handles kept for tests: ``axis_dropdowns`` ("x", "y"), ``low_numbers``,
    ``high_numbers``, ``count_numbers``, ``log_checkbox``, ``duration_number``,
    ``compute_button``, ``progress``, ``status``, ``image``, ``pick_sliders`` ("x", "y"),
    ``cell_text``, ``load_button``; ``result`` is the last :class:`~app.map.MapResult`.
    """

    def __init__(self, app, workers: int | None = None) -> None:
        self.app, self.sim = app, app.sim
        self.workers = workers
        self.result = None
        self.preset = None  # the 1-DOF preset of the last map
        self.factors: dict[str, float] = {}  # arm value = 1-DOF value * factor (joint 1)
        self._executor = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._drawn_marker = None
        gui = app.server.gui
        self.notice = ContactNotice(app)  # no contact, no force input: say so, offer one
        names = tuple(AXES_1DOF)
        self.axis_dropdowns: dict = {}
        self.low_numbers: dict = {}
        self.high_numbers: dict = {}
        self.count_numbers: dict = {}
        for axis, name in (("x", "K"), ("y", "L")):
            lo, hi = DEFAULT_RANGES[name]
            self.axis_dropdowns[axis] = gui.add_dropdown(
                f"{axis} axis", names, initial_value=name,
                hint="a gain, the virtual object's m or b, the robot's mass or friction, or "
                     "the environment's stiffness (1-DOF units along the arc)")
            self.low_numbers[axis] = gui.add_number(f"{axis} from", lo)
            self.high_numbers[axis] = gui.add_number(f"{axis} to", hi)
            self.count_numbers[axis] = gui.add_number(f"{axis} cells", 32, step=1, min=2,
                                                      max=128)
            app.bind(self.axis_dropdowns[axis], functools.partial(self._on_axis, axis))
        self.log_checkbox = gui.add_checkbox("log spacing", True)
        self.duration_number = gui.add_number("seconds per cell", 2.0, step=0.5,
                                              hint="simulated time of each cell's run [s]")
        self.compute_button = gui.add_button(
            "compute map", hint="the current scheme, gains and scenario on the base joint")
        self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        self.status = gui.add_markdown("Pick the axes and press *compute map*.")
        self.image = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="stability map",
                                   format="png", visible=False)
        self.pick_sliders = {
            "x": gui.add_slider("cell column", min=0, max=31, step=1, initial_value=0,
                                visible=False),
            "y": gui.add_slider("cell row", min=0, max=31, step=1, initial_value=0,
                                visible=False),
        }
        self.cell_text = gui.add_markdown("")
        self.load_button = gui.add_button("load cell into sliders", visible=False)
        app.bind(self.compute_button, self._on_compute)
        for s in self.pick_sliders.values():
            app.bind(s, lambda e: self._redraw(force=True))
        app.bind(self.load_button, self._on_load)
        self._marker_thread = threading.Thread(target=self._marker_loop, name="psmc-map-marker",
                                               daemon=True)
        self._marker_thread.start()

    # ------------------------------------------------------------------ computing
    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _on_axis(self, axis: str, event) -> None:
        lo, hi = DEFAULT_RANGES[self.axis_dropdowns[axis].value]
        self.low_numbers[axis].value, self.high_numbers[axis].value = lo, hi

    def _axes(self, preset):
        log_spaced = bool(self.log_checkbox.value)
        out = []
        for axis in ("x", "y"):
            count = self.count_numbers[axis].value
            if int(count) != count:
                raise ValueError(f"{axis} cells must be a whole number, got {count:g}")
            spec = (f"{self.axis_dropdowns[axis].value}:{self.low_numbers[axis].value!r}:"
                    f"{self.high_numbers[axis].value!r}:{int(count)}")
            out.append(parse_axis(spec, log_spaced, preset))
        if out[0].name == out[1].name:
            raise ValueError(f"both axes are {out[0].name}; choose two different ones")
        return out

    def _on_compute(self, event) -> None:
        if self.busy:
            raise ValueError("a map is being computed; wait for it to finish")
        duration = float(self.duration_number.value)
        if not 0.0 < duration <= 20.0:
            raise ValueError(f"seconds per cell = {duration:g} is out of range; allowed (0, 20]")
        arm = self.sim.to_preset()
        preset = to_1dof_preset(arm)
        x, y = self._axes(preset)
        variant = self.sim.variant
        self.factors = self._factors(arm, preset)
        self.progress.value, self.progress.visible = 0.0, True
        self.status.content = (f"computing {x.count} × {y.count} cells of {variant} "
                               f"({duration:g} s each)…")
        self.compute_button.disabled = True
        self._thread = threading.Thread(target=self._compute, args=(preset, x, y, variant,
                                                                     duration),
                                        name="psmc-map", daemon=True)
        self._thread.start()

    def _factors(self, arm, preset) -> dict[str, float]:
        """Per axis: the arm's joint-1 value = the 1-DOF value × factor (the arc radius)."""
        r = float(preset.plant.get("radius", 1.0)) if arm.plant.get("kind") == "arm" else 1.0
        f = {n: r * r for n in ("K", "B", "L", "M", "m", "b")}
        f.update(H=1.0, J=1.0, F=r)
        return f

    def _get_executor(self):
        if self._executor is None:
            self._executor = LocalExecutor(self.workers)
        return self._executor

    def _compute(self, preset, x, y, variant, duration) -> None:
        def progress(done, total):
            self.progress.value = 100.0 * done / total
            self.status.content = f"computing… {done} / {total} cells"

        try:
            res = compute_map(preset, x, y, [variant], duration, executor=self._get_executor(),
                              progress=progress)
        except Exception as exc:  # noqa: BLE001 - report, keep the app up
            log.error("map failed:\n%s", traceback.format_exc())
            self.status.content = f"**map failed**: {type(exc).__name__}: {exc}"
            self.app.notify("Map failed", f"{type(exc).__name__}: {exc}", color="red")
            return
        finally:
            self.progress.visible = False
            self.compute_button.disabled = False
        with self._lock:
            self.result, self.preset = res, preset
        for axis, ax in (("x", x), ("y", y)):
            s = self.pick_sliders[axis]
            s.max = ax.count - 1
            s.value = min(int(s.value), ax.count - 1)
            s.visible = True
        self.load_button.visible = True
        self.image.visible = True
        counts = res.counts(variant)
        self.status.content = (
            f"{preset.name}, {variant}: {x.count} × {y.count} cells in {res.seconds:.1f} s; "
            + ", ".join(f"{k} {v}" for k, v in counts.items()))
        self._redraw(force=True)

    # ------------------------------------------------------------------ drawing
    def current_point(self):
        """The current gains on the last map's axes (1-DOF units), or None per axis."""
        res = self.result
        if res is None:
            return None
        return tuple(self._current_value(ax.name) for ax in (res.x, res.y))

    def _current_value(self, name: str) -> float | None:
        if name in GAIN_AXES:
            arm_value = float(np.ravel(getattr(self.sim.gains, name))[0])
        elif name in ("m", "b"):
            arm_value = float(np.ravel(getattr(self.sim.virtual_object, name))[0])
        else:  # robot and environment: as at compute time
            return preset_value(self.preset, name)
        return arm_value / self.factors.get(name, 1.0)

    def picked(self) -> tuple[int, int]:
        return int(self.pick_sliders["x"].value), int(self.pick_sliders["y"].value)

    def _redraw(self, force: bool = False) -> None:
        with self._lock:
            res = self.result
            if res is None:
                return
            marker = self.current_point()
            ix, iy = self.picked()
            key = (marker, ix, iy)
            if not force and key == self._drawn_marker:
                return
            self._drawn_marker = key
            variant = res.variants[0]
            ix, iy = min(ix, res.x.count - 1), min(iy, res.y.count - 1)
            title = f"{variant} on {self.preset.name}; star: current gains"
            self.image.image = render_image(res, variant, marker, None, (ix, iy), title=title)
            xv, yv = res.x.values[ix], res.y.values[iy]
            m = res.metrics[variant]
            self.cell_text.content = (
                f"cell ({ix}, {iy}): {res.x.name} = {xv:.4g}, {res.y.name} = {yv:.4g}: "
                f"**{res.labels[variant][iy, ix]}**, RMS error {m['rms_err'][iy, ix]:.2f} N, "
                f"contact lost {100 * m['lost_contact'][iy, ix]:.0f} %")

    def _marker_loop(self) -> None:
        while not self._stop.wait(MARKER_PERIOD):
            try:
                self._redraw()  # draws only when the marker or the pick changed
            except Exception:  # noqa: BLE001 - drawing trouble must not stop the app
                log.debug("map marker:\n%s", traceback.format_exc())

    # ------------------------------------------------------------------ loading a cell
    def _on_load(self, event) -> None:
        self.load_cell(*self.picked())

    def load_cell(self, ix: int, iy: int) -> None:
        """Set the picked cell's two values on the running simulation (joint 1)."""
        res = self.result
        if res is None:
            raise ValueError("compute a map first")
        gains, vo, said = {}, {}, []
        for ax, i in ((res.x, ix), (res.y, iy)):
            if not 0 <= i < ax.count:
                raise ValueError(f"cell {i} is not on the {ax.name} axis (0..{ax.count - 1})")
            value = ax.values[i] * self.factors.get(ax.name, 1.0)
            said.append(self._loaded_text(ax.name, value, ax.values[i]))
            if ax.name in GAIN_AXES:
                lo, hi, _ = GAIN_SLIDERS[ax.name]
                if not lo <= value <= hi:
                    raise ValueError(f"{ax.name} = {value:g} (joint units) is outside the "
                                     f"slider's range [{lo:g}, {hi:g}]; not applied")
                gains[ax.name] = value
            elif ax.name in ("m", "b"):
                vo[ax.name] = value
            else:
                raise ValueError(f"{ax.name} is not a slider: the map shows it, the app does "
                                 "not change it live")
        joint = 0 if self.sim.dof > 1 else None
        if gains:
            self.sim.set_gains(joint=joint, **gains)
        if vo:
            self.sim.set_virtual_object(joint=0, **vo)
        where = "the base joint"
        if joint is not None:  # the sliders show what was loaded: joint 1's values
            where = f"joint 1 ({self.sim.joint_names[0]})"
            option = next((o for o in self.app.joint_dropdown.options if o.startswith("1 ")),
                          None)
            if option is not None:
                self.app.joint_dropdown.value = option
        self.app.sync_panel()
        self.app.notify("Map cell loaded",
                        f"cell ({ix}, {iy}) into {where}: " + "; ".join(said)
                        + (" (the sliders show joint 1; other joints unchanged)"
                           if joint is not None else ""),
                        auto_close=10.0)
        self._redraw(force=True)

    def _loaded_text(self, name: str, value: float, map_value: float) -> str:
        """"K 22 211 N·m/rad (57 860 N/m at the tool's arc)": the value set, in the slider's
        unit, and the map's value, in the map's unit (what the arc radius converted)."""

        joint_unit = JOINT_UNITS.get(name, {"m": "kg·m²", "b": "N·m·s/rad"}.get(name, ""))
        text = f"{name} {_grouped(value)} {joint_unit}"
        if self.factors.get(name, 1.0) != 1.0:
            text += f" ({_grouped(map_value)} {AXES_1DOF[name][1]} at the tool's arc)"
        return text

    def close(self) -> None:
        self._stop.set()
        self.notice.close()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._executor is not None:
            self._executor.close()
            self._executor = None


def _grouped(x: float) -> str:
    """``57860.2`` -> "57 860", ``0.0412`` -> "0.0412": four significant figures at least,
    thousands grouped by a space."""
    if abs(x) >= 1000:
        return f"{x:,.0f}".replace(",", " ")
    return f"{x:.4g}"
