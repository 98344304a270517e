"""The web app's *Logs* tab: load a robot log, replay it through the running preset, see
the log and the replay overlaid, and *fit plant*.

A log (CSV, MCAP, this tool's .rrd; :mod:`app.logs`) is read and checked against the
simulation's current preset (joint count, units) when it is uploaded; a bad log is refused
with the reader's one-line message and the simulation is not touched. *replay* runs the
open-loop replay (:mod:`app.logs.replay`) and draws position per joint, log against
simulation. *fit plant* fits the plant's parameters (:mod:`app.logs.fit`: on an arm rotor
inertia, Coulomb and viscous friction per joint; on the base joint mass, Coulomb and
viscous) and shows the estimates with ± 2σ; *apply fitted plant* then loads the preset
with the fitted plant into the simulation (export it from the *Presets* tab). Replay and
fit run in a worker thread; the simulation keeps running meanwhile.
"""

from __future__ import annotations

import logging
import tempfile
import threading
import traceback
from pathlib import Path

import numpy as np

from app.logs import read_log
from app.logs.fit import PARAMS_1DOF, PARAMS_ARM, fit, fitted_plant, prepare
from app.logs.log import check_against
from app.logs.replay import replay

log = logging.getLogger(__name__)

SUFFIXES = (".csv", ".mcap", ".rrd")


class LogsTab:
    """Widgets of the Logs tab. Handles kept for tests: ``upload_button``, ``status``,
    ``replay_button``, ``fit_button``, ``apply_button``, ``image``, ``result_text``;
    ``log`` (the loaded :class:`app.logs.Log`), ``replay_result``, ``fit_result``, ``busy``."""

    def __init__(self, app) -> None:
        self.app, self.sim = app, app.sim
        self.log = None
        self.replay_result = None
        self.fit_result = None
        self.fitted_preset = None
        self._thread: threading.Thread | None = None
        gui = app.server.gui
        self.upload_button = gui.add_upload_button(
            "load log (CSV, MCAP, .rrd)", mime_type=".csv,.mcap,.rrd,text/csv,*/*",
            hint="a robot log: t, q1..qn, v, tau, f, f_d (CSV), a ROS 2 bag, or an .rrd "
                 "this tool wrote")
        self.status = gui.add_markdown("No log loaded.")
        self.replay_button = gui.add_button("replay", disabled=True,
                                            hint="the log's τ through the current plant")
        self.fit_button = gui.add_button("fit plant", disabled=True,
                                         hint="fit mass / rotor inertia and friction to the log")
        self.apply_button = gui.add_button("apply fitted plant", disabled=True,
                                           hint="load the preset with the fitted plant")
        self.image = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="log vs sim",
                                   format="png", visible=False)
        self.result_text = gui.add_markdown("")
        app.bind(self.upload_button, self._on_upload)
        app.bind(self.replay_button, lambda e: self.start("replay"))
        app.bind(self.fit_button, lambda e: self.start("fit"))
        app.bind(self.apply_button, self._on_apply)

    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ----------------------------------------------------------------- loading
    def _on_upload(self, event) -> None:
        upload = self.upload_button.value
        self.load_bytes(upload.name or "upload", upload.content)

    def load_bytes(self, name: str, content: bytes) -> None:
        """Read and check an uploaded log; raises ValueError (a notification) if it is bad."""
        suffix = Path(name).suffix.lower()
        if suffix not in SUFFIXES:
            raise ValueError(f"{name}: a log must be .csv, .mcap or .rrd")
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / Path(name).name
            path.write_bytes(content)
            lg = read_log(path)
        preset = self.sim.to_preset()
        dof = preset.dof
        unit = "rad" if preset.plant.get("kind") == "arm" else "m"
        check_against(lg, dof, unit, f"the running plant ({dof} joint(s))")
        if lg.tau is None:
            raise ValueError(f"{name}: the log has no τ (tau1..taun / effort) to replay")
        self.log, self.replay_result, self.fit_result, self.fitted_preset = lg, None, None, None
        self.status.content = "**log**: " + lg.summary().split("\n")[0].replace("_", "\\_")
        self.replay_button.disabled = self.fit_button.disabled = False
        self.apply_button.disabled = True
        self.image.visible = False
        self.result_text.content = ""

    # ------------------------------------------------------------ replay / fit
    def start(self, what: str) -> None:
        if self.log is None:
            raise ValueError("load a log first")
        if self.busy:
            raise ValueError("a replay or fit is still running")
        preset = self.sim.to_preset()
        self.status.content = f"**{what}** running…"
        self._thread = threading.Thread(target=self._work, args=(what, self.log, preset),
                                        name=f"logs-{what}", daemon=True)
        self._thread.start()

    def _work(self, what: str, lg, preset) -> None:
        try:
            if what == "replay":
                self.replay_result = res = replay(lg, preset, "open")
                self.image.image = _render(res)
                self.image.visible = True
                rms = ", ".join(f"{lg.joint_names[j]} {v:.3g}" for j, v in
                                enumerate(res.rms["p"]))
                self.result_text.content = f"RMS(sim − log) of p: {rms}"
            else:
                arm = preset.plant.get("kind") == "arm"
                prob = prepare(lg, preset)
                self.fit_result = r = fit(prob, list(PARAMS_ARM if arm else PARAMS_1DOF))
                self.fitted_preset = preset.replace(plant=fitted_plant(prob, r))
                self.result_text.content = "```\n" + r.table() + "\n```"
                self.apply_button.disabled = False
            self.status.content = f"**{what}** done: " + lg.source.replace("_", "\\_")
        except ValueError as exc:
            self.status.content = f"**{what}** refused: {exc}"
            self.app.notify("Refused", str(exc), color="yellow")
        except Exception as exc:  # noqa: BLE001 - a worker must not die silently
            log.error("logs tab %s failed:\n%s", what, traceback.format_exc())
            self.status.content = f"**{what}** failed: {type(exc).__name__}: {exc}"
            self.app.notify("Error", f"{type(exc).__name__}: {exc}", color="red")

    def _on_apply(self, event) -> None:
        if self.fitted_preset is None:
            raise ValueError("fit the plant first")
        self.sim.apply_preset(self.fitted_preset)
        self.app.sync_panel()
        self.app.notify("Applied", "the fitted plant is running (export it from Presets)",
                        client=getattr(event, "client", None), auto_close=4.0)


def _render(res, width_px: int = 420) -> np.ndarray:
    """Position per joint, log against replay, as an RGB array (matplotlib's object API)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dof = res.sim_q.shape[1]
    fig = Figure(figsize=(width_px / 80, 0.9 + 0.9 * dof), dpi=80)
    canvas = FigureCanvasAgg(fig)
    t = res.t - res.t[0]
    for j in range(dof):
        ax = fig.add_subplot(dof, 1, j + 1)
        ax.plot(t, res.log.q[:, j], "k", lw=1.0, label="log")
        ax.plot(t, res.sim_q[:, j], "tab:blue", lw=0.8, ls="--", label="sim")
        ax.set_ylabel(res.log.joint_names[j][:10], fontsize=7)
        ax.tick_params(labelsize=6)
        if j == 0:
            ax.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
