"""Continuous walking through the node (issue 10) on the default options: ~/set_speed,
~/cmd_vel, ~/walk_state, the walk stream and its bags, over loopback DDS with a real node
process.

One scenario per module, one node of its own (``bipgait_walk``: the default options, a
cache of its own). Its cycles come from the packaged seed table and every step it walks
from the packaged steps (bipgait_ros/data/steps): nothing is solved (checked in its log).

1. GetGait 0.4 m/s (streamed looped, as before), then ``~/set_speed 0.5``: the walk takes
   the stream over and the change comes as the 0.4 -> 0.5 m/s transition (prewarmed by
   ``walk_prewarm_speeds: [0.4]``). ``bipgait speed``, refusals (out of range, NaN,
   sideways cmd_vel), a GetGait answered without replacing the walk. ``~/set_speed 0``:
   the transition 0.5 -> 0.4 m/s and the stop from
   0.4 m/s, then at rest: the stream ends and the walk is recorded as a bag.
2. At rest, ``~/set_speed 0.4``: a new walk whose first step is the start step from the
   rest stance, then 0.4 m/s cycles; ``~/set_speed 0``: the stop step, at rest again.
3. At rest, ``~/set_speed 1.7``: beyond the seed table and the packaged steps, its steps
   are not solved within the node's ``walk_solve_timeout_s``: the node stays at rest and
   says so.

Checked: every junction of the stream (stamps strictly increasing on the tick grid,
joint position, velocity and effort changes between samples within what the walked
steps' own velocities, accelerations and torque rates allow, continuous odometry), the
second walk sample for sample against the test's own walk of the same packaged steps,
``~/walk_state`` (phases, steps, start_step/walking/stop_step, idle at rest), walk 1's
bag already on disk while it walks (a copy read back with recover_bag), both bags (read
with rosbags, equal to the stream), ``bipgait replay``, the node's exit on SIGINT.
"""
from __future__ import annotations

import math
import re
import shutil
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

NAME = "bipgait_walk"
VENV_BIN = Path(__file__).resolve().parents[2] / ".venv" / "bin"
NS = f"/{NAME}"
RATE = 200.0
SOLVE_TIMEOUT_S = 8.0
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

    def last_state(self):
        with self.lock:
            return self.states[-1][1] if self.states else None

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


def _command_and_walk_2_s(client, out, key, speed):
    """~/set_speed ``speed`` (answer and its time in ``out``), then wait until 2 s of the
    new speed have streamed; returns (the call's time, the new speed's first stamp)."""
    t_call = time.monotonic()
    out[key] = client.set_speed(speed, timeout=120.0)
    out[f"{key}_answer_s"] = time.monotonic() - t_call
    assert out[key].accepted, out[key].reason
    start = stamp_ns(out[key].start_stamp)
    wait_for(lambda: client.js and stamp_ns(client.js[-1][1].header.stamp) >= start + 2.0e9, 60.0,
             f"2 s of {speed} m/s")
    return t_call, start


def _stop_and_wait_for_rest(client, out, key, bags, n_bags):
    """~/set_speed 0 while walking; returns when the walk is at rest and recorded."""
    t_call = time.monotonic()
    out[key] = client.set_speed(0.0, timeout=60.0)
    out[f"{key}_answer_s"] = time.monotonic() - t_call
    assert out[key].accepted, out[key].reason
    wait_for(lambda: (m := client.last_state()) is not None and m.state == "idle", 30.0, "the walk at rest")
    wait_for(lambda: len(list(bags.glob("walk_*"))) >= n_bags, 60.0, "the walk's bag")


def start_walk_node(request, ros_env, test_tmp_dir, label: str, params: list):
    """The node ``NAME`` on the default options with a cache and an empty bag directory of
    its own (``<label>_cache``, ``<label>_bags``) and ``params``; (its process, the bags)."""
    conftest = request.config.pluginmanager.get_plugin(str(Path(__file__).resolve().parents[1] / "conftest.py"))
    bags = test_tmp_dir / f"{label}_bags"
    shutil.rmtree(bags, ignore_errors=True)
    proc = conftest.start_node(ros_env, test_tmp_dir, NAME, [
        "-p", f"cache_dir:={test_tmp_dir / f'{label}_cache'}", "-p", f"bag_dir:={bags}", *params],
        walk_worker=True)
    return proc, bags


@pytest.fixture(scope="module")
def walked(request, ros_env, test_tmp_dir, ros_node):
    """Runs the scenario once; returns everything the tests check."""
    from geometry_msgs.msg import Twist

    from bipgait_interfaces.srv import GetGait

    proc, bags = start_walk_node(request, ros_env, test_tmp_dir, "walk", [
        "-p", f"walk_solve_timeout_s:={SOLVE_TIMEOUT_S}",
        # prewarm the transitions from 0.4 m/s to its neighbours in range: 0.5 only
        "-p", "walk_prewarm_speeds:=[0.4]", "-p", f"min_speed:={MIN_SPEED}",
        "-p", f"stream_rate_hz:={RATE}"])
    client = None
    out = {"proc": proc, "bags": bags}
    try:
        # the test's own packaged steps, read while the node starts (both take seconds)
        request.getfixturevalue("walked_steps")
        client = Client()
        # walk 1: a GetGait stream taken over, 0.4 -> 0.5 m/s, then stopped through the node
        r = client.call(GetGait, f"{NS}/get_gait", GetGait.Request(speed=0.4), timeout=300.0)
        assert r.success, r.message
        wait_for(lambda: len(client.js) > RATE, 30.0, "the 0.4 m/s stream")
        # the prewarmed transition ready (its worker's start-up and NLP build: seconds)
        wait_for(lambda: "prewarm transition 0.40 -> 0.50 m/s: ready" in proc.output(), 120.0, "the prewarm")
        t_call, start = _command_and_walk_2_s(client, out, "to_05", 0.5)
        first = next(t for t, m in client.js if stamp_ns(m.header.stamp) >= start)
        out["first_sample_s"] = first - t_call
        # the walk's bag is being written while it streams: a copy of it as it is now
        (partial,) = list(bags.glob(".walk_*.partial/*.mcap"))
        out["finished_then"] = sorted(p.name for p in bags.glob("walk_*"))
        with client.lock:
            out["streamed_then"] = stamp_ns(client.js[-1][1].header.stamp)
        out["partial"] = shutil.copy(partial, test_tmp_dir / "walk_partial_copy.mcap")
        # the command line's SetSpeed call: 0.5 m/s is walked already
        out["cli"] = subprocess.run([str(VENV_BIN / "bipgait"), "speed", "--speed", "0.5", "--service",
                                     f"{NS}/set_speed", "--timeout", "60"], env=ros_env, stdin=subprocess.DEVNULL,
                                    capture_output=True, text=True, timeout=120)
        # a GetGait while walking (stream_on_success): answered, the walk goes on unbroken
        out["get_gait_walking"] = client.call(GetGait, f"{NS}/get_gait", GetGait.Request(speed=0.4),
                                              timeout=120.0)
        # refusals while walking
        out["refused"] = {v: client.set_speed(v, 20.0) for v in (math.nan, 3.0, -0.5, 0.3)}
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
        _stop_and_wait_for_rest(client, out, "stop_1", bags, 1)
        with client.lock:
            out["n_js_1"] = len(client.js)
        # walk 2: from rest, the start step into 0.4 m/s, a few cycles, the stop
        time.sleep(0.5)
        _command_and_walk_2_s(client, out, "start", 0.4)
        _stop_and_wait_for_rest(client, out, "stop_2", bags, 2)
        # at rest: a speed whose steps are not solved in time
        t_call = time.monotonic()
        out["too_fast"] = client.set_speed(1.7, timeout=SOLVE_TIMEOUT_S + 60.0)
        out["too_fast_answer_s"] = time.monotonic() - t_call
        time.sleep(0.5)
        with client.lock:
            out["js"] = [m for _, m in client.js]
            out["odom"] = [m for _, m in client.odom]
            out["states"] = [m for _, m in client.states]
        yield out
    finally:  # a node left running would publish into the next session of this domain
        if client is not None:
            client.close()
        proc.stop()


@pytest.fixture(scope="module")
def walked_steps(packaged_step, walk_planner):
    """The steps the node walks, from the packaged steps: cycles 0.4 and 0.5 m/s, the
    transitions 0.4 <-> 0.5 m/s, the start into and the stop from 0.4 m/s."""
    from bipgait_ros.gait.steps import Step

    return {"cycle_0.4": Step.from_cycle(walk_planner.cycle(0.4)), "cycle_0.5": Step.from_cycle(walk_planner.cycle(0.5)),
            "up": packaged_step("transition", 0.4, 0.5), "down": packaged_step("transition", 0.5, 0.4),
            "start": packaged_step("start", 0.0, 0.4), "stop": packaged_step("stop", 0.4, 0.0)}


def ros_parts(walked_steps):
    """The ROS quantities of every step walked, both parities."""
    from bipgait_ros.export import ros_convention as rc

    return [rc.ros_step_period(s, k) for s in walked_steps.values() for k in (0, 1)]


def split_walks(walked, msgs):
    """(walk 1's messages, walk 2's) by the stamp at which walk 2 starts."""
    start = stamp_ns(walked["start"].start_stamp)
    first = [m for m in msgs if stamp_ns(m.header.stamp) < start]
    return first, [m for m in msgs if stamp_ns(m.header.stamp) >= start]


def test_the_node_solves_nothing_every_step_is_a_packaged_one(walked):
    log = walked["proc"].output()
    assert "prewarm transition 0.40 -> 0.50 m/s: ready" in log
    for label in ("transition 0.400 -> 0.500", "transition 0.500 -> 0.400", "stop 0.400 -> 0.000",
                  "start 0.000 -> 0.400"):
        assert f"[walk steps] {label} m/s: stored step" in log, label
    solved = re.findall(r"\[walk steps\] (?:transition|start|stop) [\d.]+ -> [\d.]+ m/s \(from .*", log)
    assert solved == [], solved


def test_set_speed_is_answered_with_the_transition_and_when_it_starts(walked, walked_steps):
    r = walked["to_05"]
    assert r.accepted, r.reason
    assert r.speed == pytest.approx(0.5) and r.start_step > 0 and r.start_time > 0
    assert stamp_ns(r.start_stamp) > 0
    planned = {p.index: p for p in r.planned_steps}
    first = planned[r.start_step]
    assert (first.kind, first.from_speed, first.to_speed, first.committed) == ("transition", 0.4, 0.5, True)
    assert first.duration == pytest.approx(walked_steps["up"].step_time)
    assert first.start_time == pytest.approx(r.start_time)
    assert planned[r.start_step + 1].kind == "cycle" and planned[r.start_step + 1].to_speed == 0.5
    print(f"set_speed 0.4 -> 0.5 (packaged transition, prewarmed): answered in {walked['to_05_answer_s']:.2f} s, "
          f"first sample of the transition received {walked['first_sample_s']:.2f} s after the call")


def assert_continuous(js, parts):
    """One stream of joint states without a seam: stamps strictly increasing on the tick
    grid, and position, velocity and effort changes between consecutive samples within
    what the velocities, the largest acceleration and torque rate of ``parts`` (the ROS
    periods of the steps walked) allow."""
    acc = max(np.abs(p.acceleration).max() for p in parts)
    d_eff = max((np.abs(np.diff(p.effort, axis=0)) / np.diff(p.t)[:, None]).max() for p in parts)
    stamps = np.array([stamp_ns(m.header.stamp) for m in js])
    assert np.all(np.diff(stamps) > 0), "stamps must strictly increase"
    dt = np.diff(stamps) * 1e-9
    assert np.all(np.abs(dt * RATE - np.round(dt * RATE)) < 1e-6)  # on the tick grid
    pos = np.array([m.position for m in js])
    vel = np.array([m.velocity for m in js])
    eff = np.array([m.effort for m in js])
    h = dt[:, None]
    assert np.all(np.abs(np.diff(pos, axis=0)) <= h * np.maximum(np.abs(vel[1:]), np.abs(vel[:-1]))
                  + 0.5 * acc * h**2)
    assert np.all(np.abs(np.diff(vel, axis=0)) <= acc * h * 1.01)
    assert np.all(np.abs(np.diff(eff, axis=0)) <= d_eff * h * 1.01)


def assert_odometry_continuous(odom, parts):
    """Base x and z between consecutive samples within the steps' base rates and accelerations."""
    vmax = max(np.abs(p.base_rate[:, :2]).max() for p in parts)
    amax = max(np.abs(p.base_accel[:, :2]).max() for p in parts)
    stamps = np.array([stamp_ns(m.header.stamp) for m in odom])
    assert np.all(np.diff(stamps) > 0)
    h = np.diff(stamps) * 1e-9
    for coord in ([m.pose.pose.position.x for m in odom], [m.pose.pose.position.z for m in odom]):
        assert np.all(np.abs(np.diff(coord)) <= vmax * h + 0.5 * amax * h**2)


def test_stream_is_continuous_across_every_junction(walked, walked_steps):
    """Both walks: the takeover, the transitions up and down, the start and the stops."""
    parts = ros_parts(walked_steps)
    walk_1, walk_2 = split_walks(walked, walked["js"])
    assert len(walk_1) == walked["n_js_1"] and len(walk_2) > 2 * RATE
    for js in (walk_1, walk_2):
        assert_continuous(js, parts)
    # walk 1 runs from the looped 0.4 m/s stream past the 0.4 -> 0.5 change to its stop
    start = stamp_ns(walked["to_05"].start_stamp)
    assert stamp_ns(walk_1[0].header.stamp) < start - 1e9 < start + 2e9 < stamp_ns(walk_1[-1].header.stamp)


def test_odometry_is_continuous_in_both_walks(walked, walked_steps):
    parts = ros_parts(walked_steps)
    walk_1, walk_2 = split_walks(walked, walked["odom"])
    for odom in (walk_1, walk_2):
        assert_odometry_continuous(odom, parts)
    # walk 1 advanced by more than its steps before the change
    x = [m.pose.pose.position.x for m in walk_1]
    assert x[-1] - x[0] > 2.0 * walked_steps["cycle_0.4"].step_length


def test_a_stop_commanded_while_walking_steps_down_and_ends_at_rest(walked, walked_steps):
    from bipgait_ros.export import ros_convention as rc

    r = walked["stop_1"]
    assert r.accepted and r.speed == 0.0 and r.start_step > walked["to_05"].start_step, r.reason
    planned = {p.index: p for p in r.planned_steps}
    route = [planned[k] for k in sorted(planned) if k >= r.start_step]
    assert [(p.kind, p.from_speed, p.to_speed) for p in route] == [("transition", 0.5, 0.4), ("stop", 0.4, 0.0)]
    assert route[1].duration == pytest.approx(walked_steps["stop"].step_time)
    walk_1, _ = split_walks(walked, walked["js"])
    end_ns = stamp_ns(r.start_stamp) + int(round((route[0].duration + route[1].duration) * 1e9))
    # the stream ran to the stop's end and no further, coming to rest there: the last
    # sample (within half a tick of the end) moves no faster than the stop's accelerations allow
    left = (end_ns - stamp_ns(walk_1[-1].header.stamp)) * 1e-9
    assert abs(left) <= 0.5 / RATE + 1e-6
    acc = max(np.abs(rc.ros_step_period(walked_steps["stop"], k).acceleration).max() for k in (0, 1))
    assert np.abs(walk_1[-1].velocity).max() <= acc * abs(left) + 1e-9
    states_1 = [m for m in walked["states"] if stamp_ns(m.stamp) < stamp_ns(walked["start"].start_stamp)]
    switches = [m for m in states_1 if m.phase]
    assert any(m.state == "stop_step" and m.step_kind == "stop" and m.step_index == r.start_step + 1 for m in switches)
    at_rest = [m for m in states_1 if m.state == "idle" and stamp_ns(m.stamp) > stamp_ns(r.start_stamp)]
    assert at_rest and (at_rest[0].current_speed, at_rest[0].target_speed) == (0.0, 0.0)
    assert "ended with its stop step" in at_rest[0].event
    print(f"set_speed 0 at 0.5 m/s: answered in {walked['stop_1_answer_s']:.2f} s")


def test_a_walk_from_rest_starts_with_the_start_step_and_is_the_walk_of_its_steps(walked, walked_steps):
    """The second walk, sample for sample: the start step from the rest stance, the 0.4 m/s
    cycles, the stop step (the test's own walk of the same packaged steps)."""
    from bipgait_ros.export import ros_convention as rc
    from bipgait_ros.gait.walk import Walk

    r = walked["start"]
    assert (r.speed, r.start_step, r.start_time) == (pytest.approx(0.4), 0, 0.0), r.reason
    assert [(p.kind, p.from_speed, p.to_speed) for p in r.planned_steps[:2]] == [("start", 0.0, 0.4),
                                                                                ("cycle", 0.4, 0.4)]
    stop = walked["stop_2"]
    assert stop.accepted and stop.start_step >= 2, stop.reason
    walk = Walk()
    walk.extend([walked_steps["start"]] + [walked_steps["cycle_0.4"]] * (stop.start_step - 1) + [walked_steps["stop"]])
    reference = rc.ros_period_from_walk(walk.steps, walk.x_offsets)
    t0 = stamp_ns(r.start_stamp)
    _, js = split_walks(walked, walked["js"])
    _, odom = split_walks(walked, walked["odom"])
    assert stamp_ns(js[0].header.stamp) == t0  # the walk's first sample: the rest stance
    assert np.abs(js[0].velocity).max() < 1e-9
    assert np.abs(rc.sample(reference, [walk.duration], loop=False).velocity).max() < 1e-9  # at rest at its end
    times = np.array([(stamp_ns(m.header.stamp) - t0) * 1e-9 for m in js])
    assert times[-1] == pytest.approx(walk.duration, abs=0.5 / RATE + 1e-6)  # to the stop's end
    expected = rc.sample(reference, times, loop=False)
    # the node's cycles are its GaitService's, equal to the test's to the step store's
    # 1e-9 on the boundary states (both from the seed table); torques to 1e-6 N m
    for name, atol in (("position", 1e-9), ("velocity", 1e-9), ("effort", 1e-6)):
        np.testing.assert_allclose([getattr(m, name) for m in js], getattr(expected, name), rtol=0, atol=atol,
                                   err_msg=name)
    x = np.array([m.pose.pose.position.x for m in odom])
    np.testing.assert_allclose(x, rc.sample(reference, times[: len(x)], loop=False).base_pose[:, 0], atol=1e-9)
    states_2 = [m for m in walked["states"] if stamp_ns(m.stamp) >= t0]
    switches = [m for m in states_2 if m.phase]
    assert (switches[0].state, switches[0].step_kind, switches[0].step_index) == ("start_step", "start", 0)
    assert [m.state for m in switches if m.step_index == stop.start_step][0] == "stop_step"
    assert any(m.state == "walking" for m in switches)
    assert [m.step_index for m in switches] == sorted(m.step_index for m in switches)
    assert [m for m in states_2 if m.state == "idle"][-1].current_speed == 0.0
    print(f"set_speed 0.4 from rest: answered in {walked['start_answer_s']:.2f} s; set_speed 0 at 0.4 m/s: "
          f"{walked['stop_2_answer_s']:.2f} s")


def test_walk_state_reports_phases_steps_and_the_planned_transition(walked, walked_steps):
    states = walked["states"]
    r = walked["to_05"]
    switches = [m for m in states if m.phase]
    assert {m.phase for m in switches} == {"DS", "SS"}
    assert any(m.step_kind == "transition" and m.step_index == r.start_step and
               m.current_speed == pytest.approx(walked_steps["up"].speed) for m in switches)
    assert any(m.step_kind == "cycle" and m.step_index > r.start_step and m.current_speed == pytest.approx(0.5, abs=1e-3)
               for m in switches)
    stamps = [stamp_ns(m.stamp) for m in switches]
    assert stamps == sorted(stamps), [(m.stamp, m.state, m.step_index, m.phase, m.event) for m in switches]
    planned = [m for m in states if any(p.kind == "transition" and p.index == r.start_step for p in m.planned_steps)]
    assert planned and planned[0].target_speed == pytest.approx(0.5)


def test_a_get_gait_while_walking_is_answered_and_does_not_replace_the_walk(walked):
    """The seam of issue 10's first paragraph: a GetGait answer used to restart the stream
    at its gait's first sample. While a walk streams it is answered but not streamed (the
    stream's continuity across the whole of walk 1 is checked above)."""
    r = walked["get_gait_walking"]
    assert r.success and r.from_cache, r.message
    assert "not streamed: a walk is streaming" in r.message and "~/set_speed" in r.message


def test_bad_speeds_and_sideways_cmd_vel_are_refused_with_what_is_valid(walked):
    for v, r in walked["refused"].items():
        assert not r.accepted and r.start_step == -1, (v, r.reason)
        assert ("finite" in r.reason) if math.isnan(v) else ("out of range" in r.reason and
                                                              f"give 0 (stop) or a speed in [{MIN_SPEED}, 2.0] m/s" in r.reason)
    events = [m.event for m in walked["states"]]
    assert any("linear.x" in e and "angular.z = 0.3" in e for e in events)
    assert "cmd_vel refused" in walked["proc"].output()


def test_a_speed_whose_steps_are_not_solved_in_time_is_refused_and_the_node_stays_at_rest(walked):
    r = walked["too_fast"]
    assert not r.accepted
    assert "keeping 0.00 m/s" in r.reason and f"not solved within {SOLVE_TIMEOUT_S:g} s" in r.reason
    assert walked["too_fast_answer_s"] >= SOLVE_TIMEOUT_S - 0.5
    assert walked["states"][-1].state == "idle" and walked["states"][-1].current_speed == 0.0


def test_the_walk_bag_is_written_while_walking(walked, test_tmp_dir):
    """Mid-walk, walk 1's unfinished bag (copied then) already holds its samples streamed
    so far but for the MCAP writer's open chunk (read back with recover_bag)."""
    from bipgait_ros.export.bag import read_bag, recover_bag

    assert walked["finished_then"] == []  # no walk finished yet
    out, _, damage = recover_bag(walked["partial"], test_tmp_dir / "walk_partial_recovered")
    assert "no footer" in damage  # unfinished
    stamps = [m.log_time_ns for m in read_bag(out) if m.topic == f"{NS}/joint_states"]
    assert len(stamps) > RATE and max(stamps) <= walked["streamed_then"]
    walk_1, _ = split_walks(walked, walked["js"])
    assert set(stamps) <= {stamp_ns(m.header.stamp) for m in walk_1}
    assert not list(walked["bags"].glob(".walk_*.partial"))  # both bags finished and moved into place


def assert_bags_hold_the_stream(bags, js):
    """Every joint-state sample of ``js`` is in exactly one of ``bags`` (read with rosbags),
    recorded at its stamp and equal to what was streamed: positions and velocities to
    1e-9; torques to 1e-6 N m (a looped GetGait part taken over by a walk was streamed
    from the cycle's period, ros_period_from_cycle, and its bag samples it from the cycle's
    steps, ros_step_period; their torques differed by up to 4.5e-8 N m)."""
    from rosbags.highlevel import AnyReader

    recorded = {}
    for bag in bags:
        with AnyReader([bag]) as reader:
            conns = [c for c in reader.connections if c.topic == f"{NS}/joint_states"]
            for c, ts, raw in reader.messages(connections=conns):
                m = reader.deserialize(raw, c.msgtype)
                assert ts == stamp_ns(m.header.stamp) and ts not in recorded
                recorded[ts] = (np.array(m.position), np.array(m.velocity), np.array(m.effort))
    streamed = {stamp_ns(m.header.stamp): (np.array(m.position), np.array(m.velocity), np.array(m.effort))
                for m in js}
    # every sample streamed is in a bag (a taken-over walk's from its time 0)
    assert set(streamed) <= set(recorded)
    for ts, values in streamed.items():
        for a, b, atol in zip(recorded[ts], values, (1e-9, 1e-9, 1e-6)):
            np.testing.assert_allclose(a, b, rtol=0, atol=atol)


def test_the_walk_bags_read_back_with_rosbags_and_equal_the_stream(walked):
    bags = sorted(walked["bags"].glob("walk_*"))
    assert len(bags) == 2  # walks that ended at rest are recorded without ~/stop_stream
    assert_bags_hold_the_stream(bags, walked["js"])


def test_bipgait_replay_plays_a_walk_bag_back(walked, venv_bin, ros_env):
    """`bipgait replay` republishes the second walk's bag (the short one: at 4x a 43 s bag
    outran this client, which got 38 % of it) at 2x on the node's topics, stamps as recorded
    (run after the scenario's node has stopped, so the replay is the only publisher; 3 s
    for discovery before its first message: with the default 1 s a run lost 44 % of it)."""
    walked["proc"].stop()
    assert not walked["proc"].killed, "the node did not exit on SIGINT within 10 s"
    bag = sorted(walked["bags"].glob("walk_*"))[-1]
    client = Client("bipgait_walk_replay_client")
    try:
        proc = subprocess.run([str(venv_bin / "bipgait"), "replay", str(bag), "--rate", "2", "--delay", "3"],
                              env=ros_env,
                              stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        time.sleep(1.0)
        with client.lock:
            replayed = [stamp_ns(m.header.stamp) for _, m in client.js]
    finally:
        client.close()
    _, walk_2 = split_walks(walked, walked["js"])
    streamed = {stamp_ns(m.header.stamp) for m in walk_2}
    assert len(replayed) > 0.9 * len(streamed) and streamed & set(replayed)
    assert np.all(np.diff(replayed) > 0)


def test_bipgait_speed_calls_set_speed_from_the_command_line(walked):
    cli = walked["cli"]
    assert cli.returncode == 0, cli.stdout + cli.stderr
    assert "accepted: true" in cli.stdout and "walking at 0.50 m/s already" in cli.stdout
    assert "planned: step" in cli.stdout and "cycle 0.5 -> 0.5 m/s" in cli.stdout
