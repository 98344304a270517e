"""The panel's Controller tab: scheme, compare lanes, mode, the gains' sliders (per joint or all
joints), scale and revert, bumpless retune, the virtual object (joint or task space).

Every widget edits a parameter of the :class:`app.sim.Simulation`, nothing else; callbacks are
bound through :meth:`app.server.panel.PanelMixin.bind` (so the guard wraps them).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from app.server.panel_ranges import (
    GAIN_SLIDERS,
    JOINT_UNITS,
    MODE_LABELS,
    TASK_SLIDERS,
    gain_label,
    gain_range_text,
    label_to_variant,
)
from controllers import GAIN_FIELDS, LABELS, VARIANTS
from plants.robots import robot_notes


class ControllerTab:
    """The Controller tab's widgets and callbacks (built inside the tab, by the panel).

    Widgets: ``variant_dropdown``, ``compare_checkbox``, ``compare_dropdowns``,
    ``mode_dropdown``, ``plant_note``, ``joint_dropdown``, ``mixed_note``, ``sliders`` (by
    gain), ``scale_number``, ``scale_button``, ``revert_button``, ``retune_checkbox``,
    ``vo_folder``, ``vo_numbers`` ("m", "b"), ``task_folder``, ``task_sliders``.
    """

    def __init__(self, app) -> None:
        self.app, self.sim = app, app.sim
        gui = app.server.gui
        labels = tuple(LABELS[v] for v in VARIANTS)
        self.variant_dropdown = gui.add_dropdown(
            "scheme",
            labels,
            initial_value=LABELS[self.sim.variant],
            hint="internal position servo (Sec. V-A)",
        )
        self.compare_checkbox = gui.add_checkbox(
            "compare 3 lanes", False, hint="three arms side by side, same gains, one hand"
        )
        self.compare_dropdowns = []
        for i, v in enumerate(self.sim.compare_variants):
            d = gui.add_dropdown(f"lane {i + 1}", labels, initial_value=LABELS[v], visible=False)
            app.bind(d, self._on_compare_variant)
            self.compare_dropdowns.append(d)
        self.mode_dropdown = gui.add_dropdown(
            "mode",
            tuple(MODE_LABELS),
            hint="6-DOF joint-space admittance (Exp. IV), task space (one virtual object "
            "for the tool pose, IK to the joints) or base joint only, others locked (Exp. I–III)",
        )
        self.plant_note = gui.add_markdown("")
        self.joint_dropdown = gui.add_dropdown(
            "joint",
            ("all joints",),
            initial_value="all joints",
            hint="which joint the sliders edit; with 'all joints' a slider shows the largest "
            "joint's value and moving it scales every joint by the same factor, so per-joint "
            "values (Table I) keep their ratios",
        )
        self.mixed_note = gui.add_markdown("")
        self.sliders = {}
        for name, (lo, hi, step) in GAIN_SLIDERS.items():
            rng, meaning = GAIN_FIELDS[name]
            unit = meaning.split(",")[0]
            hint = (f"{meaning.split(', ', 1)[1]} [{JOINT_UNITS[name]} per joint; {unit} in "
                    f"the 1-DOF reading]; {gain_range_text(name)}")
            s = gui.add_slider(gain_label(name), min=lo, max=hi, step=step, initial_value=lo,
                               hint=hint)
            app.bind(s, functools.partial(self._on_gain, name))
            self.sliders[name] = s
        self.scale_number = gui.add_number(
            "all joints ×", 1.0, step=0.05, hint="multiply K, B, L, M of every joint"
        )
        self.scale_button = gui.add_button("apply scale")
        self.revert_button = gui.add_button(
            "revert to preset", hint="gains and virtual object back to the loaded preset's"
        )
        self.retune_checkbox = gui.add_checkbox(
            "bumpless retune", self.sim.retune == "bumpless",
            hint="on a gain change, shift the servo's integral state so that τ goes on from "
            "what the old gains would have output (controllers/retune.py); off: the paper's "
            "law, τ jumps by about ΔK·∇a/T + ΔL·a")
        app.bind(self.retune_checkbox, lambda e: self.sim.set_retune(
            "bumpless" if self.retune_checkbox.value is True else "paper"))
        self.vo_folder = gui.add_folder("Virtual object (6)")  # joint-space modes only
        with self.vo_folder:
            self.vo_numbers = {
                "m": gui.add_number("m", 1.0, step=0.01, hint="virtual mass [kg or kg·m²], > 0"),
                "b": gui.add_number(
                    "b", 1.0, step=0.01, hint="virtual damping [N·s/m or N·m·s/rad], ≥ 0"
                ),
            }
        self.task_folder = gui.add_folder("Task-space object (6)/(40)", visible=False)
        with self.task_folder:
            self.task_sliders = {}
            for key, (lo, hi, step, hint) in TASK_SLIDERS.items():
                h = gui.add_slider(key, min=lo, max=hi, step=step, initial_value=lo, hint=hint,
                                   visible=False)
                app.bind(h, functools.partial(self._on_task_object, key))
                self.task_sliders[key] = h
        app.bind(self.variant_dropdown, self._on_variant)
        app.bind(self.compare_checkbox, self._on_compare)
        app.bind(self.mode_dropdown, self._on_mode)
        app.bind(self.joint_dropdown, lambda e: app.sync_panel())
        app.bind(self.scale_button, self._on_scale)
        app.bind(self.revert_button, self._on_revert)
        for key, h in self.vo_numbers.items():
            app.bind(h, functools.partial(self._on_virtual_object, key))

    def selected_joint(self) -> int | None:
        """Index of the joint the sliders edit, or None for all joints."""
        v = self.joint_dropdown.value
        if v == "all joints":
            return None
        return int(v.split(" ")[0]) - 1

    def sync(self) -> None:
        """Show the simulation's controller values (called by ``sync_panel``, callbacks off)."""
        app, sim = self.app, self.sim
        names = sim.joint_names
        joint_opts = (
            ("all joints",) + tuple(f"{i + 1} {n}" for i, n in enumerate(names))
            if sim.dof > 1
            else (f"1 {names[0]}",)
        )
        if tuple(self.joint_dropdown.options) != joint_opts:
            self.joint_dropdown.options = joint_opts
            self.joint_dropdown.value = joint_opts[0]
            plot_opts = tuple(str(i + 1) for i in range(sim.dof))
            app.plot_joint.options = plot_opts
            app.plot_joint.value = plot_opts[0]
        j = self.selected_joint()
        if j is None:  # all joints: the largest value; moving a slider scales them all
            view = sim.all_joints_view()
            values = {n: v for n, (v, _) in view.items()}
            mixed = [n for n, (_, m) in view.items() if m]
            self.mixed_note.content = (
                f"<small>per-joint values differ for {', '.join(mixed)}: the sliders "
                "show the largest, moving one scales every joint</small>"
                if mixed
                else ""
            )
        else:
            values = sim.joint_gains(j)
            vo = sim.virtual_object
            values["m"] = float(np.ravel(vo.m)[min(j, np.size(vo.m) - 1)])
            values["b"] = float(np.ravel(vo.b)[min(j, np.size(vo.b) - 1)])
            self.mixed_note.content = ""
        for name, s in self.sliders.items():
            lo, hi = s.min, s.max
            s.value = float(min(max(values[name], lo), hi))
        self.vo_numbers["m"].value = values["m"]
        self.vo_numbers["b"].value = values["b"]
        self.variant_dropdown.value = LABELS[sim.variant]
        self.compare_checkbox.value = sim.compare
        self.retune_checkbox.value = sim.retune == "bumpless"
        for d, v in zip(self.compare_dropdowns, sim.compare_variants):
            d.value = LABELS[v]
            d.visible = sim.compare
        self.variant_dropdown.disabled = sim.compare
        mode_label = {v: k for k, v in MODE_LABELS.items()}[sim.mode]
        self.mode_dropdown.value = mode_label
        task = sim.mode == "task_space"
        task_vo = sim.virtual_object
        for key, h in self.task_sliders.items():
            lo, hi = h.min, h.max
            h.value = float(min(max(np.ravel(getattr(task_vo, key))[0], lo), hi))
            h.visible = task
        for h in self.vo_numbers.values():
            h.visible = not task
        self.task_folder.visible, self.vo_folder.visible = task, not task
        self.plant_note.content = self._plant_text()

    def _plant_text(self) -> str:
        plant = self.sim.preset.plant
        gravity = plant.get("gravity", "compensated")
        note = {
            "compensated": "gravity compensated outside the bound F (|τ| ≤ F holds)",
            "zero": "no gravity",
            "uncompensated": "gravity acts on the servo",
        }
        robot, notes = robot_notes(plant.get("robot", "ur5"))
        return (
            f"<small>{robot} · preset *{self.sim.preset.name}* · "
            f"{note.get(gravity, gravity)}</small>"
            + "".join(f"<br><small>· {n}</small>" for n in notes)
        )

    def _gain_refusal(self, name: str, value) -> str:
        """The one refusal text of a gain value: what, that the value in force stays, and
        :func:`gain_range_text` (as the hint says)."""
        joint = self.selected_joint()
        now = (self.sim.all_joints_view()[name][0] if joint is None
               else self.sim.joint_gains(joint)[name])
        shown = f"{value:g}" if isinstance(value, (int, float)) else repr(value)[:40]
        return (f"{name} = {shown} {JOINT_UNITS[name]} not applied ({name} stays {now:g}): "
                f"{gain_range_text(name)}")

    def refusal_text(self, handle, value) -> str | None:
        """This tab's wording of a refusal by the guard (app/server/guard.py), or None for
        the guard's own: a gain slider's refusal says what its hint says."""
        for name, slider in self.sliders.items():
            if slider is handle:
                return self._gain_refusal(name, value)
        return None

    def _on_gain(self, name: str, event) -> None:
        value = float(event.target.value)
        lo, hi, _ = GAIN_SLIDERS[name]
        joint = self.selected_joint()
        if not (math.isfinite(value) and lo <= value <= hi):  # refuse, never clamp silently
            raise ValueError(self._gain_refusal(name, value))
        if joint is None:  # keep the per-joint ratios (Table I): scale, do not flatten
            self.sim.rescale_gains(**{name: value})
            self.app.sync_panel()
        else:
            self.sim.set_gains(joint=joint, **{name: value})

    def _on_scale(self, event) -> None:
        factor = float(self.scale_number.value)
        for name in ("K", "B", "L", "M"):  # the scaled gains must stay on their sliders
            hi = GAIN_SLIDERS[name][1]
            top = float(np.max(getattr(self.sim.gains, name))) * factor
            if not top <= hi:
                raise ValueError(f"×{factor:g} makes {name} = {top:g}, beyond the panel's "
                                 f"{hi:g}; not applied")
        self.sim.scale_gains(factor)
        self.app.sync_panel()

    def _on_revert(self, event) -> None:
        self.sim.revert_to_preset()
        self.app.sync_panel()
        self.app.notify("Reverted", f"gains and virtual object of preset {self.sim.preset.name!r}",
                    client=getattr(event, "client", None), auto_close=3.0)

    def _on_virtual_object(self, key: str, event) -> None:
        value = float(event.target.value)
        j = self.selected_joint()
        vo = self.sim.virtual_object
        current = np.asarray(getattr(vo, key), float)
        if j is None:  # all joints: scaled, per-joint ratios kept
            self.sim.rescale_virtual_object(**{key: value})
            self.app.sync_panel()
            return
        if current.ndim == 0:
            new = np.full(self.sim.dof, float(current))
        else:
            new = current.copy()
        new[j] = value
        self.sim.set_virtual_object(**{key: new})

    def _on_task_object(self, key: str, event) -> None:
        value = float(event.target.value)
        lo, hi, _, _ = TASK_SLIDERS[key]
        if not lo <= value <= hi:
            raise ValueError(f"{key} = {value:g} is outside the panel's range [{lo:g}, {hi:g}]; "
                             "not applied (a preset file may set other values)")
        self.sim.set_task_object(**{key: value})

    def _on_variant(self, event) -> None:
        self.sim.set_variant(label_to_variant(self.variant_dropdown.value))

    def _on_compare(self, event) -> None:
        self.app.notify("Rebuilding", "loading the lanes…", auto_close=2.0)
        self.sim.set_compare(self.compare_checkbox.value)
        self.app.sync_panel()

    def _on_compare_variant(self, event) -> None:
        variants = tuple(label_to_variant(d.value) for d in self.compare_dropdowns)
        self.sim.set_compare(self.sim.compare, variants)
        self.app.sync_panel()

    def _on_mode(self, event) -> None:
        label = self.mode_dropdown.value
        before = (self.sim.mode, self.sim.preset.name)
        self.app.notify("Rebuilding", "switching mode…", auto_close=2.0)
        self.sim.set_mode(MODE_LABELS[label])
        self.app.sync_panel()
        if (self.sim.mode, self.sim.preset.name) != before:
            loaded = (f"; its setup is preset {self.sim.preset.name!r}"
                      if self.sim.preset.name != before[1] else "")
            self.app.notify("Mode switched", f"{label}: every lane restarted from rest at home, "
                        f"t = 0{loaded}", auto_close=8.0)
