"""The kernels' buffers are indexed by name (plants.arm_buffers, app.run.kernel_buffers), never by
a bare number."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from app.run import kernel_buffers as kb
from plants import arm_buffers as ab

ROOT = Path(__file__).resolve().parents[1]
#: The modules that read or write the arm's ``PP`` and ``EP`` buffers.
USERS = ("plants/arm.py", "plants/arm_physics.py", "app/run/joint_servo_kernel.py",
         "app/run/task_kernel.py", "app/run/arm_lanes.py", "app/run/task_space.py")
BARE = re.compile(r"\b(EP|PP|CP|CS|TP|TS)\[\s*(\d|:\d|a\])")


def _names(prefix: str) -> dict[str, int]:
    return {k: v for k, v in vars(ab).items() if k.startswith(prefix) and isinstance(v, int)}


def test_slots_are_distinct_and_inside_the_buffers():
    ep = _names("EP_")
    wide = {"EP_WALL_POINT": 3, "EP_WALL_NORMAL": 3, "EP_POLE_CENTER": 2, "EP_F_GIVEN": 3}
    used = [s for name, o in ep.items() for s in range(o, o + wide.get(name, 1))]
    assert len(used) == len(set(used)), "two EP names share a slot"
    assert max(used) < ab.N_EP
    pp = _names("PP_")
    assert sorted(pp.values()) == list(range(ab.N_PP))
    ps = _names("PS_")
    assert len(set(ps.values())) == len(ps) and max(ps.values()) < 8  # PP has >= 8 columns


def test_no_bare_integer_index_into_pp_or_ep():
    bad = []
    for rel in USERS:
        for i, line in enumerate((ROOT / rel).read_text().splitlines(), 1):
            if BARE.search(line):
                bad.append(f"{rel}:{i}: {line.strip()}")
    assert not bad, ("index PP / EP / CP / CS / TP / TS by the names of plants.arm_buffers and "
                     "app.run.kernel_buffers:\n" + "\n".join(bad))


def test_the_scan_sees_a_bare_index():
    assert BARE.search("    push = EP[26] * delta") and BARE.search("PP[5, 0] = h")
    assert BARE.search("vd = CP[39, j] * CS[12, j]")
    assert BARE.search("TS[:3] = x") and BARE.search("TS[a] += T * v")
    assert not BARE.search("EP[EP_GROUND_STIFFNESS] * delta")
    assert not BARE.search("CP[CP_C_A, j] * CS[CS_V_D, j]")


def test_servo_rows_are_distinct_and_fill_the_buffers():
    cp = [v for k, v in vars(kb).items() if k.startswith("CP_")]
    assert sorted(cp) == list(range(kb.N_CP))
    cs = [v for k, v in vars(kb).items() if k.startswith("CS_") and k != "CS_I"]
    assert sorted(cs) == list(range(kb.N_CS))
    assert kb.CS_I == kb.CS_A1  # SPID's integral: the row of the proxy state a(k-1)
    assert kb.N_C == kb.N_CP + kb.N_CS + 1
    # the rows of the servos' coefficient_arrays and scalar_state, each a distinct CP / CS row
    for rows, size in ((kb.PSMC2_ROWS, 11), (kb.SPID_ROWS, 5), (kb.PSMC2_STATE, 7),
                       (kb.SPID_STATE, 4)):
        assert len(rows) == len(set(rows)) == size


def test_task_slots_are_distinct_and_inside_the_buffers():
    wide = {"TP_C_A": 6, "TP_C_B": 6, "TP_GRASP": 3, "TS_X_D": 3, "TS_R_D": 9, "TS_V_D": 3,
            "TS_W_D": 3, "TS_IK_VECTOR": 6}
    for prefix, size in (("TP_", kb.N_TP), ("TS_", kb.N_TS)):
        names = {k: v for k, v in vars(kb).items() if k.startswith(prefix)}
        used = [s for k, o in names.items() for s in range(o, o + wide.get(k, 1))]
        assert len(used) == len(set(used)) and max(used) < size, prefix


def test_dummy_buffers_are_a_valid_small_plant():
    b = ab.dummy_plant_buffers(3)
    assert b["PP"].shape == (ab.N_PP, 8) and b["EP"].shape == (ab.N_EP,)
    np.testing.assert_array_equal(b["PP"][ab.PP_ACTIVE, :3], b["act"])
    assert np.all(b["PP"][ab.PP_LOWER, :3] < b["PP"][ab.PP_UPPER, :3])
    assert b["PP"][ab.PP_SCALARS, ab.PS_H] > 0.0
