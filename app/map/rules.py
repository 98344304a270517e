"""The map's labels and their thresholds, shared by the per-cell path (:mod:`app.map.cells`,
whose docstring explains each rule) and the array metrics (:mod:`app.map.batch_metrics`)."""

from __future__ import annotations

LABELS = ("stable", "bouncing", "oscillating", "diverged")
#: Label thresholds (see :mod:`app.map.cells`).
RULES = {
    "lost_contact": 0.01,
    "osc_N": 1.0,
    "settle_s": 0.3,
    "arm_path_fraction_of_radius": 0.5,
    "arm_roughness_N_per_s": 30.0,
}
T_RMS_FROM = 0.5  #: Exp. I's rms_err is taken after the first switch, t >= 0.5 s
