"""Continuous walking through the node (issue 10): ~/set_speed, ~/cmd_vel, ~/walk_state, the
walk stream and its bag, over loopback DDS with a real node process.

One scenario per module (a node of its own, ``bipgait_walk``): GetGait 0.4 m/s (streamed
looped, as before), then ``~/set_speed`` 0.5 m/s: the walk takes the stream over and the
change comes as the real 0.4 -> 0.5 m/s transition step (solved once per session by the
``walk_steps`` fixture and read by the node from ``<cache_dir>/steps``; the node's
worker process solves nothing). Refusals (out of range, NaN, sideways cmd_vel) follow,
then a stop, whose step cannot be solved within the node's ``walk_solve_timeout_s``
(the stop step has no verified optimum yet, docs/WALKING.md): the node keeps walking
0.5 m/s and says so. ``~/stop_stream`` ends the walk, which the node records as a bag.

What this does not cover, for its cost here: 0.4 -> 0.8 -> 1.3 -> 0.4 -> 0 (each new
transition costs a bounded-step solve of seconds to minutes, the stop is not solved);
starts from rest (a start step took 1138 iterations cold).
"""
from __future__ import annotations

import math
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

NAME = "bipgait_walk"
VENV_BIN = Path(__file__).resolve().parents[2] / ".venv" / "bin"
NS = f"/{NAME}"
RATE = 200.0
STOP_TIMEOUT_S = 12.0
MIN_SPEED = 0.4


class Client:
    """An rclpy node spinning in its own thread: subscriptions kept for the whole scenario."""

    def __init__(self, name="bipgait_walk_test_client"):
        import rclpy
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from bipgait_interfaces.msg import WalkState

        if not rclpy.ok():
            rclpy.init()
        self.node = Node(name)
        self.lock = threading.Lock()
        self.js, self.odom, self.states = [], [], []
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointState, f"{NS}/joint_states", lambda m: self._got(self.js, m), deep)
        self.node.create_subscription(Odometry, f"{NS}/base_odom", lambda m: self._got(self.odom, m), deep)
        self.node.create_subscription(
            WalkState, f"{NS}/walk_state", lambda m: self._got(self.states, m),
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.cmd_vel = self.node.create_publisher(Twist, f"{NS}/cmd_vel", 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _got(self, into, msg):
        with self.lock:
            into.append((time.monotonic(), msg))

    def call(self, srv_type, name, request, timeout=60.0):
        client = self.node.create_client(srv_type, name)
        try:
            assert client.wait_for_service(timeout_sec=30.0), f"{name} did not appear"
            future = client.call_async(request)
            end = time.monotonic() + timeout
            while not future.done():
                assert time.monotonic() < end, f"{name} did not answer within {timeout} s"
                time.sleep(0.01)
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_speed(self, speed, timeout=60.0):
        from bipgait_interfaces.srv import SetSpeed
        return self.call(SetSpeed, f"{NS}/set_speed", SetSpeed.Request(speed=float(speed)), timeout)

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def wait_for(predicate, timeout, what):
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def walked(request, walk_steps, walk_dirs, ros_env, test_tmp_dir, ros_node):
    """Runs the scenario once; returns everything the tests check."""
    from std_srvs.srv import Trigger

    from bipgait_interfaces.srv import GetGait

    conftest = request.config.pluginmanager.get_plugin(str(Path(__file__).resolve().parents[1] / "conftest.py"))
    bags = test_tmp_dir / "walk_bags"
    shutil.rmtree(bags, ignore_errors=True)
    proc = conftest.start_node(ros_env, test_tmp_dir, NAME, [
        "-p", f"cache_dir:={walk_dirs[0]}", "-p", f"formulation:={walk_dirs[1].formulation}",
        "-p", f"bag_dir:={bags}", "-p", f"walk_solve_timeout_s:={STOP_TIMEOUT_S}",
        # prewarm the transitions from 0.4 m/s to its neighbours in range: 0.5 only
        "-p", "walk_prewarm_speeds:=[0.4]", "-p", f"min_speed:={MIN_SPEED}",
        "-p", f"stream_rate_hz:={RATE}"])
    client = Client()
    out = {"proc": proc, "bags": bags}
    try:
        r = client.call(GetGait, f"{NS}/get_gait", GetGait.Request(speed=0.4), timeout=300.0)
        assert r.success, r.message
        wait_for(lambda: len(client.js) > RATE, 30.0, "the 0.4 m/s stream")
        t_call = time.monotonic()
        out["to_05"] = client.set_speed(0.5, timeout=300.0)
        out["to_05_answer_s"] = time.monotonic() - t_call
        start = stamp_ns(out["to_05"].start_stamp)
        wait_for(lambda: client.js and stamp_ns(client.js[-1][1].header.stamp) >= start + 2.0e9, 60.0,
                 "2 s of the new speed")
        first = next(t for t, m in client.js if stamp_ns(m.header.stamp) >= start)
        out["first_sample_s"] = first - t_call
        # the command line's SetSpeed call: 0.5 m/s is walked already
        import subprocess
        out["cli"] = subprocess.run([str(VENV_BIN / "bipgait"), "speed", "--speed", "0.5", "--service",
                                     f"{NS}/set_speed", "--timeout", "60"], env=ros_env, stdin=subprocess.DEVNULL,
                                    capture_output=True, text=True, timeout=120)
        # refusals while walking
        out["refused"] = {v: client.set_speed(v, 20.0) for v in (math.nan, 3.0, -0.5, 0.3)}
        from geometry_msgs.msg import Twist
        n_states = len(client.states)
        twist = Twist()
        twist.linear.x, twist.angular.z = 0.6, 0.3
        client.cmd_vel.publish(twist)
        wait_for(lambda: any("cmd_vel refused" in m.event for _, m in client.states[n_states:]), 20.0,
                 "the sideways cmd_vel refusal")
        twist = Twist()
        twist.linear.x = math.nan
        client.cmd_vel.publish(twist)
        wait_for(lambda: any("finite" in m.event for _, m in client.states[n_states:]), 20.0,
                 "the NaN cmd_vel refusal")
        # a stop whose step is not solved within walk_solve_timeout_s
        t_call = time.monotonic()
        out["stop"] = client.set_speed(0.0, timeout=STOP_TIMEOUT_S + 60.0)
        out["stop_answer_s"] = time.monotonic() - t_call
        time.sleep(1.5)
        out["trigger"] = client.call(Trigger, f"{NS}/stop_stream", Trigger.Request())
        wait_for(lambda: list(bags.glob("walk_*")), 60.0, "the walk's bag")
        time.sleep(0.5)
        with client.lock:
            out["js"] = [m for _, m in client.js]
            out["odom"] = [m for _, m in client.odom]
            out["states"] = [m for _, m in client.states]
        yield out
    finally:
        client.close()
        proc.stop()


def ros_steps(walk_steps):
    """The ROS quantities of the 0.4, 0.5 m/s cycles and the transition (both parities)."""
    from bipgait_ros.export import ros_convention as rc
    from bipgait_ros.gait.steps import Step

    a, b, transition = walk_steps
    return [rc.ros_step_period(s, k) for s in (Step.from_cycle(a), Step.from_cycle(b), transition) for k in (0, 1)]


def test_set_speed_is_answered_with_the_transition_and_when_it_starts(walked, walk_steps):
    assert "prewarm transition 0.40 -> 0.50 m/s: ready" in walked["proc"].output()
    r = walked["to_05"]
    assert r.accepted, r.reason
    assert r.speed == pytest.approx(0.5) and r.start_step > 0 and r.start_time > 0
    assert stamp_ns(r.start_stamp) > 0
    planned = {p.index: p for p in r.planned_steps}
    first = planned[r.start_step]
    assert (first.kind, first.from_speed, first.to_speed, first.committed) == ("transition", 0.4, 0.5, True)
    assert first.duration == pytest.approx(walk_steps[2].step_time)
    assert first.start_time == pytest.approx(r.start_time)
    assert planned[r.start_step + 1].kind == "cycle" and planned[r.start_step + 1].to_speed == 0.5
    print(f"set_speed 0.4 -> 0.5 (transition stored on disk, prewarmed): answered in {walked['to_05_answer_s']:.2f} s, "
          f"first sample of the transition received {walked['first_sample_s']:.2f} s after the call")


def test_stream_is_continuous_across_the_takeover_and_the_transition(walked, walk_steps):
    js = walked["js"]
    stamps = np.array([stamp_ns(m.header.stamp) for m in js])
    assert np.all(np.diff(stamps) > 0), "stamps must strictly increase"
    start = stamp_ns(walked["to_05"].start_stamp)
    assert stamps[0] < start - 1e9 and stamps[-1] > start + 2e9  # before and after the change
    dt = np.diff(stamps) * 1e-9
    assert np.all(np.abs(dt * RATE - np.round(dt * RATE)) < 1e-6)  # on the tick grid
    pos = np.array([m.position for m in js])
    vel = np.array([m.velocity for m in js])
    eff = np.array([m.effort for m in js])
    parts = ros_steps(walk_steps)
    acc = max(np.abs(p.acceleration).max() for p in parts)
    d_eff = max((np.abs(np.diff(p.effort, axis=0)) / np.diff(p.t)[:, None]).max() for p in parts)
    h = dt[:, None]
    assert np.all(np.abs(np.diff(pos, axis=0)) <= h * np.maximum(np.abs(vel[1:]), np.abs(vel[:-1])) + 0.5 * acc * h**2)
    assert np.all(np.abs(np.diff(vel, axis=0)) <= acc * h * 1.01)
    assert np.all(np.abs(np.diff(eff, axis=0)) <= d_eff * h * 1.01)


def test_odometry_is_continuous_and_advances_by_each_steps_length(walked, walk_steps):
    odom = walked["odom"]
    stamps = np.array([stamp_ns(m.header.stamp) for m in odom])
    assert np.all(np.diff(stamps) > 0)
    x = np.array([m.pose.pose.position.x for m in odom])
    z = np.array([m.pose.pose.position.z for m in odom])
    parts = ros_steps(walk_steps)
    vmax = max(np.abs(p.base_rate[:, :2]).max() for p in parts)
    amax = max(np.abs(p.base_accel[:, :2]).max() for p in parts)
    h = np.diff(stamps) * 1e-9
    for coord in (x, z):
        assert np.all(np.abs(np.diff(coord)) <= vmax * h + 0.5 * amax * h**2)
    assert np.all(np.diff(x) > 0)  # the hip walks forward throughout
    # over the whole record the base advanced by the lengths of the steps walked
    assert x[-1] - x[0] > 2.0 * walk_steps[0].cycle.step_length


def test_walk_state_reports_phases_steps_and_the_planned_transition(walked, walk_steps):
    states = walked["states"]
    r = walked["to_05"]
    switches = [m for m in states if m.phase]
    assert {m.phase for m in switches} == {"DS", "SS"}
    assert any(m.step_kind == "transition" and m.step_index == r.start_step and
               m.current_speed == pytest.approx(walk_steps[2].speed) for m in switches)
    assert any(m.step_kind == "cycle" and m.step_index > r.start_step and m.current_speed == pytest.approx(0.5, abs=1e-3)
               for m in switches)
    indices = [m.step_index for m in switches]
    assert indices == sorted(indices)  # steps only go forward
    stamps = [stamp_ns(m.stamp) for m in switches]
    assert stamps == sorted(stamps)
    planned = [m for m in states if any(p.kind == "transition" and p.index == r.start_step for p in m.planned_steps)]
    assert planned and planned[0].target_speed == pytest.approx(0.5)


def test_bad_speeds_and_sideways_cmd_vel_are_refused_with_what_is_valid(walked):
    for v, r in walked["refused"].items():
        assert not r.accepted and r.start_step == -1, (v, r.reason)
        assert ("finite" in r.reason) if math.isnan(v) else ("out of range" in r.reason and
                                                              f"give 0 (stop) or a speed in [{MIN_SPEED}, 2.0] m/s" in r.reason)
    events = [m.event for m in walked["states"]]
    assert any("linear.x" in e and "angular.z = 0.3" in e for e in events)
    assert "cmd_vel refused" in walked["proc"].output()


def test_a_stop_that_cannot_be_solved_in_time_keeps_the_current_gait(walked):
    r = walked["stop"]
    assert not r.accepted
    assert "keeping 0.50 m/s" in r.reason and f"not solved within {STOP_TIMEOUT_S:g} s" in r.reason
    assert walked["stop_answer_s"] >= STOP_TIMEOUT_S - 0.5
    # after the answer the stream still walks 0.5 m/s cycles
    last = [m for m in walked["states"] if m.phase][-1]
    assert last.step_kind == "cycle" and last.current_speed == pytest.approx(0.5, abs=1e-3)


def test_the_walk_bag_reads_back_with_rosbags_and_equals_the_stream(walked):
    from rosbags.highlevel import AnyReader

    (bag,) = list(walked["bags"].glob("walk_*"))
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == f"{NS}/joint_states"]
        recorded = {}
        for c, ts, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, c.msgtype)
            assert ts == stamp_ns(m.header.stamp)
            recorded[ts] = (np.array(m.position), np.array(m.velocity), np.array(m.effort))
    streamed = {stamp_ns(m.header.stamp): (np.array(m.position), np.array(m.velocity), np.array(m.effort))
                for m in walked["js"]}
    common = sorted(set(recorded) & set(streamed))
    # every sample streamed is in the bag (the bag runs from the walk's time 0, before the
    # takeover, to the last sample streamed)
    assert len(common) == len(streamed)
    for ts in common:
        for a, b in zip(recorded[ts], streamed[ts]):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_bipgait_replay_plays_the_walk_bag_back(walked, venv_bin, ros_env):
    """`bipgait replay` republishes the walk bag on the node's topics, stamps as recorded
    (run after the scenario's node has stopped, so the replay is the only publisher)."""
    import subprocess

    walked["proc"].stop()
    (bag,) = list(walked["bags"].glob("walk_*"))
    client = Client("bipgait_walk_replay_client")
    try:
        time.sleep(1.0)
        proc = subprocess.run([str(venv_bin / "bipgait"), "replay", str(bag), "--rate", "4"], env=ros_env,
                              stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        time.sleep(1.0)
        with client.lock:
            replayed = [stamp_ns(m.header.stamp) for _, m in client.js]
    finally:
        client.close()
    streamed = {stamp_ns(m.header.stamp) for m in walked["js"]}
    assert len(replayed) > 0.9 * len(streamed) and streamed & set(replayed)
    assert np.all(np.diff(replayed) > 0)


def test_bipgait_speed_calls_set_speed_from_the_command_line(walked):
    cli = walked["cli"]
    assert cli.returncode == 0, cli.stdout + cli.stderr
    assert "accepted: true" in cli.stdout and "walking at 0.50 m/s already" in cli.stdout
    assert "planned: step" in cli.stdout and "cycle 0.5 -> 0.5 m/s" in cli.stdout
