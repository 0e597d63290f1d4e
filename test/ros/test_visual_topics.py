"""The node's visual topics over DDS on loopback: ~/robot_description and /tf_static
latched from start-up, /tf complete and consistent with the odometry at the stream
rate, ~/markers present at the bags' stride."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

NS = "/bipgait"
SOLVE_TIMEOUT = 900.0


def _latched(ros_node, msg_type, topic, seconds=20.0):
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = ros_node.create_subscription(msg_type, topic, got.append, qos)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not got:
            rclpy.spin_once(ros_node, timeout_sec=0.05)
    finally:
        ros_node.destroy_subscription(sub)
    return got


def test_robot_description_and_static_frames_are_latched(bipgait_node, ros_node):
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    from bipgait_ros.export.urdf import urdf_xml
    from bipgait_ros.model.robot import load_robot

    (desc,) = _latched(ros_node, String, f"{NS}/robot_description")
    assert desc.data == urdf_xml(load_robot())
    static = _latched(ros_node, TFMessage, "/tf_static")
    assert static, "nothing latched on /tf_static"
    assert {t.child_frame_id: t.header.frame_id for t in static[-1].transforms} == {
        "l_sole": "l_foot", "r_sole": "r_foot", "l_heel": "l_sole", "l_toe": "l_sole",
        "r_heel": "r_sole", "r_toe": "r_sole"}


def test_streamed_tf_and_markers(call_get_gait, ros_node):
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray

    from bipgait_ros.export.scene import MARKERS_PER_MESSAGE, marker_stride, pitch_matrix
    from bipgait_ros.export.urdf import robot_tree
    from bipgait_ros.model.robot import load_robot

    # stream_on_success (the default): serving the gait streams it
    response = call_get_gait(0.4, timeout=SOLVE_TIMEOUT)
    assert response.success, response.message
    got = {"tf": [], "od": [], "mk": []}
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    subs = [ros_node.create_subscription(t, name, lambda m, k=k: got[k].append(m), qos)
            for k, t, name in (("tf", TFMessage, "/tf"), ("od", Odometry, f"{NS}/base_odom"),
                               ("mk", MarkerArray, f"{NS}/markers"))]
    try:
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            rclpy.spin_once(ros_node, timeout_sec=0.05)
    finally:
        for s in subs:
            ros_node.destroy_subscription(s)
    static = _latched(ros_node, TFMessage, "/tf_static")[-1]
    robot = load_robot()
    frames = set(robot_tree(robot).frames)
    stamp = lambda h: h.stamp.sec * 10**9 + h.stamp.nanosec  # noqa: E731
    odom = {stamp(m.header): m.pose.pose for m in got["od"]}
    # /tf is global: keep this node's messages, those stamped like its odometry (other
    # nodes of the test session may publish on /tf too)
    ours = [m for m in got["tf"] if stamp(m.transforms[0].header) in odom]
    assert len(ours) > 200, f"{len(ours)} /tf messages of the node in 3 s at 200 Hz"
    ground = []
    for msg in ours:
        edges = {t.child_frame_id: t for t in list(msg.transforms) + list(static.transforms)}
        assert set(edges) | {"odom"} == frames
        (t_ns,) = {stamp(t.header) for t in msg.transforms}
        base, pose = edges["base_link"].transform, odom[t_ns]   # the same sample: the same pose
        assert (base.translation.x, base.translation.z, base.rotation.y, base.rotation.w) == (
            pose.position.x, pose.position.z, pose.orientation.y, pose.orientation.w)

        def origin(frame):
            if frame == "odom":
                return np.eye(3), np.zeros(3)
            tf = edges[frame]
            r_p, p_p = origin(tf.header.frame_id)
            tr, rot = tf.transform.translation, tf.transform.rotation
            return (r_p @ pitch_matrix(2.0 * math.atan2(rot.y, rot.w)),
                    p_p + r_p @ np.array([tr.x, tr.y, tr.z]))

        # some heel or toe is on the ground at every instant of a walking gait
        ground.append(min(origin(f)[1][2] for f in ("l_heel", "l_toe", "r_heel", "r_toe")))
    # within 10 um: the stream interpolates the cycle's grid (T / (N - 1), not exactly
    # 1 ms) linearly (docs/ROS_CONVENTIONS.md); measured 2 um at 0.4 m/s
    assert np.max(np.abs(ground)) < 1e-5
    stride = marker_stride(200.0)
    # one markers message per `stride` odometry messages, give or take the subscriptions'
    # discovery, which does not match all three topics at the same instant
    assert len(got["mk"]) == pytest.approx(len(got["od"]) / stride, rel=0.1)
    tf_stamps = sorted({stamp(m.transforms[0].header) for m in ours})
    for markers in got["mk"]:
        assert len(markers.markers) == MARKERS_PER_MESSAGE
        (m_ns,) = {stamp(m.header) for m in markers.markers}
        assert m_ns in tf_stamps or m_ns < tf_stamps[0] or m_ns > tf_stamps[-1]
