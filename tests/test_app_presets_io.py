"""The web app's Presets tab: a bad import is refused and changes nothing, export then import
restores the state, every export format, a YAML export imported back."""

from __future__ import annotations

import numpy as np
from app_util import joint_values, uuid
from browser_util import wait_until

from app.io.export import export_text, parse_json, parse_yaml
from app.io.presets import load_preset, parse_preset, preset_to_toml

BAD_FILES = {
    "broken.toml": b"[controller\nK = 1.0\n",                         # not TOML
    "unknown.toml": b"[controller]\nKK = 1.0\n",                      # unknown key
    "range.toml": b"[controller]\nK = -1.0\n",                        # out of range
    "zero_f.toml": b"[controller]\nF = 0.0\n",                        # F must be > 0
    "type.toml": b"[virtual_object]\nm = \"heavy\"\n",                # wrong type
    "variant.toml": b"[controller]\nvariant = \"pid\"\n",             # unknown scheme
    "binary.toml": bytes(range(256)),                                  # not text
}


def test_app_bad_import_is_refused_and_changes_nothing(tuner):
    sim, app = tuner.sim, tuner.app
    app.sliders["K"].value = 23400.0  # a non-default state to protect
    tab = tuner.client()
    before = preset_to_toml(sim.to_preset())
    lanes_before = list(sim.lanes)
    for name, content in BAD_FILES.items():
        n = len(tab.notifications())
        tab.upload(uuid(app.import_button), name, content)
        wait_until(lambda: len(tab.notifications()) > n, 20, f"the refusal of {name}")
        title, body = tab.notifications()[-1]
        assert title == "Refused" and name in body and "\n" not in body, (name, title, body)
        assert preset_to_toml(sim.to_preset()) == before, f"{name} changed the state"
        assert sim.lanes == lanes_before, f"{name} rebuilt the lanes"
    assert joint_values(sim.gains.K, sim.dof).max() == 23400.0


def test_app_export_then_import_restores_the_state(tuner):
    """Export (download to the tab) -> change things -> import the file: same state."""
    sim, app = tuner.sim, tuner.app
    app.sliders["K"].value = 45600.0
    app.sliders["F"].value = 12.5
    app.vo_numbers["m"].value = 2.5
    app.hand_numbers["stiffness"].value = 800.0
    app.variant_dropdown.value = "PSMC+AFF"
    assert sim.variant == "psmc+aff"
    tab = tuner.client()
    tab.click(uuid(app.export_button))
    files = wait_until(lambda: tab.downloads(), 20, "the export download")
    (fname, text), = files.items()
    assert fname.endswith(".toml")
    exported = text.decode()
    assert preset_to_toml(parse_preset(exported)) == exported  # normalized already
    assert preset_to_toml(sim.to_preset()) == exported
    app.sliders["K"].value = 1000.0
    app.vo_numbers["m"].value = 7.0
    app.variant_dropdown.value = "SPID"
    assert preset_to_toml(sim.to_preset()) != exported
    n = len(tab.notifications())
    tab.upload(uuid(app.import_button), fname, text)
    wait_until(lambda: len(tab.notifications()) > n, 20, "the import")
    assert tab.notifications()[-1][0] == "Imported", tab.notifications()[-1]
    assert preset_to_toml(sim.to_preset()) == exported
    assert joint_values(sim.gains.K, sim.dof).max() == 45600.0
    assert joint_values(sim.gains.F, sim.dof).max() == 12.5
    assert sim.variant == "psmc+aff" and sim.lanes[0].variant == "psmc+aff"
    assert app.sliders["K"].value == 45600.0  # the panel shows the imported state


def test_app_export_formats_and_the_bumpless_checkbox(tuner):
    """The Export's format choice downloads that format (it loads back to the same state);
    the bumpless-retune checkbox switches every lane's servo and is exported."""
    sim, app = tuner.sim, tuner.app
    app.retune_checkbox.value = True
    assert sim.retune == "bumpless" and sim.lanes[0].lane.servo.retune == "bumpless"
    tab = tuner.client()
    for fmt, suffix, reader in (("yaml", ".yaml", parse_yaml), ("json", ".json", parse_json)):
        app.export_format.value = fmt
        tab.click(uuid(app.export_button))
        files = wait_until(lambda: {k: v for k, v in tab.downloads().items()
                                    if k.endswith(suffix)}, 20, f"the {fmt} download")
        (fname, text), = files.items()
        back = reader(text)
        assert back.retune == "bumpless"
        assert preset_to_toml(back) == preset_to_toml(sim.to_preset())
    app.export_format.value = "c"
    tab.click(uuid(app.export_button))
    files = wait_until(lambda: {k: v for k, v in tab.downloads().items() if k.endswith(".h")},
                       20, "the C download")
    (_, text), = files.items()
    assert b"PSMC2_PRESET_RETUNE PSMC2_RETUNE_BUMPLESS" in text
    app.retune_checkbox.value = False
    assert sim.retune == "paper"


def test_app_imports_a_yaml_export(tuner):
    sim, app = tuner.sim, tuner.app
    text = export_text(load_preset("exp4"), "yaml")
    tab = tuner.client()
    n = len(tab.notifications())
    tab.upload(uuid(app.import_button), "exp4.yaml", text.encode())
    wait_until(lambda: len(tab.notifications()) > n, 20, "the import")
    assert tab.notifications()[-1][0] == "Imported", tab.notifications()[-1]
    assert sim.preset.name == "exp4"
    assert sim.to_preset().gains == load_preset("exp4").gains
    assert np.array_equal(sim.to_preset().virtual_object.m, load_preset("exp4").virtual_object.m)
