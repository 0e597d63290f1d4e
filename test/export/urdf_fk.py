"""Forward kinematics of a parsed URDF (urdf_parser_py) and the check that it puts the
heels, toes, knees and ankles where the paper model's kinematics do, at the joint
states and odometry the node serves for a cycle (test_urdf.py, test/gait/test_solve.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bipgait_ros.export.ros_convention import joint_state_msg, odometry_msg, sample, stream_times
from bipgait_ros.model.kinematics import Kinematics


def _rot(rpy):
    """URDF rpy -> rotation matrix (Rz Ry Rx)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_angle(axis, angle):
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def urdf_fk(model, positions: dict, base_xyz, base_pitch) -> dict:
    """Frame origins (odom) of every link of the parsed URDF: a generic URDF forward
    kinematics (origin, then the axis rotation), the planar root set from the base pose
    (a rotation about its normal axis and a translation in its plane)."""
    poses = {model.get_root(): (np.eye(3), np.zeros(3))}
    todo = list(model.joints)
    while todo:
        for joint in list(todo):
            if joint.parent not in poses:
                continue
            r_p, p_p = poses[joint.parent]
            o = joint.origin
            r = r_p @ _rot(o.rpy if o is not None else (0, 0, 0))
            p = p_p + r_p @ np.asarray(o.xyz if o is not None else (0, 0, 0))
            if joint.type == "revolute":
                r = r @ _axis_angle(joint.axis, positions[joint.name])
            elif joint.type == "planar":
                assert np.allclose(np.abs(joint.axis), (0, 1, 0))
                p = p + r @ np.asarray(base_xyz)
                r = r @ _axis_angle(joint.axis, base_pitch)
            else:
                assert joint.type == "fixed", joint.type
            poses[joint.child] = (r, p)
            todo.remove(joint)
    return poses


def check_served_kinematics(model, cycle, period, rate_hz: float = 200.0, every: int = 7) -> int:
    """Assert the URDF's frames at every ``every``-th served sample (two periods at
    ``rate_hz``) are the model's points; return how many samples were checked. A served
    sample is the linear interpolation of the period's (ros_convention.sample), and the
    ROS joint positions and base pose are linear in the paper's q, so the model is
    evaluated at q interpolated linearly at the same instant."""
    kin = Kinematics(cycle.robot)
    times = stream_times(period, rate_hz, 2)
    stream = sample(period, times)
    checked = 0
    for i in range(0, len(times), every):
        js = joint_state_msg(stream, i, 0)
        odom = odometry_msg(stream, i, 0)["pose"]["pose"]
        positions = dict(zip(js["name"], js["position"]))
        pitch = 2.0 * math.atan2(odom["orientation"]["y"], odom["orientation"]["w"])
        base = (odom["position"]["x"], 0.0, odom["position"]["z"])
        poses = urdf_fk(model, positions, base, pitch)
        t = float(times[i])
        n_period, local = divmod(t, period.period)
        step = int(local >= period.step_time - 1e-9)
        t_step = np.asarray(cycle.t) - cycle.t[0]
        q = np.array([np.interp(local - step * period.step_time, t_step, cycle.q[:, j])
                      for j in range(9)])
        shift = (2 * n_period + step) * cycle.step_length
        legs = {"r": 1, "l": 2} if step == 0 else {"r": 2, "l": 1}
        for side, leg in legs.items():
            for frame, point in ((f"{side}_heel", kin.heel(q, leg)), (f"{side}_toe", kin.toe(q, leg)),
                                 (f"{side}_shin", kin.knee(q, leg)), (f"{side}_foot", kin.ankle(q, leg))):
                expected = np.array(point).ravel() + (shift, 0.0)
                got = poses[frame][1]
                assert got[[0, 2]] == pytest.approx(expected, abs=1e-9), (frame, t)
            assert abs(poses[f"{side}_heel"][1][1]) == pytest.approx(0.1)   # display spacing only
        checked += 1
    return checked
