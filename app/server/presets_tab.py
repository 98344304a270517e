"""The panel's Presets tab: load a shipped preset, export the current state (TOML, JSON, YAML,
C header), import a preset file."""

from __future__ import annotations

from app.io.export import FORMATS, READERS, SUFFIXES, export_format, export_text
from app.io.presets import list_presets, load_shipped_preset, parse_preset
from plants.robots import only_robot_files


class PresetsTab:
    """The Presets tab's widgets and callbacks (built inside the tab, by the panel).

    Widgets: ``preset_dropdown``, ``load_button``, ``export_format``, ``export_button``,
    ``import_button``. The last export's text is ``app.last_export``.
    """

    def __init__(self, app) -> None:
        self.app, self.sim = app, app.sim
        gui = app.server.gui
        names = tuple(list_presets()) or ("(none shipped)",)
        loaded = self.sim.preset.name
        self.preset_dropdown = gui.add_dropdown(
            "preset", names, initial_value=loaded if loaded in names else names[0]
        )
        self.load_button = gui.add_button("load preset")
        self.export_format = gui.add_dropdown(
            "export format", FORMATS, initial_value="toml",
            hint="toml: this tool's preset; json: the same data; yaml: a ros2_control-style "
            "parameter file (--params-file); c: a header for controllers/c/psmc2.h")
        self.export_button = gui.add_button("export")
        self.import_button = gui.add_upload_button(
            "import (TOML, YAML, JSON)", mime_type=".toml,.yaml,.yml,.json,text/plain,*/*"
        )
        app.bind(self.load_button, self._on_load_preset)
        app.bind(self.export_button, self._on_export)
        app.bind(self.import_button, self._on_import)

    def sync(self) -> None:
        """Show the loaded preset (called by ``sync_panel``)."""
        sim = self.sim
        if sim.preset.name in self.preset_dropdown.options:
            self.preset_dropdown.value = sim.preset.name

    def _on_load_preset(self, event) -> None:
        name = self.preset_dropdown.value  # a shipped preset's name, never a path
        self.app.notify("Loading", f"preset {name}…", auto_close=2.0)
        self.sim.apply_preset(load_shipped_preset(name))
        self.app.sync_panel()

    def _on_export(self, event) -> None:
        fmt = export_format(str(self.export_format.value), "")  # refuses an unknown format
        preset = self.sim.to_preset()
        text = export_text(preset, fmt)
        name = f"{preset.name or 'preset'}{SUFFIXES[fmt]}".replace(" ", "_")
        self.app.last_export = text
        client = getattr(event, "client", None)
        target = client if client is not None else self.app.server
        target.send_file_download(name, text.encode("utf-8"), save_immediately=True)

    def _on_import(self, event) -> None:
        upload = self.import_button.value
        name = str(upload.name or "<upload>")
        reader = READERS.get(name[name.rfind("."):].lower() if "." in name else "", parse_preset)
        running = (self.sim.robot, self.sim.preset.plant.get("robot"))  # the operator's robots
        with only_robot_files(running):  # a client's preset opens no other file
            preset = reader(upload.content, source=name)  # raises first
            self.sim.apply_preset(preset)
        self.app.sync_panel()
        self.app.notify(
            "Imported",
            f"preset {preset.name!r} from {upload.name}",
            client=getattr(event, "client", None),
            auto_close=4.0,
        )
