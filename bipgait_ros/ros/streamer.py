"""Streams a gait period as time-indexed references: joint states, foot wrenches, base
odometry (looping, base advancing), and latches the whole period as a JointTrajectory.

A sleep-to-deadline loop in its own thread (STACK.md: an rclpy timer at 1 kHz reached
only 965-997 Hz): sample k is due at ``start + k / rate`` on the monotonic clock and
stamped ``stream start + k / rate`` (ROS clock), the same times as the bag records
(:func:`~bipgait_ros.export.ros_convention.stream_times`). Samples are interpolated in
batches with :func:`~bipgait_ros.export.ros_convention.sample`. The four messages are
built ONCE per stream by the export module's builders (:class:`StreamMessages`); each
tick only copies the sample's varying fields into them (plain floats, no dicts) and
sets the one header stamp they share, so the stream carries exactly the builders'
(the bag's) values at a few microseconds per tick. A tick that is late is published at
once (the stamps stay continuous); samples more than :data:`MAX_LAG_S` overdue are
skipped instead of burst-published (counted in ``skipped``).
QoS as recorded in the bags (``export.bag.topic_qos``).
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from bipgait_ros.export import ros_convention as rc
from bipgait_ros.export.bag import STREAM_TOPICS, topic_qos
from bipgait_ros.ros import scene_messages

BATCH_S = 0.1
"""Seconds of stream interpolated at once (about 0.2 ms of work at 1 kHz)."""
MAX_LAG_S = 0.1
"""A sample overdue by more than this is skipped, not published late."""

TYPES = {"joint_states": JointState, "l_foot_wrench": WrenchStamped,
         "r_foot_wrench": WrenchStamped, "base_odom": Odometry, "trajectory": JointTrajectory,
         **scene_messages.TYPES}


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


class StreamMessages:
    """The JointState, the two WrenchStamped and the Odometry of one stream.

    Built once by the export builders (names, frames, covariances, constant zeros as
    ``export.ros_convention`` makes them); :meth:`load` takes a batch of samples
    (:func:`~bipgait_ros.export.ros_convention.sample`) as Python floats and :meth:`set`
    copies sample i into the messages in place: the same values the builders would give
    for that sample (``joint_state_msg``, ``wrench_msg``, ``odometry_msg``). The four
    headers share one ``Time``, so a stamp is two assignments.
    """

    def __init__(self, period):
        first = rc.sample(period, [0.0], loop=True)
        self.joint_state = rc.fill_message(JointState(), rc.joint_state_msg(first, 0, 0))
        self.l_wrench = rc.fill_message(WrenchStamped(), rc.wrench_msg(first, 0, 0, "l"))
        self.r_wrench = rc.fill_message(WrenchStamped(), rc.wrench_msg(first, 0, 0, "r"))
        self.odometry = rc.fill_message(Odometry(), rc.odometry_msg(first, 0, 0))
        self.stamp = Time()
        for m in self.messages:
            m.header.stamp = self.stamp
        self._lf, self._lt = self.l_wrench.wrench.force, self.l_wrench.wrench.torque
        self._rf, self._rt = self.r_wrench.wrench.force, self.r_wrench.wrench.torque
        pose = self.odometry.pose.pose
        self._pos, self._ori = pose.position, pose.orientation
        self._lin = self.odometry.twist.twist.linear
        self._ang = self.odometry.twist.twist.angular
        self._rows = None

    @property
    def messages(self) -> tuple:
        """In :data:`~bipgait_ros.export.bag.STREAM_TOPICS` order."""
        return (self.joint_state, self.l_wrench, self.r_wrench, self.odometry)

    def load(self, batch) -> None:
        """Take a sampled batch (a RosPeriod from ``rc.sample``)."""
        self._rows = (batch.position.tolist(), batch.velocity.tolist(), batch.effort.tolist(),
                      batch.l_wrench.tolist(), batch.r_wrench.tolist(),
                      batch.base_pose.tolist(), batch.base_twist.tolist())

    def set(self, i: int, stamp_ns: int) -> None:
        """Sample i of the loaded batch, stamped ``stamp_ns`` (ROS clock, ns >= 0)."""
        pos, vel, eff, lw, rw, pose, tw = self._rows
        st = self.stamp
        st.sec, st.nanosec = divmod(stamp_ns, 1_000_000_000)
        js = self.joint_state
        js.position, js.velocity, js.effort = pos[i], vel[i], eff[i]
        w = lw[i]
        f, t = self._lf, self._lt
        f.x, f.y, f.z, t.x, t.y, t.z = w
        w = rw[i]
        f, t = self._rf, self._rt
        f.x, f.y, f.z, t.x, t.y, t.z = w
        x, z, pitch = pose[i]
        p, o = self._pos, self._ori
        p.x, p.z = x, z
        o.y, o.w = math.sin(0.5 * pitch), math.cos(0.5 * pitch)
        w = tw[i]
        a, b = self._lin, self._ang
        a.x, a.y, a.z, b.x, b.y, b.z = w


class GaitStreamer:
    """Publishes on ``~/joint_states``, ``~/l_foot_wrench``, ``~/r_foot_wrench``,
    ``~/base_odom``, ``/tf``, ``~/markers`` and (latched) ``~/trajectory``,
    ``~/robot_description``, ``/tf_static`` of ``node`` (``ros/scene_messages.py``)."""

    def __init__(self, node, rate_hz: float, prefix: str = "~/"):
        self.node = node
        self.rate_hz = float(rate_hz)
        self.pubs = {s: node.create_publisher(TYPES[s], s if s.startswith("/") else prefix + s,
                                              topic_qos_profile(s))
                     for s in TYPES}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.period = None
        self.published = 0
        self.skipped = 0
        self.late_max_s = 0.0

    @property
    def streaming(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def describe(self, robot) -> None:
        """Latch ``robot``'s URDF on ``~/robot_description`` and its fixed frames on
        ``/tf_static`` (transient local, as robot_state_publisher does)."""
        for suffix, msg in scene_messages.latched(robot).items():
            self.pubs[suffix].publish(msg)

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
        msgs = StreamMessages(period)
        scene = scene_messages.SceneMessages(period, rate_hz)
        js, lw, rw, od = msgs.messages
        js_pub, lw_pub, rw_pub, od_pub = (self.pubs[s] for s in STREAM_TOPICS)
        batch_n = max(1, int(round(BATCH_S * rate_hz)))
        monotonic, sleep = time.monotonic, time.sleep
        self.published = 0
        self.skipped = 0
        self.late_max_s = 0.0
        start_ns = self.node.get_clock().now().nanoseconds
        t0 = monotonic()
        k = 0            # sample index: due at t0 + k / rate, stamped start + k / rate
        kb, kb_end = 0, 0  # the loaded batch holds samples kb .. kb_end - 1
        stamps = []
        while not stop.is_set():
            if k >= kb_end:
                kb, kb_end = k, k + batch_n
                batch = rc.sample(period, np.arange(kb, kb_end) / rate_hz, loop=True)
                msgs.load(batch)
                scene.load(batch)
                stamps = [start_ns + int(round(t * 1e9)) for t in batch.t.tolist()]
            delay = t0 + k / rate_hz - monotonic()
            if delay > 0.05:
                if stop.wait(delay):
                    return
            elif delay > 0:
                sleep(delay)
            else:
                self.late_max_s = max(self.late_max_s, -delay)
                if -delay > MAX_LAG_S:  # skip the stale samples, resume with the one due now
                    n = int(-delay * rate_hz)
                    self.skipped += n
                    k += n
                    continue
            msgs.set(k - kb, stamps[k - kb])
            js_pub.publish(js)
            lw_pub.publish(lw)
            rw_pub.publish(rw)
            od_pub.publish(od)
            for suffix, msg in scene.tick(k, k - kb, stamps[k - kb]):
                self.pubs[suffix].publish(msg)
            self.published += 1
            k += 1
