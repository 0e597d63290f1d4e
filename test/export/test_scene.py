"""TF and marker contents (export/scene.py): the TF tree composes to the URDF's
kinematics and the odometry, the fixed frames are the soles, heels and toes, markers
have a constant layout, and the heel/toe forces drawn are the cycle's."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bipgait_ros.export.plots import two_step_period
from bipgait_ros.export.ros_convention import odometry_msg, sample, stream_times
from bipgait_ros.export.scene import (CONTACT_POINTS, MARKERS_PER_MESSAGE, Scene, paper_forces,
                                      paper_q, pitch_matrix)
from bipgait_ros.model.kinematics import Kinematics


@pytest.fixture(scope="module")
def scene(cycle):
    return Scene(cycle.robot)


def _compose(messages) -> dict:
    """Frame -> (R, p) in odom, chaining every TransformStamped of the messages."""
    edges = {}
    for msg in messages:
        for tf in msg["transforms"]:
            tr, rot = tf["transform"]["translation"], tf["transform"]["rotation"]
            assert rot["x"] == rot["z"] == 0.0
            pitch = 2.0 * math.atan2(rot["y"], rot["w"])
            child = tf["child_frame_id"]
            assert child not in edges, f"{child} has two parents"
            edges[child] = (tf["header"]["frame_id"], pitch_matrix(pitch),
                            np.array([tr["x"], tr["y"], tr["z"]]))
    poses = {"odom": (np.eye(3), np.zeros(3))}

    def pose(frame):
        if frame not in poses:
            parent, r, p = edges[frame]
            r_p, p_p = pose(parent)
            poses[frame] = (r_p @ r, p_p + r_p @ p)
        return poses[frame]

    for frame in edges:
        pose(frame)
    return poses


def test_tf_tree_is_complete_and_matches_the_odometry_and_the_model(scene, cycle, period):
    static = scene.tf_static_msg(0)
    assert {tf["child_frame_id"] for tf in static["transforms"]} == {
        "l_sole", "r_sole", "l_heel", "l_toe", "r_heel", "r_toe"}
    kin = Kinematics(cycle.robot)
    for i in (0, 30, 250, 500, 700, 1000):
        poses = _compose([scene.tf_msg(period, i, 123), static])
        assert set(poses) == set(scene.tree.frames)
        odom = odometry_msg(period, i, 123)["pose"]["pose"]
        assert poses["base_link"][1] == pytest.approx(
            [odom["position"]["x"], 0.0, odom["position"]["z"]], abs=1e-12)
        step = int(period.step_index[i])
        k = i - step * (cycle.t.shape[0] - 1)
        legs = {"r": 1, "l": 2} if step == 0 else {"r": 2, "l": 1}
        for side, leg in legs.items():
            shift = np.array([step * cycle.step_length, 0.0])
            for frame, point in ((f"{side}_heel", kin.heel(cycle.q[k], leg)),
                                 (f"{side}_toe", kin.toe(cycle.q[k], leg)),
                                 (f"{side}_sole", kin.sole_origin(cycle.q[k], leg))):
                assert poses[frame][1][[0, 2]] == pytest.approx(np.array(point).ravel() + shift,
                                                                abs=1e-12)
        # the composed chain is the scene's own forward kinematics
        fk = scene.frame_poses(period, i)
        for frame, (r, p) in poses.items():
            assert np.allclose(fk[frame][0], r) and np.allclose(fk[frame][1], p)


def test_markers_have_a_fixed_layout_and_show_the_forces(scene, cycle, period):
    weight = cycle.robot.weight
    for i in (10, 300):
        msg = scene.markers_msg(period, i, 5)
        markers = msg["markers"]
        assert len(markers) == MARKERS_PER_MESSAGE
        assert len({(m["ns"], m["id"]) for m in markers}) == len(markers)
        assert all(m["header"]["frame_id"] == "odom" for m in markers)
        arrows = {CONTACT_POINTS[m["id"]]: m for m in markers if m["ns"] == "ground_force"}
        poses = scene.frame_poses(period, i)
        shown = {name for name, m in arrows.items() if m["action"] == 0}
        for name in shown:
            tail, tip = (np.array([p["x"], p["y"], p["z"]]) for p in arrows[name]["points"])
            assert tail == pytest.approx(poses[name][1])
            assert np.linalg.norm(tip - tail) > 0.4 * 100.0 / weight
        # synthetic forces: right (leg 1) heel always, right toe in SS, left (leg 2) toe in DS
        expected = {"r_heel", "l_toe"} if i < 60 else {"r_heel", "r_toe"}
        assert shown == expected
    ss = scene.markers_msg(period, 300, 5)["markers"]
    heel = next(m for m in ss if m["ns"] == "ground_force" and m["id"] == CONTACT_POINTS.index("r_heel"))
    tail, tip = (np.array([p["x"], p["y"], p["z"]]) for p in heel["points"])
    # 600 N straight up at the flat right heel, 0.4 m per weight
    assert tip - tail == pytest.approx([0.0, 0.0, 0.4 * 600.0 / weight], abs=1e-9)


def test_obstacle_follows_the_steps_and_periods(scene, cycle, period):
    times = stream_times(period, 100.0, 2)
    stream = sample(period, times)
    l_s = cycle.step_length
    sole = cycle.robot.foot_geometry.sole_length
    for i, steps_before in ((0, 0), (60, 1), (110, 2), (160, 3)):
        pts = scene.obstacle_points(stream, i)
        assert pts[0, 0] == pytest.approx(sole - l_s + steps_before * l_s)
        assert pts[-1, 0] == pytest.approx(l_s + steps_before * l_s)
        assert pts[:, 2].max() == pytest.approx(cycle.robot.obstacle_height, rel=1e-2)


def test_paper_q_and_forces_invert_the_ros_conversion(cycle, period):
    two = two_step_period(cycle)
    q = paper_q(period.base_pose, period.position)
    wrapped = (q - two.q + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(wrapped)) < 1e-12
    forces = paper_forces(q, period.l_wrench, period.r_wrench, cycle.robot)
    # the model's force layout is recovered exactly (the synthetic tangential force is
    # on a single-contact foot in DS); the left foot is unloaded in the air
    loaded = _loaded(period)
    expected = two.forces.copy()
    expected[~loaded[:, 0], 0:4] = 0.0
    expected[~loaded[:, 1], 4:8] = 0.0
    assert np.max(np.abs(forces - expected)) < 1e-9


def _loaded(period):
    return np.column_stack([period.r_contact, period.l_contact])
