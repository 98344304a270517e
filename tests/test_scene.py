"""The scene's drawing helpers: one update message per node, quaternions of rotations."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pinocchio as pin
import pytest

from app.server.scene import FORCE_SCALE, ArmsView, MarksView, _wxyz, _wxyz_batch, set_props
from app.traces.viewer_process import free_port as _free_port
from plants.arm import load_robot


def test_wxyz_batch_equals_pinocchios_quaternion_up_to_sign():
    rng = np.random.default_rng(3)
    rotations = [pin.exp3(rng.normal(size=3) * s) for s in (1e-9, 0.5, 2.0, 3.14159)
                 for _ in range(20)]
    rotations += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.eye(3)]  # w = 0
    got = _wxyz_batch(np.array(rotations))
    for R, q in zip(rotations, got):  # sent as float32: 1e-7 is below what reaches the page
        ref = _wxyz(R)
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-7
        w, x, y, z = q
        back = pin.Quaternion(w, x, y, z).toRotationMatrix()
        assert np.allclose(back, R, atol=1e-7)


@pytest.fixture()
def server():
    import viser

    with contextlib.redirect_stdout(io.StringIO()):
        srv = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    yield srv
    srv.stop()


def test_set_props_stores_like_the_setters_and_sends_one_message(server, monkeypatch):
    n = 3
    eye = np.tile(np.array([1.0, 0, 0, 0], np.float32), (n, 1))
    node = server.scene.add_batched_meshes_simple(
        "/x", np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32), eye,
        np.zeros((n, 3), np.float32))
    sent = []
    api = node._impl.api
    original = api._queue_scene_message
    monkeypatch.setattr(api, "_queue_scene_message", lambda m: (sent.append(m), original(m)))
    pos = np.arange(9.0).reshape(3, 3)
    rot = np.tile([0.0, 1.0, 0.0, 0.0], (n, 1))
    set_props(node, batched_positions=pos, batched_wxyzs=rot)
    assert len(sent) == 1 and set(sent[0].updates) == {"batched_positions", "batched_wxyzs"}
    assert node.batched_positions.dtype == np.float32
    assert np.array_equal(node.batched_positions, pos) and np.array_equal(node.batched_wxyzs, rot)
    pos[0, 0] = 99.0  # the caller's array is not aliased by the handle or the message
    assert node.batched_positions[0, 0] == 0.0 and sent[0].updates["batched_positions"][0, 0] == 0
    node.batched_positions = np.zeros((n, 3))  # the public setter still agrees with it
    assert len(sent) == 2 and np.all(node.batched_positions == 0)


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_compiled_link_poses_equal_pinocchios_geometry_placements(server, robot):
    """The arms are posed by the plant's compiled chain when it is a revolute serial chain:
    the same link placements as pinocchio's updateGeometryPlacements (to float32)."""
    model, visual, _ = load_robot(robot)
    offsets = np.array([[0.0, -1.0, 0.0], [0.0, 0.5, 0.2]])
    view = ArmsView(server.scene, model, visual, offsets)
    assert view._chain is not None
    rng = np.random.default_rng(1)
    qs = rng.uniform(-2.5, 2.5, size=(2, model.nq))
    pos, rot = view._poses(qs)
    view._chain = None  # the reference path
    pos_ref, rot_ref = view._poses(qs)
    np.testing.assert_allclose(pos, pos_ref, atol=1e-6)
    same = np.minimum(np.abs(rot - rot_ref).max(axis=-1), np.abs(rot + rot_ref).max(axis=-1))
    assert same.max() < 1e-6
    data, gdata = model.createData(), pin.GeometryData(visual)  # and pinocchio's itself
    pin.forwardKinematics(model, data, qs[1])
    pin.updateGeometryPlacements(model, data, visual, gdata)
    M = gdata.oMg[view.links[-1]["gi"]]
    np.testing.assert_allclose(pos[1, -1], M.translation + offsets[1], atol=1e-6)


def test_hand_marks_of_all_lanes_in_few_messages(server, monkeypatch):
    """Springs and targets of every lane are one node each (one message a frame), arrows one
    per lane; a frame where nothing moved sends nothing; released hands hide the marks."""
    offsets = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    marks = MarksView(server.scene, offsets)
    sent = []
    api = marks.springs._impl.api
    original = api._queue_scene_message
    monkeypatch.setattr(api, "_queue_scene_message", lambda m: (sent.append(m), original(m)))
    tool = np.array([0.4, 0.1, 0.3])

    def lanes(d, force):
        return [{"tool": tool, "hand_target": tool + d, "f_hand": np.asarray(force, float)}
                for _ in offsets]

    marks.update(lanes(np.array([0.0, 0.05, 0.0]), [0.0, -20.0, 0.0]))
    pts = marks.springs.points
    np.testing.assert_allclose(pts[:, 0], tool + offsets, atol=1e-6)
    np.testing.assert_allclose(pts[:, 1], tool + [0.0, 0.05, 0.0] + offsets, atol=1e-6)
    np.testing.assert_allclose(marks.targets.batched_positions, pts[:, 1])
    assert marks.springs.visible and marks.targets.visible and all(a.visible for a in marks.arrows)
    arrow = marks.arrows[2].points[0]  # the robot feels -f_hand
    np.testing.assert_allclose(arrow[1] - arrow[0], [0.0, 20.0 * FORCE_SCALE, 0.0], atol=1e-6)
    sent.clear()
    marks.update(lanes(np.array([0.0, 0.05, 0.0]), [0.0, -20.0, 0.0]))
    assert sent == []  # nothing moved
    marks.update(lanes(np.array([0.0, 0.06, 0.0]), [0.0, -24.0, 0.0]))
    assert len(sent) == 2 + len(offsets)
    marks.update([{"tool": tool, "hand_target": None, "f_hand": np.zeros(3)} for _ in offsets])
    assert not marks.springs.visible and not any(a.visible for a in marks.arrows)
