"""The panel's ranges, units and labels, in one place: what every tab and the guard read.

Slider ranges of the gains and the task-space object, the gains' joint-space units, the speed,
mode and scenario choices, the in-page plots' signals and window, and the label helpers. No
widget here (no viser import): :mod:`app.server.panel` and the tabs lay the widgets out.
"""

from __future__ import annotations

from controllers import GAIN_FIELDS, LABELS

#: Slider ranges (min, max, step). They cover the paper's 1-DOF values (K = 6e4 N/m,
#: B = 1e3, L = 9e4, M = 10, H = 0.4, J = 0.04, F = 20) and Table I (K up to 1e5 N·m/rad,
#: B up to 600, L up to 3e4, M up to 8, F 7..25, H = 0.2, J = 0.04).
GAIN_SLIDERS: dict[str, tuple[float, float, float]] = {
    "K": (0.0, 200000.0, 100.0),
    "B": (0.0, 3000.0, 1.0),
    "L": (0.0, 200000.0, 100.0),
    "M": (0.0, 20.0, 0.1),
    "H": (0.0, 1.0, 0.005),
    "J": (0.0, 0.2, 0.001),
    "F": (0.5, 50.0, 0.5),
}
#: Units per gain in joint-space mode (rotational reading of footnote 1).
JOINT_UNITS = {
    "K": "N·m/rad",
    "B": "N·m·s/rad",
    "L": "N·m/(rad·s)",
    "M": "kg·m²",
    "H": "s",
    "J": "s²",
    "F": "N·m",
}
SPEEDS = {
    "real time (1×)": 1.0,
    "slow motion (0.25×)": 0.25,
    "slow motion (0.1×)": 0.1,
    "0.5×": 0.5,
    "2×": 2.0,
}
MODE_LABELS = {"6-DOF joint space": "joint_space", "task space": "task_space",
               "base joint": "base_joint"}
#: Sliders of the task-space virtual object: (min, max, step, hint).
TASK_SLIDERS = {
    "m_t": (0.5, 200.0, 0.5, "task-space mass [kg], > 0 (all three axes)"),
    "b_t": (0.0, 1000.0, 1.0, "task-space damping [N·s/m], ≥ 0"),
    "m_r": (0.01, 5.0, 0.01, "rotational inertia [kg·m²], > 0 (driven by the torque)"),
    "b_r": (0.0, 20.0, 0.05, "rotational damping [N·m·s/rad], ≥ 0"),
}
#: Scenario choices: the shipped preset that sets the experiment up (run on the arm; a
#: 1-DOF preset on its base joint, see app.io.base_joint), and the scenario fields used
#: when that preset is not shipped.
SCENARIOS: dict[str, tuple[str | None, dict]] = {
    "free (drag the hand)": (None, dict(kind="free", hand_motion="none", f_d=0.0, f_d_switch=())),
    "Exp I: f_d −8 / −3 N against the pole (base joint)": (
        "exp1-pole",
        dict(kind="exp1", hand_motion="none", f_d_switch=(-5.0, -1.9)),
    ),
    "Exp I on the rubber sheet (base joint)": (
        "exp1-rubber",
        dict(kind="exp1", hand_motion="none", f_d_switch=(-5.0, -1.9)),
    ),
    "Exp II: approach the pole, constant f_d (base joint)": (
        "exp2-pole",
        dict(kind="exp2", hand_motion="none", f_d=-3.1, f_d_switch=()),
    ),
    "Exp III: hand back and forth 1 Hz (base joint)": (
        "exp3",
        dict(
            kind="exp3",
            hand_motion="back_and_forth",
            hand_amplitude=0.1,
            hand_frequency=1.0,
            f_d=0.0,
            f_d_switch=(),
        ),
    ),
    "Exp IV: hand draws a circle (6-DOF)": (
        "exp4",
        dict(
            kind="exp4",
            hand_motion="circle",
            hand_amplitude=0.1,
            hand_frequency=1.0 / 2.4,
            hand_normal=(0.0, 0.0, 1.0),
            f_d=0.0,
            f_d_switch=(),
        ),
    ),
}
#: Signals drawn in the in-page plots.
PLOT_SIGNALS = ("tau", "f", "p")
#: Seconds the in-page plots show. Their x axis is time relative to the newest sample,
#: on a fixed range [-PLOT_WINDOW, 0]: viser's uPlot keeps an auto-ranged x axis at the
#: same *relative* bounds across data updates, and after the chart is re-created (the
#: panel resizing as the page loads) those bounds drift, so a "last 5 s" plot could show
#: 30-165 s with the data squeezed into its left edge. A fixed range never drifts.
PLOT_WINDOW = 5.0
LANE_COLORS = ("#1f77b4", "#d62728", "#2ca02c")


def env_defaults(kind: str, tool) -> dict:
    """Where a new wall or pole goes: 4 cm in front of the tool (wall facing the robot) or
    beside it on the −y side, the way the base joint swings (Exp. I–III)."""
    x, y, _ = (float(c) for c in tool)
    if kind == "wall":
        return {"point": [x + 0.04, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0], "stiffness": 2e4}
    return {"center": [x, y - 0.05], "stiffness": 2e4}


def gain_label(name: str) -> str:
    """A gain slider's label: the name and its joint-space unit, "K [N·m/rad]"."""
    return f"{name} [{JOINT_UNITS[name]}]"


def gain_range_text(name: str) -> str:
    """The one statement of a gain's ranges, shown in its hint and in its refusals: the
    panel's (the slider and its box) and the controller's (what a preset file may hold)."""
    lo, hi, _ = GAIN_SLIDERS[name]
    return (f"the panel takes [{lo:g}, {hi:g}]; a preset file may set any value in "
            f"{GAIN_FIELDS[name][0]}")


def label_to_variant(label: str) -> str:
    """ "PSMC2+AFF" -> "psmc2+aff"."""
    for v, lab in LABELS.items():
        if lab == label:
            return v
    raise ValueError(f"unknown scheme {label!r}; schemes are {', '.join(LABELS.values())}")
