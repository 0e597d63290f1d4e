"""What a 3D view needs to show the robot walking: TF and markers, without rclpy.

Built from a sampled :class:`~bipgait_ros.export.ros_convention.RosPeriod` (one sample
index at a time, like ``joint_state_msg``) as plain dicts in the messages' own layout,
so that the bag writer and the node's streamer publish the same content:

* :func:`robot_description_msg` (std_msgs/String, latched): the URDF
  (:func:`urdf.urdf_xml`) of the period's robot.
* :meth:`Scene.tf_msg` (tf2_msgs/TFMessage on ``/tf``): ``odom -> base_link`` from the
  base pose (the same pose as the odometry) and the six pitch joints
  (``base_link -> l_thigh -> l_shin -> l_foot``, the same for r_), each a pitch about
  +y at the joint's origin of the URDF (:func:`urdf.robot_tree`).
* :meth:`Scene.tf_static_msg` (on ``/tf_static``, latched): the fixed frames
  ``l_foot -> l_sole -> l_heel, l_toe`` and the same for r_.
* :meth:`Scene.markers_msg` (visualization_msgs/MarkerArray, with every
  :func:`marker_stride`-th stream sample), every marker in ``odom``
  (:data:`MARKER_NAMESPACES`):

  - ``stick``: the trunk and both legs as line strips (hip, knee, ankle, heel, toe,
    ankle), left red, right blue;
  - ``ground_force``: one arrow per heel and toe (ids :data:`CONTACT_POINTS`), from the
    point along the ground's force, :data:`ARROW_M_PER_WEIGHT` m per robot weight; a
    point without force (below 1 N) gets a DELETE of its arrow;
  - ``virtual_obstacle``: the arc of eq. (35) over the current step, the swing foot's
    clearance envelope;
  - ``com``: the whole-body centre of mass (sphere) and its ground projection (disc).

Heel and toe forces come back from the foot wrench (the only force data of a ROS
period): in the sole frame the normal components are the exact solution of
f_z = f_heel + f_toe, tau_y = heel_back f_heel - toe_forward f_toe (the model's
contacts are the heel and the toe only); the tangential force along the sole is shared
in proportion to the normal ones (exact in double support, where each foot touches at
one point; in single support the model lumps it at the heel).
"""
from __future__ import annotations

import math

import numpy as np

from bipgait_ros.export.ros_convention import (BASE_FRAME, JOINT_NAMES, ODOM_FRAME, RosPeriod,
                                               time_msg)
from bipgait_ros.export.urdf import COLOURS, RobotTree, robot_tree, urdf_xml
from bipgait_ros.gait.phases import obstacle_height
from bipgait_ros.model.robot import RobotParams

ARROW_M_PER_WEIGHT = 0.4
"""Force arrow length (m) for a force equal to the robot's weight (markers, animation)."""
MIN_ARROW_FORCE = 1.0
"""Forces below this (N) draw no arrow (a foot in the air)."""
MARKER_RATE_HZ = 25.0
"""About how often markers are sent: every :func:`marker_stride` stream samples."""
MARKER_NAMESPACES = ("stick", "ground_force", "virtual_obstacle", "com")
CONTACT_POINTS = ("l_heel", "l_toe", "r_heel", "r_toe")
"""Frames of the force arrows, in the order of their marker ids."""
MARKERS_PER_MESSAGE = 3 + len(CONTACT_POINTS) + 1 + 2
# visualization_msgs/Marker constants
ARROW, SPHERE, CYLINDER, LINE_STRIP = 0, 2, 3, 4
ADD, DELETE = 0, 2
FORCE_RGBA = (0.17, 0.63, 0.17, 1.0)
OBSTACLE_RGBA = (1.0, 0.5, 0.05, 0.9)
COM_RGBA = (0.95, 0.8, 0.1, 1.0)
SHOULDER_FRAME = "shoulder"     # the trunk's top, for the stick figure only (no TF frame)


def marker_stride(rate_hz: float) -> int:
    """Markers go with every n-th stream sample (n >= 1), about MARKER_RATE_HZ: a 3D view
    needs no more, and a MarkerArray costs a millisecond to build where TF costs
    microseconds. Streams and bags use the same samples (k % n == 0)."""
    return max(1, int(round(float(rate_hz) / MARKER_RATE_HZ)))


def pitch_matrix(theta: float) -> np.ndarray:
    """R_y(theta): a positive pitch turns +z toward +x."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _quat_y(theta: float) -> dict:
    return {"x": 0.0, "y": math.sin(0.5 * theta), "z": 0.0, "w": math.cos(0.5 * theta)}


def _vec3(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _rgba(c) -> dict:
    return {"r": float(c[0]), "g": float(c[1]), "b": float(c[2]), "a": float(c[3])}


def _transform(stamp: dict, parent: str, child: str, xyz, pitch: float) -> dict:
    return {"header": {"stamp": stamp, "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": _vec3(xyz), "rotation": _quat_y(pitch)}}


class Scene:
    """TF and marker contents of one robot (constant data, like Pinocchio's Model)."""

    def __init__(self, robot: RobotParams, tree: RobotTree | None = None):
        self.robot = robot
        self.tree = tree or robot_tree(robot)
        self.moving = tuple(j for j in self.tree.joints if j.kind == "revolute")
        self.fixed = tuple(j for j in self.tree.joints if j.kind == "fixed")
        self.inertial = tuple(link for link in self.tree.links if link.has_inertia)
        self.total_mass = sum(link.mass for link in self.inertial)

    # -- kinematics of the tree ----------------------------------------------------
    def frame_poses(self, period: RosPeriod, i: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """(R, p) in odom of every frame of the tree at sample i: odom -> base_link from
        the base pose, then each joint's origin and pitch, in the tree's order."""
        x, z, pitch = (float(v) for v in period.base_pose[i])
        angles = dict(zip(period.joint_names, (float(v) for v in period.position[i])))
        poses = {ODOM_FRAME: (np.eye(3), np.zeros(3)),
                 BASE_FRAME: (pitch_matrix(pitch), np.array([x, 0.0, z]))}
        for joint in self.tree.joints:
            if joint.kind == "planar":
                continue
            r_parent, p_parent = poses[joint.parent]
            rotation = pitch_matrix(angles[joint.name]) if joint.kind == "revolute" else np.eye(3)
            poses[joint.child] = (r_parent @ rotation, p_parent + r_parent @ np.asarray(joint.xyz))
        r_base, p_base = poses[BASE_FRAME]
        poses[SHOULDER_FRAME] = (r_base, p_base + r_base @ np.array([0.0, 0.0, self.robot.trunk.length]))
        return poses

    def centre_of_mass(self, poses) -> np.ndarray:
        total = sum(link.mass * (poses[link.name][1] + poses[link.name][0] @ np.asarray(link.com))
                    for link in self.inertial)
        return total / self.total_mass

    def contact_forces(self, period: RosPeriod, i: int, poses) -> dict[str, np.ndarray]:
        """The ground's force (odom axes, N) at each of :data:`CONTACT_POINTS`, from the
        foot wrenches (see the module docstring)."""
        out = {}
        for side, wrench in (("l", period.l_wrench), ("r", period.r_wrench)):
            heel, toe = split_wrench(wrench[i:i + 1], self.robot)
            r_sole = poses[f"{side}_sole"][0]
            out[f"{side}_heel"] = r_sole @ np.array([heel[0, 0], 0.0, heel[0, 1]])
            out[f"{side}_toe"] = r_sole @ np.array([toe[0, 0], 0.0, toe[0, 1]])
        return out

    # -- messages ------------------------------------------------------------------
    def tf_msg(self, period: RosPeriod, i: int, stamp_ns: int) -> dict:
        """tf2_msgs/TFMessage of sample i: odom -> base_link and the six joints."""
        stamp = time_msg(stamp_ns)
        x, z, pitch = (float(v) for v in period.base_pose[i])
        angles = dict(zip(period.joint_names, (float(v) for v in period.position[i])))
        transforms = [_transform(stamp, ODOM_FRAME, BASE_FRAME, (x, 0.0, z), pitch)]
        transforms += [_transform(stamp, j.parent, j.child, j.xyz, angles[j.name])
                       for j in self.moving]
        return {"transforms": transforms}

    def tf_static_msg(self, stamp_ns: int) -> dict:
        """tf2_msgs/TFMessage of the fixed frames (soles, heels, toes)."""
        stamp = time_msg(stamp_ns)
        return {"transforms": [_transform(stamp, j.parent, j.child, j.xyz, 0.0) for j in self.fixed]}

    def _marker(self, stamp: dict, ns: str, mid: int, kind: int, rgba, scale, *,
                points=(), position=(0.0, 0.0, 0.0), action: int = ADD) -> dict:
        return {
            "header": {"stamp": stamp, "frame_id": ODOM_FRAME},
            "ns": ns, "id": mid, "type": kind, "action": action,
            "pose": {"position": _vec3(position), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "scale": _vec3(scale), "color": _rgba(rgba),
            "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": False,
            "points": [_vec3(p) for p in points],
        }

    def markers_msg(self, period: RosPeriod, i: int, stamp_ns: int) -> dict:
        """visualization_msgs/MarkerArray of sample i (:data:`MARKERS_PER_MESSAGE` markers)."""
        stamp = time_msg(stamp_ns)
        poses = self.frame_poses(period, i)
        at = {name: p for name, (_r, p) in poses.items()}
        markers = [self._marker(stamp, "stick", 0, LINE_STRIP, COLOURS["trunk"], (0.03, 0, 0),
                                points=(at[BASE_FRAME], at[SHOULDER_FRAME]))]
        for mid, side in ((1, "l"), (2, "r")):
            chain = [f"{side}_thigh", f"{side}_shin", f"{side}_foot", f"{side}_heel",
                     f"{side}_toe", f"{side}_foot"]
            markers.append(self._marker(stamp, "stick", mid, LINE_STRIP, COLOURS[side],
                                        (0.025, 0, 0), points=[at[f] for f in chain]))
        forces = self.contact_forces(period, i, poses)
        scale = ARROW_M_PER_WEIGHT / self.robot.weight
        for mid, point in enumerate(CONTACT_POINTS):
            force = forces[point]
            if np.linalg.norm(force) < MIN_ARROW_FORCE:
                markers.append(self._marker(stamp, "ground_force", mid, ARROW, FORCE_RGBA,
                                            (0, 0, 0), action=DELETE))
            else:
                markers.append(self._marker(stamp, "ground_force", mid, ARROW, FORCE_RGBA,
                                            (0.015, 0.035, 0.04),
                                            points=(at[point], at[point] + scale * force)))
        markers.append(self._marker(stamp, "virtual_obstacle", 0, LINE_STRIP, OBSTACLE_RGBA,
                                    (0.01, 0, 0), points=self.obstacle_points(period, i)))
        com = self.centre_of_mass(poses)
        markers.append(self._marker(stamp, "com", 0, SPHERE, COM_RGBA, (0.07, 0.07, 0.07),
                                    position=com))
        markers.append(self._marker(stamp, "com", 1, CYLINDER, COM_RGBA, (0.08, 0.08, 0.004),
                                    position=(com[0], com[1], 0.002)))
        return {"markers": markers}

    def obstacle_points(self, period: RosPeriod, i: int, samples: int = 40) -> np.ndarray:
        """The virtual obstacle (eq. 35) of the step sample i belongs to, in odom: the
        arc from the swing toe's take-off to its heel's landing, shifted by the steps
        walked before it (2 per period of a looping stream, plus the step index)."""
        fg = self.robot.foot_geometry
        l_s = period.step_length
        n_period = math.floor(float(period.t[i]) / period.period + 1e-9)
        offset = (2 * n_period + int(period.step_index[i])) * l_s
        x = np.linspace(fg.sole_length - l_s, l_s, samples)
        y = np.array(obstacle_height(x, l_s, fg.sole_length, self.robot.obstacle_height)).ravel()
        return np.column_stack([x + offset, np.zeros(samples), y])


def robot_description_msg(robot: RobotParams) -> dict:
    """std_msgs/String of the robot's URDF, as robot_state_publisher publishes it."""
    return {"data": urdf_xml(robot)}


# --------------------------------------------------------------------------- inverse
def split_wrench(wrench: np.ndarray, robot: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Heel and toe forces (N, 2) = (along the sole, normal) in the sole frame from sole
    wrenches (N, 6) (see the module docstring): the normal components solve
    f_z = f_heel + f_toe, tau_y = heel_back f_heel - toe_forward f_toe; the tangential
    force is shared in proportion to them."""
    fg = robot.foot_geometry
    w = np.atleast_2d(np.asarray(wrench, dtype=float))
    fx, fz, tau_y = w[:, 0], w[:, 2], w[:, 4]
    heel_z = (tau_y + fg.toe_forward * fz) / fg.sole_length
    toe_z = fz - heel_z
    share = np.divide(heel_z, fz, out=np.full_like(fz, 0.5), where=np.abs(fz) > 1e-9)
    return (np.column_stack([fx * share, heel_z]),
            np.column_stack([fx * (1.0 - share), toe_z]))


def paper_q(base_pose: np.ndarray, position: np.ndarray,
            joint_names=JOINT_NAMES) -> np.ndarray:
    """(N, 9) paper coordinates from ROS base poses (N, 3) = (x, z, pitch) and joint
    positions (N, 6), the legs in physical order: q4..q6 the right leg, q7..q9 the left
    (as ``plots.two_step_period``). Inverts ros_convention: q3 = pi/2 - pitch, a paper
    relative angle = -(ROS position), thigh = hip + q3 - pi, shin = thigh + knee,
    foot = shin + ankle + pi/2."""
    base_pose = np.asarray(base_pose, dtype=float)
    pos = dict(zip(joint_names, np.asarray(position, dtype=float).T))
    q3 = 0.5 * math.pi - base_pose[:, 2]
    cols = [base_pose[:, 0], base_pose[:, 1], q3]
    for side in ("r", "l"):
        thigh = -pos[f"{side}_hip_pitch"] + q3 - math.pi
        shin = thigh - pos[f"{side}_knee_pitch"]
        foot = shin - pos[f"{side}_ankle_pitch"] + 0.5 * math.pi
        cols += [thigh, shin, foot]
    return np.column_stack(cols)


def paper_forces(q: np.ndarray, l_wrench: np.ndarray, r_wrench: np.ndarray,
                 robot: RobotParams) -> np.ndarray:
    """(N, 8) heel and toe forces in paper world axes, ``cycle.FORCE_NAMES`` layout with
    "f1" the right foot and "f2" the left (as :func:`paper_q`), from the sole wrenches
    (split as in the module docstring)."""
    out = np.zeros((q.shape[0], 8))
    for col, foot_col, wrench in ((0, 5, r_wrench), (4, 8, l_wrench)):
        c, s = np.cos(q[:, foot_col]), np.sin(q[:, foot_col])
        for k, force in enumerate(split_wrench(wrench, robot)):
            # sole frame -> paper world: the inverse of ros_convention.sole_wrench's turn
            out[:, col + 2 * k] = c * force[:, 0] - s * force[:, 1]
            out[:, col + 2 * k + 1] = s * force[:, 0] + c * force[:, 1]
    return out


__all__ = ["Scene", "robot_description_msg", "marker_stride", "MARKER_RATE_HZ", "MARKER_NAMESPACES", "CONTACT_POINTS", "MARKERS_PER_MESSAGE",
           "pitch_matrix", "split_wrench", "paper_q", "paper_forces"]
