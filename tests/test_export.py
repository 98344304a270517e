"""Preset exports (app/io/export.py): TOML, JSON, ros2_control-style YAML, C header."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import yaml

from app import c_reference as cref
from app.cli import main
from app.io.export import FORMATS, export_text, write_export
from app.io.presets import PresetError, list_presets, load_preset, preset_to_toml
from controllers import GAIN_FIELDS
from plants.arm import load_robot


@pytest.mark.parametrize("name", list_presets())
@pytest.mark.parametrize("fmt", ["yaml", "json"])
def test_round_trip_is_the_identity(tmp_path, name, fmt):
    """TOML → YAML → TOML and TOML → JSON → TOML give the same preset and the same text."""
    preset = load_preset(name)
    path = write_export(preset, fmt, tmp_path / f"{name}.{fmt}")
    back = load_preset(path)
    assert back == preset
    assert preset_to_toml(back) == preset_to_toml(preset)


def test_yaml_is_a_ros2_parameter_file(tmp_path):
    preset = load_preset("default")
    data = yaml.safe_load(export_text(preset, "yaml"))
    assert list(data) == ["psmc2_controller"]
    params = data["psmc2_controller"]["ros__parameters"]
    model = load_robot("ur5")[0]
    names = [model.names[i] for i in range(1, model.njoints)]
    assert params["joints"] == names
    assert params["dt"] == 0.001 and params["variant"] == "psmc2+aff"
    for i, j in enumerate(names):
        assert set(params["gains"][j]) == set(GAIN_FIELDS)
        for k in GAIN_FIELDS:
            assert params["gains"][j][k] == float(np.broadcast_to(getattr(preset.gains, k), 6)[i])
        vo = params["virtual_object"][j]
        assert vo["m"] == preset.virtual_object.m[i] and vo["b"] == preset.virtual_object.b[i]
        assert vo["lower"] == model.lowerPositionLimit[i]
        assert vo["upper"] == model.upperPositionLimit[i]
        assert vo["v_max"] == 1.0  # the preset's hand-guiding limit, not the URDF's
    # every parameter is a ROS type: scalar, string, or a non-empty list of one scalar type
    def leaves(d):
        for v in d.values():
            yield from (leaves(v) if isinstance(v, dict) else [v])
    for v in leaves(params):
        assert isinstance(v, (bool, int, float, str)) or (
            isinstance(v, list) and v and len({type(x) for x in v}) == 1)
    # the 1-DOF robot: one joint, no limits written
    one = yaml.safe_load(export_text(load_preset("exp1-pole"), "yaml"))
    p1 = one["psmc2_controller"]["ros__parameters"]
    assert p1["joints"] == ["joint1"] and set(p1["virtual_object"]["joint1"]) == {"m", "b"}


def test_yaml_edits_are_read_back(tmp_path):
    text = export_text(load_preset("default"), "yaml")
    data = yaml.safe_load(text)
    params = data["psmc2_controller"]["ros__parameters"]
    params["gains"]["elbow_joint"]["K"] = 12345.0
    params["virtual_object"]["wrist_3_joint"]["b"] = 0.75
    params["retune"] = "bumpless"
    path = tmp_path / "edited.yaml"
    path.write_text(yaml.safe_dump(data))
    p = load_preset(path)
    assert p.gains.K[2] == 12345.0 and p.gains.K[1] == 100000.0
    assert p.virtual_object.b[5] == 0.75 and p.retune == "bumpless"
    params["gains"]["elbow_joint"]["K"] = -1.0
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(PresetError, match="K"):
        load_preset(path)


@pytest.mark.parametrize("text,match", [
    ("a: [1, 2", "not valid YAML"),
    ("foo: bar\n", "not a psmc-tuner parameter file"),
    ("ns:\n  ros__parameters:\n    psmc_tuner:\n      preset_toml: 'x = ['\n", "not valid TOML"),
])
def test_bad_yaml_is_one_line(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(PresetError, match=match) as info:
        load_preset(path)
    assert "\n" not in str(info.value)


def test_bad_json_is_one_line(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{\"controller\": {\"K\": -3}}")
    with pytest.raises(PresetError, match="K") as info:
        load_preset(path)
    assert "\n" not in str(info.value)
    path.write_text("{")
    with pytest.raises(PresetError, match="not valid JSON"):
        load_preset(path)


@pytest.mark.parametrize("name", list_presets())
def test_c_header_compiles_against_the_reference(tmp_path, name):
    """The exported header compiles (pedantic, no warning) and holds the preset's values."""
    preset = load_preset(name)
    header = write_export(preset, "c", tmp_path / "preset.h")
    lib = cref.load_library(cref.compile_library(tmp_path, include=header))
    n = preset.dof
    assert lib.x_preset_n() == n and lib.x_preset_dt() == preset.dt
    assert lib.x_preset_variant() == cref.VARIANT_CODES[preset.variant]
    assert lib.x_preset_retune() == cref.RETUNE_CODES[preset.retune]
    rows = lib.x_preset_gains()
    for i in range(n):
        for k in GAIN_FIELDS:
            assert getattr(rows[i], k) == float(np.broadcast_to(getattr(preset.gains, k), n)[i])
        vo = lib.x_preset_vo()[i]
        assert vo.m == float(np.broadcast_to(preset.virtual_object.m, n)[i])
        if preset.plant["kind"] == "arm" and preset.virtual_object.limits == "urdf":
            # the UR5's URDF limits (its first n joints move)
            model = load_robot("ur5")[0]
            assert (vo.lower, vo.upper) == (model.lowerPositionLimit[i],
                                            model.upperPositionLimit[i])
        else:
            assert (vo.lower, vo.upper, vo.v_max) == (-np.inf, np.inf, np.inf)
    # a program that uses only the gains: -pedantic, no unused-variable warning
    src = tmp_path / "use.c"
    src.write_text('#include "preset.h"\nint main(void) {\n'
                   '    psmc2_gains g[PSMC2_PRESET_N] = PSMC2_PRESET_GAINS;\n'
                   '    psmc2_joint j[PSMC2_PRESET_N];\n    psmc2_servo s;\n'
                   '    return psmc2_init(&s, j, PSMC2_PRESET_N, PSMC2_PRESET_VARIANT,\n'
                   '                      PSMC2_PRESET_RETUNE, PSMC2_PRESET_DT, g, 0);\n}\n')
    out = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                          f"-I{cref.C_DIR}", f"-I{tmp_path}", str(src), "-o",
                          str(tmp_path / "use"), "-lm"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    assert subprocess.run([str(tmp_path / "use")]).returncode == 0  # psmc2_check: all OK


def test_cli_export_and_its_errors(tmp_path, capsys):
    for fmt in FORMATS:
        out = tmp_path / f"x.{fmt}"
        assert main(["preset", "export", "exp1-pole", str(out), "--format", fmt]) == 0
        assert out.read_text() == export_text(load_preset("exp1-pole"), fmt)
    assert main(["preset", "export", "exp1-pole", str(tmp_path / "y.yaml")]) == 0  # by suffix
    assert (tmp_path / "y.yaml").read_text() == export_text(load_preset("exp1-pole"), "yaml")
    capsys.readouterr()
    assert main(["preset", "export", "exp1-pole", str(tmp_path / "no" / "x.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write" in err
    assert main(["preset", "export", "exp1-pole", str(tmp_path / "x.h"), "--format", "xml"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "valid formats: toml, json, yaml, c" in err
    out = tmp_path / "back.toml"
    assert main(["preset", "convert", str(tmp_path / "x.yaml"), str(out)]) == 0
    assert load_preset(out) == load_preset("exp1-pole")


@pytest.mark.parametrize("suffix,text", [
    (".yaml", "[" * 100000), (".json", "[" * 100000), (".yaml", "a: &a [*a]\n"),
    (".yaml", "ns:\n  ros__parameters:\n    psmc_tuner: {preset_toml: 3}\n"),
    (".json", "[1, 2]"), (".yaml", "- 1\n- 2\n"),
])
def test_hostile_exports_are_one_line(tmp_path, suffix, text):
    path = tmp_path / f"x{suffix}"
    path.write_text(text)
    with pytest.raises(PresetError) as info:
        load_preset(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)
