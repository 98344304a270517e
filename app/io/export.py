"""Preset exports for a real controller: TOML, JSON, a ros2_control-style YAML parameter file
and a C header for the reference ``controllers/c/psmc2.h``; and reading JSON and YAML back.

* ``toml``: :func:`app.io.presets.preset_to_toml`, the tool's own format.
* ``json``: the same data (:meth:`Preset.to_dict`) as JSON (an infinite value, e.g. a
  half-space environment's surface, is written ``Infinity`` / ``-Infinity`` as Python's
  and JavaScript's literals; strict JSON has no infinity).
* ``yaml``: one controller namespace ``psmc2_controller`` with ``ros__parameters``:
  ``joints``, ``dt``, ``variant``, ``retune``, ``gains.<joint>.{K B L M H J F}``,
  ``virtual_object.<joint>.{m b}`` and the virtual object's limits in force
  (``lower upper`` [rad], ``v_max`` [rad/s]; written only where finite), ready for
  ``--params-file``. ``psmc_tuner.preset_toml`` holds the whole preset as one string (a
  ROS parameter cannot be an empty list or a table of mixed types), so the file loads back:
  its ``dt``, ``variant``, ``retune``, gains and ``m``, ``b`` are read over that preset (edit
  them there); the limits are written for the robot's controller and not read back (the tool
  takes them from the URDF).
* ``c``: a header with the struct initializers ``PSMC2_PRESET_GAINS`` (``psmc2_gains[n]``)
  and ``PSMC2_PRESET_VO`` (``psmc2_vo_params[n]``) and ``PSMC2_PRESET_{N,DT,VARIANT,RETUNE}``
  (macros, so a file that uses only some of them compiles without an unused-variable
  warning); it includes ``psmc2.h``.
  Numbers are written with Python's ``repr`` (the shortest decimal that reads back to the
  same double), so the C gets the preset's values to the bit.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from app.io.preset_build import build_plant
from app.io.preset_fields import MAX_PRESET_BYTES, PresetError
from app.io.preset_schema import Preset, parse_preset, preset_from_dict, preset_to_toml
from controllers import GAIN_FIELDS, VARIANTS

FORMATS = ("toml", "json", "yaml", "c")
#: File suffix of each format.
SUFFIXES = {"toml": ".toml", "json": ".json", "yaml": ".yaml", "c": ".h"}
NAMESPACE = "psmc2_controller"
C_VARIANTS = ("PSMC2_PSMC2_AFF", "PSMC2_PSMC2", "PSMC2_PSMC_AFF", "PSMC2_PSMC",
              "PSMC2_SPID_AFF", "PSMC2_SPID")


# --------------------------------------------------------------------------------------
# What a controller needs: joints, per-joint gains, the virtual object and its limits
# --------------------------------------------------------------------------------------
def joint_table(preset: Preset) -> dict[str, Any]:
    """Joint names and, per joint, the gains, ``m``, ``b`` and the limits the lanes use.

    The limits are those of :func:`app.run.arm_lanes.limit_virtual_object` (URDF position
    limits, and ``v_max`` or the URDF's velocity limits) for an arm with ``limits = "urdf"``,
    else none (±inf).
    """
    n = preset.dof
    lower = np.full(n, -np.inf)
    upper = np.full(n, np.inf)
    vmax = np.full(n, np.inf)
    if preset.plant.get("kind") == "arm":
        arm = build_plant(preset)
        act = np.asarray(arm.active)
        names = [str(arm.model.names[int(j) + 1]) for j in act]
        if preset.virtual_object.limits == "urdf":
            lower, upper = np.asarray(arm.lower, float)[act], np.asarray(arm.upper, float)[act]
            if preset.virtual_object.v_max is None:
                v = np.asarray(arm.model.velocityLimit, float)[act]
                vmax = np.where(np.isfinite(v) & (v > 0.0), v, np.inf)
            else:
                vmax = np.broadcast_to(np.asarray(preset.virtual_object.v_max, float), (n,))
    else:
        names = [f"joint{i + 1}" for i in range(n)]

    def col(v):
        return [float(x) for x in np.broadcast_to(np.asarray(v, float), (n,))]

    gains = {k: col(v) for k, v in preset.gains.as_dict().items()}
    return {"joints": names, "gains": gains, "m": col(preset.virtual_object.m),
            "b": col(preset.virtual_object.b), "lower": col(lower), "upper": col(upper),
            "v_max": col(vmax)}


# --------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------
def to_json(preset: Preset) -> str:
    """The preset as JSON (:meth:`Preset.to_dict`)."""
    return json.dumps(_plain(preset.to_dict()), indent=2) + "\n"  # ±inf: ±Infinity


def _plain(d):
    if isinstance(d, dict):
        return {k: _plain(v) for k, v in d.items() if v is not None}
    if isinstance(d, (list, tuple)):
        return [_plain(x) for x in d]
    return d


def to_yaml(preset: Preset) -> str:
    """The ros2_control-style parameter file (module docstring)."""
    table = joint_table(preset)
    gains = {j: {k: table["gains"][k][i] for k in GAIN_FIELDS}
             for i, j in enumerate(table["joints"])}
    vo = {}
    for i, j in enumerate(table["joints"]):
        row = {"m": table["m"][i], "b": table["b"][i]}
        for key in ("lower", "upper", "v_max"):
            if math.isfinite(table[key][i]):
                row[key] = table[key][i]
        vo[j] = row
    params = {
        "joints": table["joints"],
        "dt": preset.dt,
        "variant": preset.variant,
        "retune": preset.retune,
        "gains": gains,
        "virtual_object": vo,
        "psmc_tuner": {"preset_toml": preset_to_toml(preset)},
    }
    head = (f"# psmc-tuner preset {preset.name!r}: PSMC2 servo (36) + admittance (40) "
            f"parameters, {len(table['joints'])} joint(s)\n"
            "# ros2 run <pkg> <node> --ros-args --params-file THIS_FILE; "
            "psmc-tuner preset convert reads it back\n")
    return head + yaml.dump({NAMESPACE: {"ros__parameters": params}}, Dumper=_Dumper,
                            sort_keys=False, allow_unicode=True, width=100)


class _Dumper(yaml.SafeDumper):
    """safe_dump, with multi-line strings as literal blocks (the embedded TOML)."""


def _text_block(dumper, value):
    style = "|" if "\n" in value else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


_Dumper.add_representer(str, _text_block)


def _c_number(x: float) -> str:
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    text = repr(float(x))
    return text if ("." in text or "e" in text) else text + ".0"


def to_c(preset: Preset) -> str:
    """A header of struct initializers for ``controllers/c/psmc2.h`` (module docstring)."""
    table = joint_table(preset)
    n = len(table["joints"])
    guard = "PSMC2_PRESET_" + re.sub(r"[^A-Za-z0-9]", "_", preset.name).upper() + "_H"
    lines = [
        f"/* psmc-tuner preset {_c_comment(preset.name)}: gains of the PSMC2 servo (36) and the",
        " * admittance (40) for controllers/c/psmc2.h. One row per joint:",
        " *   " + ", ".join(table["joints"]) + " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        '#include "psmc2.h"',
        "",
        f"#define PSMC2_PRESET_N {n}",
        f"#define PSMC2_PRESET_DT {_c_number(preset.dt)}",
        f"#define PSMC2_PRESET_VARIANT {C_VARIANTS[VARIANTS.index(preset.variant)]}",
        "#define PSMC2_PRESET_RETUNE "
        + ("PSMC2_RETUNE_BUMPLESS" if preset.retune == "bumpless" else "PSMC2_RETUNE_PAPER"),
        "",
        "/* psmc2_gains gains[PSMC2_PRESET_N] = PSMC2_PRESET_GAINS;  (K, B, L, M, H, J, F) */",
        "#define PSMC2_PRESET_GAINS { \\",
    ]
    for i, j in enumerate(table["joints"]):
        vals = ", ".join(_c_number(table["gains"][k][i]) for k in GAIN_FIELDS)
        lines.append(f"    {{{vals}}}, /* {j} */ \\")
    lines += ["}", "", "/* psmc2_vo_params vo[PSMC2_PRESET_N] = PSMC2_PRESET_VO;  "
              "(m, b, lower, upper, v_max) */", "#define PSMC2_PRESET_VO { \\"]
    for i, j in enumerate(table["joints"]):
        vals = ", ".join(_c_number(table[k][i]) for k in ("m", "b", "lower", "upper", "v_max"))
        lines.append(f"    {{{vals}}}, /* {j} */ \\")
    lines += ["}", "", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def _c_comment(text: str) -> str:
    return text.replace("*/", "* /")


def export_text(preset: Preset, fmt: str) -> str:
    """The preset in ``fmt`` (one of :data:`FORMATS`)."""
    if fmt not in FORMATS:
        raise PresetError(f"unknown format {fmt!r}; valid formats: {', '.join(FORMATS)}")
    return {"toml": preset_to_toml, "json": to_json, "yaml": to_yaml, "c": to_c}[fmt](preset)


def export_format(fmt: str | None, path: str | Path) -> str:
    """``fmt``, checked, or (None) the format ``path``'s suffix names (else TOML)."""
    if fmt is None:
        suffix = Path(path).suffix.lower()
        by_suffix = {".yml": "yaml", **{v: k for k, v in SUFFIXES.items()}}
        return by_suffix.get(suffix, "toml")
    if fmt not in FORMATS:
        raise PresetError(f"unknown format {fmt!r}; valid formats: {', '.join(FORMATS)}")
    return fmt


def write_export(preset: Preset, fmt: str, path: str | Path) -> Path:
    """Write the export; :class:`PresetError` (one line) when the path cannot be written."""
    text = export_text(preset, fmt)
    path = Path(path)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise PresetError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path


# --------------------------------------------------------------------------------------
# Readers
# --------------------------------------------------------------------------------------
def parse_json(text: str | bytes, source: str = "<json>") -> Preset:
    """A preset from JSON (what :func:`to_json` writes)."""
    text = _text(text, source)
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise PresetError(f"{source}: not valid JSON: {exc or 'nested too deeply'}") from None
    return preset_from_dict(data, source)


def parse_yaml(text: str | bytes, source: str = "<yaml>") -> Preset:
    """A preset from the YAML parameter file (what :func:`to_yaml` writes)."""
    text = _text(text, source)
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError) as exc:
        detail = " ".join(str(exc).split()) or "nested too deeply"
        raise PresetError(f"{source}: not valid YAML: {detail}") from None
    params = None
    if isinstance(data, dict):
        for ns in data.values():
            if isinstance(ns, dict) and isinstance(ns.get("ros__parameters"), dict):
                params = ns["ros__parameters"]
                break
    embedded = params.get("psmc_tuner") if params is not None else None
    if not isinstance(embedded, dict) or not isinstance(embedded.get("preset_toml"), str):
        raise PresetError(f"{source}: not a psmc-tuner parameter file (no <namespace>: "
                          "ros__parameters: psmc_tuner: preset_toml)")
    base = parse_preset(embedded["preset_toml"], source=f"{source}: psmc_tuner.preset_toml")
    out = base.to_dict()
    for key in ("dt",):
        if key in params:
            out[key] = params[key]
    for key in ("variant", "retune"):
        if key in params:
            out["controller"][key] = params[key]
    joints = params.get("joints")
    if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
        raise PresetError(f"{source}: joints must be a list of joint names")
    for table, keys, target in (("gains", GAIN_FIELDS, out["controller"]),
                                ("virtual_object", ("m", "b"), out["virtual_object"])):
        rows = params.get(table, {})
        if not isinstance(rows, dict):
            raise PresetError(f"{source}: {table} must be a table of joints")
        for key in keys:
            values = []
            for j in joints:
                row = rows.get(j)
                if not isinstance(row, dict) or key not in row:
                    raise PresetError(f"{source}: {table}.{j}.{key} is missing")
                values.append(row[key])
            if np.ndim(target.get(key)) == 0 and all(v == values[0] for v in values):
                target[key] = values[0]
            else:
                target[key] = values
    return preset_from_dict(out, source)


def _text(text: str | bytes, source: str) -> str:
    if isinstance(text, bytes):
        if len(text) > MAX_PRESET_BYTES:
            raise PresetError(f"{source}: file is larger than {MAX_PRESET_BYTES // 1024} KiB")
        try:
            return text.decode("utf-8")
        except UnicodeDecodeError:
            raise PresetError(f"{source}: not a UTF-8 text file") from None
    return text


#: Readers by file suffix (``load_preset`` dispatches on it; anything else is TOML).
READERS = {".json": parse_json, ".yaml": parse_yaml, ".yml": parse_yaml}
