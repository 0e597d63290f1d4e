"""Streams a gait period as time-indexed references: joint states, foot wrenches, base
odometry (looping, base advancing), and latches the whole period as a JointTrajectory.

A sleep-to-deadline loop in its own thread (STACK.md: an rclpy timer at 1 kHz reached
only 965-997 Hz): sample k is due at ``start + k / rate`` on the monotonic clock and
stamped ``stream start + k / rate`` (ROS clock), the same times as the bag records
(:func:`~bipgait_ros.export.ros_convention.stream_times`). Samples are interpolated in
batches with :func:`~bipgait_ros.export.ros_convention.sample` and each message is built
by the export module's builders, so the stream and the bag carry the same values.
QoS as recorded in the bags (``export.bag.topic_qos``).
"""
from __future__ import annotations

import threading
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from bipgait_ros.export import ros_convention as rc
from bipgait_ros.export.bag import STREAM_TOPICS, topic_qos

BATCH_S = 0.5
"""Seconds of stream interpolated at once."""

TYPES = {"joint_states": JointState, "l_foot_wrench": WrenchStamped,
         "r_foot_wrench": WrenchStamped, "base_odom": Odometry, "trajectory": JointTrajectory}


def qos_from_profile(profile: dict) -> QoSProfile:
    """rclpy QoS of a rosbag2 offered-QoS dict (reliability, durability, depth)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=int(profile["depth"]),
        reliability=(ReliabilityPolicy.RELIABLE if profile["reliability"] == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if profile["durability"] == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def topic_qos_profile(suffix: str) -> QoSProfile:
    return qos_from_profile(topic_qos(suffix))


class GaitStreamer:
    """Publishes on ``~/joint_states``, ``~/l_foot_wrench``, ``~/r_foot_wrench``,
    ``~/base_odom`` and (latched) ``~/trajectory`` of ``node``."""

    def __init__(self, node, rate_hz: float, prefix: str = "~/"):
        self.node = node
        self.rate_hz = float(rate_hz)
        self.pubs = {s: node.create_publisher(TYPES[s], prefix + s, topic_qos_profile(s))
                     for s in TYPES}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.period = None
        self.published = 0
        self.late_max_s = 0.0

    @property
    def streaming(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def latch(self, trajectory_msg) -> None:
        """Publish the whole period once on the transient-local ``~/trajectory``."""
        self.pubs["trajectory"].publish(trajectory_msg)

    def play(self, period, trajectory_msg=None, rate_hz: float | None = None) -> None:
        """(Re)start streaming ``period`` from its start; latch its trajectory."""
        self.stop()
        if trajectory_msg is not None:
            self.latch(trajectory_msg)
        with self._lock:
            if rate_hz is not None:
                self.rate_hz = float(rate_hz)
            self.period = period
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._run, args=(period, self.rate_hz, self._stop),
                                            name="bipgait-stream", daemon=True)
            self._thread.start()

    def stop(self) -> bool:
        """Stop streaming; True if it was streaming."""
        with self._lock:
            thread, self._thread = self._thread, None
            self._stop.set()
        if thread is not None:
            thread.join(timeout=2.0)
            return True
        return False

    def _run(self, period, rate_hz: float, stop: threading.Event) -> None:
        try:
            self._loop(period, rate_hz, stop)
        except Exception as exc:  # noqa: BLE001 - e.g. the context shut down under us
            if not stop.is_set() and self.node.context.ok():
                self.node.get_logger().error(f"streaming stopped: {exc!r}")

    def _loop(self, period, rate_hz: float, stop: threading.Event) -> None:
        start_ns = self.node.get_clock().now().nanoseconds
        t0 = time.monotonic()
        pubs = [self.pubs[s] for s in STREAM_TOPICS]
        js_pub, lw_pub, rw_pub, od_pub = pubs
        batch_n = max(1, int(round(BATCH_S * rate_hz)))
        k = 0
        self.published = 0
        self.late_max_s = 0.0
        while not stop.is_set():
            ks = np.arange(k, k + batch_n)
            batch = rc.sample(period, ks / rate_hz, loop=True)
            for i in range(batch_n):
                due = t0 + (k + i) / rate_hz
                delay = due - time.monotonic()
                if delay > 0.05:
                    if stop.wait(delay):
                        return
                elif delay > 0:
                    time.sleep(delay)
                else:
                    self.late_max_s = max(self.late_max_s, -delay)
                stamp = start_ns + int(round(float(batch.t[i]) * 1e9))
                js_pub.publish(rc.fill_message(JointState(), rc.joint_state_msg(batch, i, stamp)))
                lw_pub.publish(rc.fill_message(WrenchStamped(), rc.wrench_msg(batch, i, stamp, "l")))
                rw_pub.publish(rc.fill_message(WrenchStamped(), rc.wrench_msg(batch, i, stamp, "r")))
                od_pub.publish(rc.fill_message(Odometry(), rc.odometry_msg(batch, i, stamp)))
                self.published += 1
            k += batch_n
            if stop.is_set():
                return
