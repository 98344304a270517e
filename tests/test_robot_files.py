"""Any fixed-base arm (issue 15, part 1): robots from URDF and MJCF files.

example-robot-data's own URDF files are loaded **by path**, as a foreign file would be
(the UR3 and the Kinova Gen2, whose continuous joints pinocchio would make 2-coordinate
joints), and compared with what example-robot-data's loader builds from them; an MJCF
arm is written here. Then: the mesh search, the defaults said at load, the capsules for
missing meshes, the refusals (one line each, exit status 2 on the command line, the
running simulation unchanged in the app), the gain rule, ``serve`` with each robot, and
the drag-and-rest acceptance (10 and 25 cm along ±x, ±y, ±z, released) on the UR3 file.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from browser_util import FakeViserClient, ServerProcess, free_port, wait_until
from test_drag_and_rest import at_rest, drag

from app.io.presets import PresetError, for_robot, load_preset, preset_from_dict, preset_to_toml
from app.server.app import serve
from app.sim import Simulation
from plants import robots
from plants.arm import Arm, ArmParamError, ArmParams
from plants.hand import HandParams, SpringHand
from plants.robots import RobotError, load_robot, robot_info

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))


def _erd_robots() -> Path:
    import example_robot_data as erd

    return Path(erd.getModelPath("ur_description/urdf/ur3_robot.urdf")).resolve()


ERD = _erd_robots()
UR3 = ERD / "ur_description/urdf/ur3_robot.urdf"
KINOVA = ERD / "kinova_description/robots/kinova.urdf"
KINOVA_TOOL = "j2s6s200_end_effector"
#: The UR3 with its tool 28 cm above the floor (at zero the arm lies stretched out).
UR3_Q0 = [0.0, -1.3, 1.4, -1.67, -1.57, 0.0]

LINK = ('<link name="{n}"><inertial><origin xyz="{cx} 0 0"/><mass value="{m}"/>'
        '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
        '{visual}</link>')
JOINT = ('<joint name="{n}" type="{t}"><parent link="{p}"/><child link="{c}"/>'
         '<origin xyz="{x} 0 0"/><axis xyz="0 0 1"/>{limit}</joint>')

MJCF = """<mujoco model="three">
  <worldbody>
    <body name="l1" pos="0 0 0.3">
      <joint name="j1" type="hinge" axis="0 0 1" armature="0.2" damping="0.3"
             frictionloss="0.4"/>
      <inertial pos="0.2 0 0" mass="2" diaginertia="0.01 0.01 0.01"/>
      <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" contype="0"/>
      <body name="l2" pos="0.4 0 0">
        <joint name="j2" type="hinge" axis="0 1 0" range="-90 90"/>
        <inertial pos="0.15 0 0" mass="1" diaginertia="0.005 0.005 0.005"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.025"/>
        <body name="l3" pos="0.3 0 0">
          <joint name="j3" type="slide" axis="1 0 0" range="0 0.2"/>
          <inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>
          <geom type="box" size="0.03 0.03 0.03"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def chain_urdf(n: int, types=None, limits: str = '<limit lower="-2" upper="2" effort="5" '
               'velocity="2"/>', visual: str = "", extra: str = "") -> str:
    """A serial URDF of ``n`` joints about z, links 0.3 m long, 1 kg at their middle."""
    types = types or ["revolute"] * n
    parts = ['<robot name="chain"><link name="base"/>']
    for i in range(n):
        parts.append(LINK.format(n=f"l{i}", cx=0.15, m=1.0, visual=visual))
        parts.append(JOINT.format(n=f"j{i}", t=types[i], p="base" if i == 0 else f"l{i - 1}",
                                  c=f"l{i}", x=0.0 if i == 0 else 0.3, limit=limits))
    return "".join(parts) + extra + "</robot>"


def write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# ------------------------------------------------------------------- loading by path
def test_ur3_urdf_by_path_is_example_robot_datas_ur3():
    """The UR3's file by path: the same kinematics, inertias and limits as pinocchio's own
    URDF reader builds from it, every mesh found by the search. (example-robot-data's
    name ``ur3`` loads ur5_robot.urdf, so the name is no reference.)"""
    model, visual, _ = load_robot(str(UR3))
    ref = pin.buildModelFromUrdf(str(UR3))
    assert model.nv == ref.nv == 6
    for j in range(1, model.njoints):
        assert model.names[j] == ref.names[j]
        assert model.jointPlacements[j].isApprox(ref.jointPlacements[j], 1e-12)
        assert model.inertias[j].isApprox(ref.inertias[j], 1e-12)
    np.testing.assert_array_equal(model.lowerPositionLimit, ref.lowerPositionLimit)
    np.testing.assert_array_equal(model.velocityLimit, ref.velocityLimit)
    assert len(visual.geometryObjects) >= 6
    assert all(Path(g.meshPath).is_file() for g in visual.geometryObjects)
    info = robot_info(str(UR3))
    assert info.source == "urdf" and info.tool_frame == "tool0" and not info.capsules


def test_kinova_urdf_by_path_continuous_joints_are_unbounded_revolutes():
    """The Kinova's 3 continuous joints: one coordinate each, no position limits; its
    mass matrix at any angles equals that of pinocchio's own reading of the file (cos/sin
    coordinates for the continuous joints)."""
    model, _, q_ref = load_robot(str(KINOVA))
    ref = pin.buildModelFromUrdf(str(KINOVA))
    assert model.nq == model.nv == ref.nv == 6
    unbounded = [j for j in range(1, model.njoints)
                 if ref.joints[j].shortname() == "JointModelRUBZ"]
    assert len(unbounded) == 3
    for j in range(1, model.njoints):
        iq = model.joints[j].idx_q
        assert np.isinf(model.lowerPositionLimit[iq]) == (j in unbounded)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(-3, 3, 6)
        q_ref_model = np.concatenate([
            [np.cos(q[j - 1]), np.sin(q[j - 1])] if j in unbounded else [q[j - 1]]
            for j in range(1, ref.njoints)])
        M = pin.crba(model, model.createData(), q)
        M_ref = pin.crba(ref, ref.createData(), q_ref_model)
        np.testing.assert_allclose(np.triu(M), np.triu(M_ref), atol=1e-12)
    notes = " ".join(robot_info(str(KINOVA)).notes)
    assert "continuous joints" in notes and "middle of the limits" in notes
    # q0: zero, or the middle of the limits where zero is outside them
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    outside = (lo > 0) | (hi < 0)
    expected = np.zeros(6)
    expected[outside] = 0.5 * (lo[outside] + hi[outside])
    np.testing.assert_allclose(q_ref, expected)


def test_mesh_search_parents_package_path_and_capsules(tmp_path):
    """A copy of the UR3's file elsewhere: its package:// meshes are not found (capsules,
    said once), then found through --package-path (the folder that holds the package)."""
    copy = tmp_path / "ur3.urdf"
    shutil.copy(UR3, copy)
    model, visual, _ = load_robot(str(copy))
    info = robot_info(str(copy))
    assert info.capsules and any("drawn as capsules" in n for n in info.notes)
    caps = [g for g in visual.geometryObjects if type(g.geometry).__name__ == "Capsule"]
    assert caps and len(caps) == len(visual.geometryObjects)
    # each capsule spans its joint's origin to a child joint's origin (or the tool)
    ends = {j: [np.asarray(model.jointPlacements[c].translation) for c in range(1, model.njoints)
                if model.parents[c] == j] for j in range(model.njoints)}
    tool = model.frames[model.getFrameId("tool0")]
    ends[tool.parentJoint].append(np.asarray(tool.placement.translation))
    for g in caps:
        a = g.placement.act(np.array([0, 0, -g.geometry.halfLength]))
        b = g.placement.act(np.array([0, 0, g.geometry.halfLength]))
        assert np.allclose(a, 0.0, atol=1e-12)
        assert any(np.allclose(b, e, atol=1e-12) for e in ends[g.parentJoint])
    package_root = ERD.parent.parent  # holds example-robot-data/robots/...
    try:
        robots.set_package_paths([package_root])
        _, visual, _ = load_robot(str(copy))
        assert not robot_info(str(copy)).capsules
        assert all(Path(g.meshPath).is_file() for g in visual.geometryObjects)
    finally:
        robots.set_package_paths([])
    with pytest.raises(RobotError, match="not a directory"):
        robots.set_package_paths([tmp_path / "nowhere"])


def test_relative_mesh_found_in_a_parent_folder(tmp_path):
    """A relative mesh path is looked for in the file's folder, then in its parents."""
    import trimesh

    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(tmp_path / "meshes" / "box.stl")
    (tmp_path / "urdf").mkdir()
    visual = '<visual><geometry><mesh filename="meshes/box.stl"/></geometry></visual>'
    path = write(tmp_path / "urdf", "two.urdf", chain_urdf(2, visual=visual))
    _, vis, _ = load_robot(path)
    assert [Path(g.meshPath) for g in vis.geometryObjects] == [tmp_path / "meshes/box.stl"] * 2
    assert not robot_info(path).capsules


def test_urdf_defaults_are_said_once_and_applied(tmp_path):
    """Limits, efforts and velocities missing: ±π rad / ±0.5 m, 100, π rad/s / 1 m/s; the
    tool frame is the last link; friction and armature zero, the file's when given."""
    dynamics = '<dynamics damping="0.7" friction="0.9"/>'
    text = chain_urdf(3, types=["revolute", "prismatic", "continuous"],
                      limits="<limit/>" + dynamics)
    path = write(tmp_path / "", "three.urdf", text)
    model, _, _ = load_robot(path)
    np.testing.assert_allclose(model.lowerPositionLimit, [-np.pi, -0.5, -np.inf])
    np.testing.assert_allclose(model.upperPositionLimit, [np.pi, 0.5, np.inf])
    np.testing.assert_allclose(model.effortLimit, [100.0] * 3)
    np.testing.assert_allclose(model.velocityLimit, [np.pi, 1.0, np.pi])
    notes = robot_info(path).notes
    assert len(notes) == len(set(notes))  # each default once
    text_notes = " ".join(notes)
    for said in ("no position limits given for j0, j1", "no effort limit", "velocity limit",
                 "continuous joints j2", "tool frame 'l2'"):
        assert said in text_notes, said
    arm = Arm(ArmParams(robot=path, ground=False), backend="numpy")
    assert arm.tool_frame == "l2"
    np.testing.assert_allclose(arm.coulomb, [0.9] * 3)
    np.testing.assert_allclose(arm.viscous, [0.7] * 3)
    np.testing.assert_allclose(arm.armature, 0.0)
    arm = Arm(ArmParams(robot=path, coulomb=0.1, armature=[1, 2, 3], ground=False),
              backend="numpy")
    np.testing.assert_allclose(arm.coulomb, 0.1)
    np.testing.assert_allclose(arm.armature, [1, 2, 3])


def test_mjcf_arm_written_here(tmp_path):
    """An MJCF arm: hinge, hinge, slide; the slide's range in metres (pinocchio reads it
    as degrees), the hinge without range unbounded, the file's armature, damping and
    frictionloss in the Arm; M(q0)'s first entry from the inertials by hand."""
    path = write(tmp_path, "three.xml", MJCF)
    model, visual, _ = load_robot(path)
    assert model.nv == 3 and robot_info(path).source == "mjcf"
    np.testing.assert_allclose(model.lowerPositionLimit, [-np.inf, -np.pi / 2, 0.0])
    np.testing.assert_allclose(model.upperPositionLimit, [np.inf, np.pi / 2, 0.2])
    kinds = sorted(type(g.geometry).__name__ for g in visual.geometryObjects)
    assert kinds == ["Box", "Capsule", "Capsule"]
    arm = Arm(ArmParams(robot=path, ground=False), backend="numpy")
    np.testing.assert_allclose(arm.armature, [0.2, 0, 0])
    np.testing.assert_allclose(arm.viscous, [0.3, 0, 0])
    np.testing.assert_allclose(arm.coulomb, [0.4, 0, 0])
    # joint 1 about z, everything stretched along x at q = 0: Σ (I_zz + m r²) + armature
    M11 = (0.01 + 2 * 0.2**2) + (0.005 + 1 * 0.55**2) + (0.001 + 0.5 * 0.7**2) + 0.2
    assert arm.mass_matrix()[0, 0] == pytest.approx(M11, rel=1e-12)
    assert arm.tool_frame == "l3"


# ------------------------------------------------------------------- refusals
REFUSALS = {
    "bad.urdf": ("<robot name='x'><link name='a'>", "not valid XML"),
    "broken.urdf": ('<robot name="x"><link name="a"/><joint name="j" type="revolute">'
                    '<parent link="a"/><child link="b"/><limit lower="-1" upper="1" '
                    'effort="1" velocity="1"/></joint></robot>', "not a valid URDF"),
    "floating.urdf": (chain_urdf(2, types=["floating", "revolute"]), "floating base"),
    "planar.urdf": (chain_urdf(2, types=["planar", "revolute"]), "floating base"),
    "closed.urdf": (chain_urdf(3, extra='<joint name="loop" type="revolute"><parent '
                    'link="l2"/><child link="l0"/><limit lower="-1" upper="1" effort="1" '
                    'velocity="1"/></joint>'), "closed chain"),
    "eight.urdf": (chain_urdf(8), "8 moving joints"),
    "free.xml": (MJCF.replace('<body name="l1" pos="0 0 0.3">',
                              '<body name="l1" pos="0 0 0.3"><freejoint/>'), "floating base"),
    "ball.xml": (MJCF.replace('type="slide" axis="1 0 0" range="0 0.2"', 'type="ball"'),
                 "'ball'"),
    "loop.xml": (MJCF.replace("</worldbody>", '</worldbody><equality><connect body1="l1" '
                              'body2="l3" anchor="0 0 0"/></equality>'), "closed chain"),
    "other.xml": ("<sdf version='1.6'/>", "neither URDF"),
}


@pytest.mark.parametrize("name", sorted(REFUSALS))
def test_refusals_are_one_line(tmp_path, name):
    text, why = REFUSALS[name]
    path = write(tmp_path, name, text)
    with pytest.raises(RobotError) as exc:
        load_robot(path)
    message = str(exc.value)
    assert why in message and "\n" not in message and path in message


def test_missing_file_and_unknown_name():
    with pytest.raises(RobotError, match="not found"):
        load_robot("/nonexistent/arm.urdf")
    with pytest.raises(RobotError, match="example-robot-data"):
        load_robot("no_such_robot_name")


@pytest.mark.parametrize("name", ["broken.urdf", "floating.urdf"])
def test_cli_refuses_in_one_line_with_status_2(tmp_path, name):
    text, why = REFUSALS[name]
    path = write(tmp_path, name, text)
    r = subprocess.run([sys.executable, "-m", "app", "serve", "--rerun", "off", "--robot", path],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and why in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_app_refuses_a_bad_robot_and_keeps_running(tmp_path):
    """A preset naming a floating-base or unparsable robot: a one-line refusal, the
    running simulation (its preset and lanes) unchanged."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(robot=str(UR3))
    try:
        before, lanes = sim.preset, list(sim.lanes)
        for name in ("floating.urdf", "broken.urdf"):
            path = write(tmp_path, name, REFUSALS[name][0])
            d = load_preset("default").to_dict()
            d["plant"]["robot"] = path
            with pytest.raises((PresetError, RobotError)) as exc:
                sim.apply_preset(preset_from_dict(d, source=name))
            assert REFUSALS[name][1] in str(exc.value) and "\n" not in str(exc.value)
            assert sim.preset is before and len(sim.lanes) == len(lanes)
            assert all(a is b for a, b in zip(sim.lanes, lanes))
        sim.advance(0.05)  # still runs
    finally:
        sim.stop()


# ------------------------------------------------------------------- gains
def test_gain_rule_scales_by_the_joint_inertia_ratio(tmp_path):
    """On a robot file the preset's K, B, L, M, F are scaled per joint by diag M(q0) of
    the file's arm over the preset's (armature included), computed here by pinocchio on
    both models; F is kept at least at the preset's F / Coulomb ratio times the file's
    friction; H, J and the virtual object are kept, friction and armature dropped."""
    preset = load_preset("default")
    plant = preset.plant
    ur5, _, _ = load_robot("ur5")
    ur5.armature[:] = plant["gear_ratio"] ** 2 * np.asarray(plant["rotor_inertia"])
    I_ref = np.diag(pin.crba(ur5, ur5.createData(), np.asarray(plant["q0"])))
    g = {n: np.asarray(getattr(preset.gains, n), float) for n in ("K", "B", "L", "M", "F")}
    # the UR3's file: no friction in it
    fitted = for_robot(preset, str(UR3))
    ur3, _, q_ref = load_robot(str(UR3))
    I_new = np.diag(pin.crba(ur3, ur3.createData(), q_ref))  # no armature in the file
    r = np.maximum(I_new, 1e-3) / I_ref
    for name in ("K", "B", "L", "M", "F"):
        np.testing.assert_allclose(getattr(fitted.gains, name), g[name] * r, rtol=1e-12)
    assert fitted.gains.H == preset.gains.H and fitted.gains.J == preset.gains.J
    for name in ("m", "b"):
        np.testing.assert_array_equal(getattr(fitted.virtual_object, name),
                                      getattr(preset.virtual_object, name))
    assert fitted.virtual_object.v_max == preset.virtual_object.v_max
    for key in ("coulomb", "viscous", "rotor_inertia", "q0"):
        assert key not in fitted.plant
    # a preset that names the file itself is its own: kept as it is
    assert for_robot(fitted, str(UR3)) is fitted
    # 3 joints with 0.9 N·m of friction each in the file: F >= (F / Fc)_UR5 · 0.9
    text = chain_urdf(3, limits='<limit lower="-2" upper="2" effort="5" velocity="2"/>'
                      '<dynamics friction="0.9"/>')
    path = write(tmp_path, "rubbing.urdf", text)
    fitted = for_robot(preset, path)
    model, _, q_ref = load_robot(path)
    r = np.maximum(np.diag(pin.crba(model, model.createData(), q_ref)), 1e-3) / I_ref[:3]
    floor = g["F"][:3] / np.asarray(plant["coulomb"][:3]) * 0.9
    np.testing.assert_allclose(fitted.gains.F, np.maximum(g["F"][:3] * r, floor), rtol=1e-12)
    assert np.all(np.asarray(fitted.gains.F) > g["F"][:3] * r)  # the floor acts here
    np.testing.assert_allclose(fitted.gains.K, g["K"][:3] * r, rtol=1e-12)


# ------------------------------------------------------------------- serve
def _served(robot: str, **kwargs):
    return serve(host="127.0.0.1", port=free_port(), rerun="off", block=False, robot=robot,
                 **kwargs)


def _http_ok(app) -> bool:
    import urllib.request

    with urllib.request.urlopen(f"http://127.0.0.1:{app.server.get_port()}/", timeout=30) as r:
        return r.status == 200


@pytest.mark.parametrize("case", ["ur3", "kinova", "mjcf", "ur3-no-meshes"])
def test_serve_with_each_robot(tmp_path, case, capsys):
    """``serve --robot FILE`` (in process, as the command runs it): the page answers, the
    arm is simulated with the file's joints and drawn (a node per visual geometry); the
    robot's notes are printed once and shown in the panel."""
    kwargs = {}
    if case == "ur3":
        robot, nv = str(UR3), 6
    elif case == "kinova":
        robot, nv, kwargs = str(KINOVA), 6, {"tool_frame": KINOVA_TOOL}
    elif case == "mjcf":
        robot, nv = write(tmp_path, "three.xml", MJCF), 3
    else:
        robot, nv = str(tmp_path / "ur3.urdf"), 6
        shutil.copy(UR3, robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        app = _served(robot, **kwargs)
    try:
        app.sim.pause()
        assert _http_ok(app)
        plant = app.sim.lanes[0].plant
        assert plant.nv == nv and plant.params.robot == robot
        if "tool_frame" in kwargs:
            assert plant.tool_frame == KINOVA_TOOL
        client = FakeViserClient(app.server.get_port())
        try:
            wait_until(lambda: app._arms is not None and app._arms.links, 60, "the arm drawn")
        finally:
            client.close()
        visual = plant.visual_model
        assert len(app._arms.links) == len(visual.geometryObjects)
        out = capsys.readouterr().out
        info = robot_info(robot)
        for note in info.notes:
            assert out.count(note) == 1, note
        text = app.plant_note.content  # the panel line under the scheme
        assert all(note in text for note in info.notes)
        if case == "ur3-no-meshes":
            assert "drawn as capsules" in text
            assert all(type(g.geometry).__name__ == "Capsule" for g in visual.geometryObjects)
    finally:
        app.close()
        app.sim.stop()
        app.server.stop()


def test_psmc_tuner_robot_urdf_starts_the_app(tmp_path):
    """``psmc-tuner --robot path/to/some.urdf`` (a subprocess): the app answers."""
    import urllib.request

    with ServerProcess("--robot", str(UR3), timeout=240) as server:
        with urllib.request.urlopen(server.url, timeout=30) as r:
            assert r.status == 200
    assert f"robot {UR3}" in server.log_text()


# ------------------------------------------------------------------- drag and rest
@pytest.mark.slow
def test_drags_end_at_rest_on_the_ur3_file():
    """The default preset on the UR3's file (gains by the inertia rule, its q0 given),
    the hand 10 and 25 cm along ±x, ±y, ±z, held 2 s, released 6 s: every drag ends at
    rest (tests/test_drag_and_rest.py's criteria) and the tool followed the hand."""
    d = for_robot(load_preset("default"), str(UR3)).to_dict()
    d["plant"]["q0"] = UR3_Q0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(preset_from_dict(d, source="ur3 file"))
    try:
        drags = [(dd, axis, sign) for dd in (0.10, 0.25) for axis in range(3)
                 for sign in (1, -1)]
        results = {dr: drag(sim, "psmc2+aff", *dr) for dr in drags}
        failed = {dr: r for dr, r in results.items() if not at_rest(r)}
        assert not failed, failed
        errors = [r["hold_error"] for r in results.values()]
        assert max(errors) < 0.1 and np.median(errors) < 0.02, errors
    finally:
        sim.stop()


def test_app_import_of_a_robot_file_is_refused_in_the_panel(tmp_path):
    """In the web app (no --robot, serving a preset that names the UR3 file): importing
    a preset whose robot is any other file (a floating base, a URDF that does not parse, a
    good URDF) is a one-line "Refused" notification in the tab, and the file is never
    opened (a client's preset may name no file on the server); the running simulation is
    unchanged. A preset naming the running robot's own file imports."""
    start = for_robot(load_preset("default"), str(UR3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        app = serve(host="127.0.0.1", port=free_port(), rerun="off", block=False,
                    preset=start)
    try:
        app.sim.pause()
        before, lanes = preset_to_toml(app.sim.to_preset()), list(app.sim.lanes)
        with FakeViserClient(app.server.get_port()) as tab:
            good = tmp_path / "ur3-copy.urdf"
            good.write_text(UR3.read_text())
            for name in ("floating.urdf", "broken.urdf", good.name):
                path = good if name == good.name else write(tmp_path, name, REFUSALS[name][0])
                text = preset_to_toml(load_preset("default"))
                assert 'robot = "ur5"' in text
                content = text.replace('robot = "ur5"', f'robot = "{path}"').encode()
                n = len(tab.notifications())
                tab.upload(app.import_button._impl.uuid, f"{name}.toml", content)
                wait_until(lambda: len(tab.notifications()) > n, 60, f"the refusal of {name}")
                title, body = tab.notifications()[-1]
                assert title == "Refused" and "serve's --robot" in body, (title, body)
                assert "\n" not in body
                assert preset_to_toml(app.sim.to_preset()) == before
                assert all(a is b for a, b in zip(app.sim.lanes, lanes))
            n = len(tab.notifications())
            tab.upload(app.import_button._impl.uuid, "same.toml", before.encode())
            wait_until(lambda: len(tab.notifications()) > n, 60, "the import of the same robot")
            assert tab.notifications()[-1][0] == "Imported", tab.notifications()[-1]
    finally:
        app.close()
        app.sim.stop()
        app.server.stop()


ONE_JOINT = """<robot name="one"><link name="base"/>
<link name="l0"><inertial><origin xyz="0.15 0 0"/><mass value="1"/>
<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
<joint name="j0" type="continuous"><parent link="base"/><child link="l0"/>
<origin xyz="0 0 0.2"/><axis xyz="0 0 1"/></joint>
<link name="tip"/><joint name="t" type="fixed"><parent link="l0"/><child link="tip"/>
<origin xyz="0.3 0 0"/></joint></robot>"""


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_one_joint_robot_is_pulled_round_by_the_hand(tmp_path, backend):
    """One continuous joint (pinocchio hands a 1-column Jacobian back as a vector): the
    hand 5 cm along +y of the tool at (0.3, 0, 0.2) turns the joint positively about z,
    with the acceleration k·0.05·0.3 / (0.01 + 1·0.15²) at the start."""
    path = write(tmp_path, "one.urdf", ONE_JOINT)
    hand = SpringHand(HandParams(stiffness=100.0, damping=0.0, max_force=1e3))
    arm = Arm(ArmParams(robot=path, ground=False), hand=hand, backend=backend)
    assert arm.nv == 1 and arm.tool_frame == "tip"
    np.testing.assert_allclose(arm.tool_position(), [0.3, 0.0, 0.2], atol=1e-12)
    arm.hand_target = arm.tool_position() + np.array([0.0, 0.05, 0.0])
    arm.step(np.zeros(1))  # the hand's force is sampled at the end of a step
    assert arm.v[0] == 0.0
    arm.step(np.zeros(1))
    accel = 100.0 * 0.05 * 0.3 / (0.01 + 0.15**2)
    assert arm.v[0] == pytest.approx(accel * arm.dt, rel=1e-9)
    for _ in range(300):
        arm.step(np.zeros(1))
    assert 0.0 < arm.q[0] < 0.3 and arm.is_finite()


def test_one_joint_robot_in_the_app(tmp_path):
    """The app's simulation on the one-joint file: a drag moves it, released it rests."""
    path = write(tmp_path, "one.urdf", ONE_JOINT)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(robot=path)
    try:
        r = drag(sim, "psmc2+aff", 0.1, 1, 1)
        assert at_rest(r) and r["hold_error"] < 0.02, r
    finally:
        sim.stop()


def test_unknown_tool_frame_names_the_links(tmp_path):
    path = write(tmp_path, "three.urdf", chain_urdf(3))
    with pytest.raises(ArmParamError, match=r"tool_frame = 'hand' .*l0, l1, l2\)$"):
        Arm(ArmParams(robot=path, tool_frame="hand", ground=False), backend="numpy")
