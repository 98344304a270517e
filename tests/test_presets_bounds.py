"""The preset loader's bounds (issue 18, part 3): nesting depth, array length, magnitude,
dt's range, per-key ranges and q0 within the joint limits, shared by ``preset check``,
``--preset``, the app's upload (:func:`parse_preset`) and the fuzz tests; and
``load_shipped_preset``, the only loader a client reaches, takes names, not paths."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.io.presets import (
    DT_RANGE,
    MAX_ARRAY,
    MAX_MAGNITUDE,
    MAX_NESTING,
    PRESET_BOUNDS,
    PRESET_DIR,
    PresetError,
    list_presets,
    load_preset,
    load_shipped_preset,
    parse_preset,
    preset_to_toml,
)
from plants.arm import load_robot

ROOT = Path(__file__).resolve().parents[1]
HEAD = '[controller]\nvariant = "psmc2+aff"\n'
ARM = HEAD + '[plant]\nkind = "arm"\nrobot = "ur5"\n'


def _nested(depth: int) -> str:
    return HEAD + "x = " + "[" * depth + "1" + "]" * depth + "\n"


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(depth=st.integers(min_value=1, max_value=20000))
def test_nesting_depth_is_bounded_before_parsing(depth):
    """Up to MAX_NESTING levels the depth check lets the file through (to the unknown-key
    check); deeper, one line about the nesting, however deep (no RecursionError)."""
    with pytest.raises(PresetError) as err:
        parse_preset(_nested(depth))
    if depth <= MAX_NESTING:  # the [controller] header's brackets are closed before
        assert "nested" not in str(err.value)
    else:
        assert "nested deeper" in str(err.value)
    assert "\n" not in str(err.value)


def test_brackets_in_strings_and_comments_do_not_count():
    text = 'name = "' + "[" * 50 + '"\n# ' + "{" * 50 + "\ndescription = '''" + \
        "[" * 50 + "'''\n" + HEAD
    assert parse_preset(text).name == "[" * 50


@settings(max_examples=30, deadline=None)
@given(n=st.integers(min_value=0, max_value=200))
def test_array_length_is_bounded(n):
    """Any array longer than MAX_ARRAY is refused by its length, whatever it holds."""
    text = HEAD + "[scenario]\nf_d_switch = [" + ", ".join(["-1.0"] * n) + "]\n"
    if n <= MAX_ARRAY:
        assert len(parse_preset(text).scenario.f_d_switch) == n
    else:
        with pytest.raises(PresetError, match=f"at most {MAX_ARRAY}"):
            parse_preset(text)


@settings(max_examples=60, deadline=None)
@given(key=st.sampled_from(sorted(PRESET_BOUNDS)),
       x=st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300))
def test_every_bounded_key_refuses_what_is_out_of_its_range(key, x):
    """A value outside a key's range is refused naming the key; one inside passes the
    bounds (it may still be refused by the class's own check, e.g. m > 0, but not as
    'out of range')."""
    section, name = key
    lo, hi = PRESET_BOUNDS[key]
    text = HEAD if section == "controller" else HEAD + f"[{section}]\n"  # HEAD is [controller]
    if section == "environment":
        text = HEAD + '[environment]\nkind = "wall"\n'
    value = f"[{x!r}]" if name == "f_d_switch" else repr(x)
    text += f"{name} = {value}\n"
    inside = lo <= x <= hi and abs(x) <= MAX_MAGNITUDE
    try:
        parse_preset(text)
        assert inside, f"{section}.{name} = {x!r} accepted"
    except PresetError as exc:
        if not inside:
            assert "out of range" in str(exc), str(exc)
        else:
            assert f"{section}.{name} = " not in str(exc) or "out of range" not in str(exc)


@settings(max_examples=40, deadline=None)
@given(x=st.one_of(st.floats(min_value=1e9, max_value=1e308, exclude_min=True),
                   st.floats(max_value=-1e9, min_value=-1e308, exclude_max=True)))
def test_magnitude_is_bounded_anywhere(x):
    """|x| > MAX_MAGNITUDE is refused in any numeric field (here the sensor's and the
    hand's, which have no range of their own in PRESET_BOUNDS)."""
    assert abs(x) > MAX_MAGNITUDE
    with pytest.raises(PresetError, match="out of range"):
        parse_preset(HEAD + f"[sensor]\ncutoff_hz = {x!r}\n")


@pytest.mark.parametrize("dt,ok", [(DT_RANGE[0], True), (DT_RANGE[1], True), (1e-3, True),
                                   (DT_RANGE[0] * 0.99, False), (1e-6, False), (1e-9, False),
                                   (DT_RANGE[1] * 1.01, False)])
def test_dt_range(dt, ok):
    text = f"dt = {dt!r}\n" + HEAD
    if ok:
        assert parse_preset(text).dt == dt
    else:
        with pytest.raises(PresetError, match="dt = .* out of range"):
            parse_preset(text)


def test_q0_within_the_joint_limits():
    """UR5's joints span ±2π (its URDF); π is inside, 7 rad and 1e308 are not, and a q0
    of the wrong length is refused by its length."""
    import math

    model = load_robot("ur5")[0]
    hi = float(model.upperPositionLimit[0])
    assert parse_preset(ARM + f"q0 = [{math.pi}, 0, 0, 0, 0, 0]\n").plant["q0"][0] == math.pi
    with pytest.raises(PresetError, match="outside joint 1's limits"):
        parse_preset(ARM + f"q0 = [{hi + 0.01}, 0, 0, 0, 0, 0]\n")
    with pytest.raises(PresetError, match="out of range"):
        parse_preset(ARM + "q0 = [1e308, 0, 0, 0, 0, 0]\n")
    with pytest.raises(PresetError, match="q0"):
        parse_preset(ARM + "q0 = [0, 0, 0]\n")


def test_every_shipped_preset_is_within_the_bounds():
    for name in list_presets():
        p = load_preset(name)
        assert parse_preset(preset_to_toml(p)) == p


@pytest.mark.parametrize("text,word", [
    (_nested(10000), "nested"),
    (ARM + "q0 = [1e308, 0, 0, 0, 0, 0]\n", "q0"),
    ("dt = 1e-6\n" + HEAD, "dt"),
    ("dt = 1e-9\n" + HEAD, "dt"),
])
def test_preset_check_refuses_with_one_line_and_exit_2(tmp_path, text, word):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "app", "preset", "check", str(f)],
                          capture_output=True, text=True, timeout=120, env=env, cwd=ROOT)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in proc.stderr


# ------------------------------------------------------------------------ shipped names only
def test_load_shipped_preset_takes_names_only(tmp_path):
    """A path, a symlink to a TOML file and /dev/zero are refused without being opened
    (an audit hook sees every open); a shipped name loads."""
    outside = tmp_path / "outside.toml"
    outside.write_text(HEAD)
    link = tmp_path / "link.toml"
    link.symlink_to(outside)
    watched = {str(outside), str(link), "/dev/zero", "/etc/passwd"}
    opened: list[str] = []

    def hook(event, args):
        if event == "open" and args and str(args[0]) in watched:
            opened.append(str(args[0]))

    sys.addaudithook(hook)
    try:
        for bad in (*watched, str(PRESET_DIR / "default.toml"), "../presets/default",
                    "default.toml", ""):
            with pytest.raises(PresetError, match="no shipped preset"):
                load_shipped_preset(bad)
    finally:
        watched.clear()  # the hook cannot be removed; it then ignores everything
    assert opened == []
    assert load_shipped_preset("default").name == load_preset("default").name
