"""``bipgait_sim``: closes the loop on the bipgait node's streamed references in MuJoCo.

Subscribes to the reference stream of a ``bipgait`` node (``reference`` parameter, the
node's namespace, default ``/bipgait``): ``<reference>/joint_states`` (position,
velocity, effort: the feedforward torques), ``<reference>/base_odom`` (the base, for
the initial state and the trunk correction) and ``<reference>/l_foot_wrench`` /
``r_foot_wrench`` (the contact schedule). Each complete sample (the four messages of
one stamp) advances the simulation to its stamp (:class:`bipgait_ros.sim.live.LiveTracker`:
feedforward + joint PD, torque saturation, every contact live), and the simulated
robot is published at once with that stamp, in the same conventions and by the same
builders as the reference: ``~/joint_states`` (measured positions and velocities,
applied efforts), ``~/l_foot_wrench``, ``~/r_foot_wrench`` (the sole F/T sensors) and
``~/base_odom``. A stream that restarts (a new gait) resets the robot to it.

Parameters (read at start): ``reference``, ``kp``, ``kd`` (three values: hip, knee,
ankle), ``trunk_kp``, ``trunk_kd``, ``timestep``, ``solref`` (two values), ``cone``,
``robot_file`` (default the packaged config/bip.yaml; must be the node's).

Run: ``bipgait_sim [--ros-args -p reference:=/bipgait]``.
"""
from __future__ import annotations

import sys

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState

from bipgait_ros.export import ros_convention as rc
from bipgait_ros.model.robot import RobotConfigError, load_robot
from bipgait_ros.ros.streamer import topic_qos_profile
from bipgait_ros.sim.controller import DEFAULT_KD, DEFAULT_KP, DEFAULT_TRUNK, TrackingGains
from bipgait_ros.sim.live import LiveTracker, ReferenceSample
from bipgait_ros.sim.model import ModelSettings, SimSettingsError
from bipgait_ros.sim.simulate import SimSettings

NODE_NAME = "bipgait_sim"
TOPICS = {"joint_states": JointState, "l_foot_wrench": WrenchStamped,
          "r_foot_wrench": WrenchStamped, "base_odom": Odometry}
CONTACT_N = 1.0
"""A reference foot wrench with a normal force above this (N) is a foot in contact."""
PENDING_MAX = 50
"""Incomplete stamps kept (a quarter second at 200 Hz)."""
QUEUE_DEPTH = 400
"""Reference messages queued per topic (2 s at 200 Hz): a node that falls behind (a busy
machine) catches up instead of losing samples."""


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class SimNode(Node):
    """Wires the reference topics to a LiveTracker and its state to the output topics."""

    def __init__(self):
        super().__init__(NODE_NAME)
        m = ModelSettings()
        p = {
            "reference": "/bipgait", "robot_file": "", "kp": list(DEFAULT_KP),
            "kd": list(DEFAULT_KD), "trunk_kp": DEFAULT_TRUNK[0], "trunk_kd": DEFAULT_TRUNK[1],
            "timestep": m.timestep, "solref": list(m.solref), "cone": m.cone,
        }
        for name, default in p.items():
            self.declare_parameter(name, default)
        get = lambda n: self.get_parameter(n).value  # noqa: E731
        robot = load_robot(get("robot_file") or None)
        settings = SimSettings(
            model=ModelSettings(timestep=float(get("timestep")), solref=tuple(get("solref")),
                                cone=get("cone")),
            gains=TrackingGains(kp=tuple(get("kp")), kd=tuple(get("kd")),
                                trunk_kp=float(get("trunk_kp")), trunk_kd=float(get("trunk_kd"))))
        self.tracker = LiveTracker(robot, settings)
        self.pending: dict[int, dict] = {}
        self.last_stamp = -1
        self.published = 0
        self._reported_fall = False
        prefix = get("reference").rstrip("/") + "/"
        for suffix, kind in TOPICS.items():
            qos = topic_qos_profile(suffix)
            qos.depth = QUEUE_DEPTH
            self.create_subscription(kind, prefix + suffix,
                                     lambda msg, s=suffix: self._on_reference(s, msg), qos)
        self.pubs = {s: self.create_publisher(kind, "~/" + s, topic_qos_profile(s))
                     for s, kind in TOPICS.items()}
        self.get_logger().info(f"tracking the stream of {prefix}* in MuJoCo (dt "
                               f"{settings.model.timestep} s, Kp {settings.gains.kp}, Kd "
                               f"{settings.gains.kd})")

    def _on_reference(self, suffix: str, msg) -> None:
        stamp = _stamp_ns(msg)
        if stamp <= self.last_stamp:
            return  # already simulated past it
        self.pending.setdefault(stamp, {})[suffix] = msg
        for s in sorted(k for k, v in self.pending.items() if len(v) == len(TOPICS)):
            self._step(s, self.pending.pop(s))
        while len(self.pending) > PENDING_MAX:
            self.pending.pop(min(self.pending))

    def _step(self, stamp: int, msgs: dict) -> None:
        js, od = msgs["joint_states"], msgs["base_odom"]
        try:
            order = [list(js.name).index(n) for n in rc.JOINT_NAMES]
        except ValueError:
            self.get_logger().warning(f"reference joint_states names {list(js.name)} lack "
                                      f"some of {rc.JOINT_NAMES}; sample ignored",
                                      throttle_duration_sec=5.0)
            return
        pose, twist = od.pose.pose, od.twist.twist
        pitch = 2.0 * np.arctan2(pose.orientation.y, pose.orientation.w)
        ref = ReferenceSample(
            t=stamp * 1e-9,
            position=np.asarray(js.position, dtype=float)[order],
            velocity=np.asarray(js.velocity, dtype=float)[order],
            effort=np.asarray(js.effort, dtype=float)[order],
            base_pose=np.array([pose.position.x, pose.position.z, pitch]),
            base_twist=np.array([twist.linear.x, twist.linear.z, twist.angular.y]),
            contact=tuple(msgs[s].wrench.force.z > CONTACT_N
                          for s in ("l_foot_wrench", "r_foot_wrench")))
        restarts = self.tracker.restarts
        state = self.tracker.track(ref)
        if self.tracker.restarts != restarts:
            self.get_logger().info(f"(re)started from the reference at t = {ref.t:.3f} s "
                                   f"(restart {self.tracker.restarts})")
            self._reported_fall = False
        if self.tracker.fell_at is not None and not self._reported_fall:
            self.get_logger().warning(f"the simulated robot fell at t = {self.tracker.fell_at:.3f} s")
            self._reported_fall = True
        self.last_stamp = stamp
        for suffix, data in (("joint_states", rc.joint_state_msg(state, 0, stamp)),
                             ("l_foot_wrench", rc.wrench_msg(state, 0, stamp, "l")),
                             ("r_foot_wrench", rc.wrench_msg(state, 0, stamp, "r")),
                             ("base_odom", rc.odometry_msg(state, 0, stamp))):
            self.pubs[suffix].publish(rc.fill_message(TOPICS[suffix](), data))
        self.published += 1


def main(args=None) -> int:
    """Console script ``bipgait_sim``. Exits 0 on SIGINT/SIGTERM, 2 on bad settings."""
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = SimNode()
        except (SimSettingsError, RobotConfigError, ValueError, OSError, ImportError) as exc:
            rclpy.logging.get_logger(NODE_NAME).fatal(f"cannot start: {exc}")
            return 2
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
