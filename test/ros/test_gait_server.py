"""The gait server end to end: real node processes, real DDS on loopback, real files.

Solves are slow (tens of seconds): the session's node solves 0.4 m/s cold once (while
`bipgait solve` solves the same in parallel, to compare figures), 0.5 warm, 0.6 from
the seed table (for the concurrent clients); other tests reuse those. Fault tests use nodes of their
own (other names, other directories).
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

SOLVE_TIMEOUT = 900.0
FIGURES = ["step_length", "step_time", "t_ds", "t_ss", "ds_share", "energy_per_step",
           "mean_power", "energy_per_meter", "peak_normal_force_ratio"]
GAIT_JSON = {"j": "J", "j_ds": "J_ds", "j_ss": "J_ss", "j_normalized": "J_normalized"}
NS = "/bipgait"


@pytest.fixture(scope="module")
def cli_solve_04(test_tmp_dir, ros_env, venv_bin):
    """`bipgait solve --speed 0.4` started in the background (compared later)."""
    out = test_tmp_dir / "cli_v0.4"
    proc = subprocess.Popen([str(venv_bin / "bipgait"), "solve", "--speed", "0.4", "--out", str(out)],
                            env=ros_env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    yield proc, out
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def get_gait(ros_node, speed, timeout=SOLVE_TIMEOUT, name=f"{NS}/get_gait"):
    from bipgait_interfaces.srv import GetGait

    return call_service(ros_node, GetGait, name, GetGait.Request(speed=float(speed)), timeout)


@pytest.fixture(scope="module")
def gait_04(cli_solve_04, bipgait_node, ros_node):
    """(first response, seconds it took) of the session node at 0.4 m/s."""
    t0 = time.monotonic()
    response = get_gait(ros_node, 0.4)
    return response, time.monotonic() - t0


@pytest.fixture(scope="module")
def gait_05(gait_04, ros_node):
    t0 = time.monotonic()
    response = get_gait(ros_node, 0.5)
    return response, time.monotonic() - t0


def trigger(ros_node, name):
    from std_srvs.srv import Trigger

    return call_service(ros_node, Trigger, name, Trigger.Request(), 20.0)


def call_service(node, srv_type, name, request, timeout):
    import rclpy

    client = node.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=20.0), f"{name} did not appear"
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        assert future.done(), f"{name} did not answer within {timeout} s"
        return future.result()
    finally:
        node.destroy_client(client)


def test_first_request_solves_and_matches_bipgait_solve(gait_04, cli_solve_04):
    response, _ = gait_04
    assert response.success, response.message
    assert not response.from_cache and not response.warm_started
    assert response.speed == pytest.approx(0.4)
    proc, out = cli_solve_04
    stdout, _ = proc.communicate(timeout=SOLVE_TIMEOUT)
    assert proc.returncode == 0, stdout
    gait = json.loads((out / "gait.json").read_text())
    for name in FIGURES:
        assert getattr(response, name) == pytest.approx(gait[name], rel=1e-6), name
    for name, gname in GAIT_JSON.items():
        assert getattr(response, name) == pytest.approx(gait[gname], rel=1e-6), name
    traj = response.trajectory
    assert list(traj.joint_names) == ["l_hip_pitch", "l_knee_pitch", "l_ankle_pitch",
                                      "r_hip_pitch", "r_knee_pitch", "r_ankle_pitch"]
    last = traj.points[-1].time_from_start
    assert last.sec + 1e-9 * last.nanosec == pytest.approx(2 * response.step_time, abs=1e-6)
    assert all(len(p.accelerations) == 6 and len(p.effort) == 6 for p in traj.points)
    assert Path(response.bag_path).parent == out.parent / "bags"


def test_repeated_request_is_served_from_the_cache_faster(gait_04, call_get_gait):
    first, first_s = gait_04
    t0 = time.monotonic()
    again = call_get_gait(0.4)
    again_s = time.monotonic() - t0
    assert again.success and again.from_cache
    assert again.bag_path == first.bag_path
    assert again.step_length == first.step_length and again.j == first.j
    assert again_s < 0.5 * first_s and again_s < 2.0


def test_new_speed_is_warm_started(gait_05, gait_04):
    """0.5 m/s is a seed-table speed: the table's optimum there is nearer than the cached
    0.4 m/s gait, so it starts the solve (gait/pipeline.solve_and_verify)."""
    response, seconds = gait_05
    assert response.success, response.message
    assert not response.warm_started and not response.from_cache
    assert "warm-started from the seed table (0.50 m/s)" in response.message
    assert response.step_length == pytest.approx(0.5 * response.step_time, rel=1e-9)


def test_bag_reads_back_with_rosbags(gait_04):
    from rosbags.highlevel import AnyReader

    response, _ = gait_04
    bag = Path(response.bag_path)
    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap"))
    period = 2 * response.step_time
    n = math.ceil(period * 200.0 - 1e-6)
    with AnyReader([bag]) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert set(topics) == {f"{NS}/{t}" for t in (
            "joint_states", "l_foot_wrench", "r_foot_wrench", "base_odom", "trajectory",
            "robot_description", "markers")} | {"/tf", "/tf_static"}
        for t in ("joint_states", "l_foot_wrench", "r_foot_wrench", "base_odom"):
            assert topics[f"{NS}/{t}"].msgcount == n
        assert topics[f"{NS}/trajectory"].msgcount == 1
        js = [(ts, reader.deserialize(raw, c.msgtype))
              for c, ts, raw in reader.messages(connections=[topics[f"{NS}/joint_states"]])]
        tr = [reader.deserialize(raw, c.msgtype)
              for c, ts, raw in reader.messages(connections=[topics[f"{NS}/trajectory"]])][0]
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in js])
    assert np.all(stamps == np.array([ts for ts, _ in js]))  # log time = header stamp
    assert np.allclose(np.diff(stamps), 5e6, atol=1)
    # first sample = first trajectory point = the response's trajectory
    assert np.allclose(js[0][1].position, tr.points[0].positions)
    # the bag's trajectory is the response's: trajectory_rate_hz (100 Hz) points + the end
    n_traj = math.ceil(period * 100.0 - 1e-6) + 1
    assert len(tr.points) == len(response.trajectory.points) == n_traj
    assert np.array_equal(_points(tr), _points(response.trajectory))
    times = _points(tr)[:, -1]
    assert np.allclose(np.diff(times[:-1]), 0.01, atol=1e-9)
    assert times[-1] == pytest.approx(period, abs=1e-9)


def _points(trajectory) -> np.ndarray:
    """One row per point: positions, velocities, accelerations, effort, time_from_start."""
    return np.array([[*p.positions, *p.velocities, *p.accelerations, *p.effort,
                      p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec]
                     for p in trajectory.points])


def test_latched_trajectory_is_the_response_s(gait_04, call_get_gait, ros_node):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory

    response = call_get_gait(0.4)  # (re)starts the stream of 0.4 m/s, latching its trajectory
    assert response.success and response.from_cache
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = []
    sub = ros_node.create_subscription(JointTrajectory, f"{NS}/trajectory", got.append, qos)
    try:
        import rclpy

        end = time.monotonic() + 20.0
        while time.monotonic() < end and not got:
            rclpy.spin_once(ros_node, timeout_sec=0.05)
    finally:
        ros_node.destroy_subscription(sub)
    assert got, "nothing latched on ~/trajectory"
    assert np.array_equal(_points(got[-1]), _points(response.trajectory))


def _collect(ros_node, topic, msg_type, seconds, qos_depth=2000, raw=False, until=None):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    got = []
    sub = ros_node.create_subscription(
        msg_type, topic, lambda m: got.append((time.monotonic(), m)),
        QoSProfile(depth=qos_depth, reliability=ReliabilityPolicy.RELIABLE), raw=raw)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until(got)):
            rclpy.spin_once(ros_node, timeout_sec=0.05)
    finally:
        ros_node.destroy_subscription(sub)
    return got


def test_stream_rate_signs_and_base_advance(gait_04, ros_node):
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    response, _ = gait_04
    assert trigger(ros_node, f"{NS}/start_stream").success
    got = {"js": [], "l": [], "r": [], "od": []}
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    subs = [ros_node.create_subscription(t, f"{NS}/{name}", lambda m, k=k: got[k].append(
        (time.monotonic(), m)), qos) for k, t, name in (
        ("js", JointState, "joint_states"), ("l", WrenchStamped, "l_foot_wrench"),
        ("r", WrenchStamped, "r_foot_wrench"), ("od", Odometry, "base_odom"))]
    try:
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            rclpy.spin_once(ros_node, timeout_sec=0.05)
    finally:
        for s in subs:
            ros_node.destroy_subscription(s)
    js = got["js"][20:]  # skip the start-up transient of the subscription
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in js])
    arrivals = np.array([t for t, _ in js])
    rate = (len(js) - 1) / (arrivals[-1] - arrivals[0])
    assert rate == pytest.approx(200.0, rel=0.03)
    assert np.allclose(np.diff(stamps), 0.005, atol=2e-6)  # time-indexed: no gaps, no drops
    knees = np.array([[m.position[1], m.position[4]] for _, m in js])
    assert knees.max() > 0.2 and knees.min() > -0.02  # knee flexion is positive (ROS.md)
    fz = np.array([m.wrench.force.z for _, m in got["l"] + got["r"]])
    assert fz.min() > -1.0 and fz.max() > 0.5 * 105 * 9.81  # the ground pushes up (+z)
    xs = np.array([m.pose.pose.position.x for _, m in got["od"]])
    assert xs[-1] - xs[0] > 0.8 * response.speed * 3.0  # base advances while looping
    assert np.all(np.diff(xs) > -1e-9)


def test_replay_republishes_the_recorded_messages(gait_04, ros_node, ros_env, venv_bin):
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState

    response, _ = gait_04
    assert trigger(ros_node, f"{NS}/stop_stream").success
    bag = Path(response.bag_path)
    with AnyReader([bag]) as reader:
        conn = [c for c in reader.connections if c.topic == f"{NS}/joint_states"]
        recorded = [raw for _, _, raw in reader.messages(connections=conn)]
    # --delay: discovery of the new publisher by our subscriber took over 2 s on a busy
    # 2-core machine, and messages published before the match are (rightly) not received
    proc = subprocess.Popen([str(venv_bin / "bipgait"), "replay", str(bag), "--rate", "2",
                             "--delay", "6"], env=ros_env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        got = _collect(ros_node, f"{NS}/joint_states", JointState, 40.0, raw=True,
                       until=lambda g: len(g) >= len(recorded))
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert len(got) == len(recorded)
    assert [bytes(m) for _, m in got] == [bytes(r) for r in recorded]
    arrivals = np.array([t for t, _ in got])
    expected = (len(recorded) - 1) * 0.005 / 2.0  # recorded spacing, twice as fast
    assert arrivals[-1] - arrivals[0] == pytest.approx(expected, rel=0.1)


def test_eight_concurrent_clients_mixed_cached_and_new(gait_05, ros_env, venv_bin, bipgait_node):
    # the new speed is a seed-table speed (0-1 IPOPT iterations), as in
    # test/faults/test_concurrency.py: the node's concurrency is under test, and 0.45 m/s,
    # warm from a cached neighbour, made this test wait on the solver
    new_speed = 0.6
    speeds = [0.4, 0.5, new_speed, 0.4, new_speed, 0.5, new_speed, 0.4]
    t0 = time.monotonic()
    procs = [subprocess.Popen([str(venv_bin / "bipgait"), "request", "--speed", str(v),
                               "--timeout", str(SOLVE_TIMEOUT)], env=ros_env,
                              stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for v in speeds]
    outs, done_at = [], []
    for p in procs:
        out, _ = p.communicate(timeout=SOLVE_TIMEOUT)
        outs.append(out)
        done_at.append(time.monotonic() - t0)
        assert p.returncode == 0, out
    cached = [o for v, o in zip(speeds, outs) if v != new_speed]
    new = [o for v, o in zip(speeds, outs) if v == new_speed]
    assert all("from_cache: true" in o for o in cached)
    assert sum("from_cache: false" in o for o in new) >= 1
    assert all("success: true" in o for o in outs)
    step = {o.split("step_length: ")[1].split()[0] for o in new}
    assert len(step) == 1  # the same gait for every client of the new speed
    log = bipgait_node.output()
    assert log.count(f"solving {new_speed:.3f} m/s") == 1  # solved once
    assert bipgait_node.popen.poll() is None


def test_action_feedback_and_prompt_cancel(gait_04, ros_node, call_get_gait, bipgait_node):
    import rclpy
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient

    from bipgait_interfaces.action import ComputeGait

    client = ActionClient(ros_node, ComputeGait, f"{NS}/compute_gait")
    try:
        assert client.wait_for_server(timeout_sec=20)
        # a cached gait through the action
        fut = client.send_goal_async(ComputeGait.Goal(speed=0.4))
        rclpy.spin_until_future_complete(ros_node, fut, timeout_sec=20)
        res = fut.result().get_result_async()
        rclpy.spin_until_future_complete(ros_node, res, timeout_sec=20)
        assert res.result().status == GoalStatus.STATUS_SUCCEEDED
        assert res.result().result.success and res.result().result.from_cache

        feedback = []
        # a speed outside the seed table (0.2-1.6 m/s): a solve long enough to watch and cancel
        fut = client.send_goal_async(ComputeGait.Goal(speed=1.8, recompute=True),
                                     feedback_callback=lambda f: feedback.append(
                                         (time.monotonic(), f.feedback)))
        rclpy.spin_until_future_complete(ros_node, fut, timeout_sec=20)
        handle = fut.result()
        assert handle.accepted
        end = time.monotonic() + 30
        while time.monotonic() < end and not (
                len(feedback) >= 3 and any(f.stage == "solving" for _, f in feedback)):
            rclpy.spin_once(ros_node, timeout_sec=0.05)
        assert any(f.stage == "solving" for _, f in feedback), [f.stage for _, f in feedback]
        gaps = np.diff([t for t, _ in feedback])
        assert len(feedback) >= 2 and gaps.max() < 1.0  # at least once per second
        t_cancel = time.monotonic()
        cf = handle.cancel_goal_async()
        rclpy.spin_until_future_complete(ros_node, cf, timeout_sec=10)
        res = handle.get_result_async()
        rclpy.spin_until_future_complete(ros_node, res, timeout_sec=20)
        assert res.done()
        assert time.monotonic() - t_cancel < 5.0  # the solver stopped promptly
        assert res.result().status == GoalStatus.STATUS_CANCELED
        assert res.result().result.success is False
    finally:
        client.destroy()
    assert bipgait_node.popen.poll() is None
    t0 = time.monotonic()
    assert call_get_gait(0.4).from_cache and time.monotonic() - t0 < 2.0
    assert "solved 1.8 m/s" not in bipgait_node.output()


def _wait_for_service(ros_node, proc, name, timeout=60.0):
    from bipgait_interfaces.srv import GetGait

    client = ros_node.create_client(GetGait, name)
    try:
        end = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=0.5):
            assert proc.popen.poll() is None, proc.output()
            assert time.monotonic() < end, proc.output()
    finally:
        ros_node.destroy_client(client)


def test_corrupt_cache_entry_and_unwritable_bag_dir(gait_05, node_factory, ros_node, test_tmp_dir):
    from bipgait_interfaces.srv import GetGait

    cache = test_tmp_dir / "faults_cache"
    shutil.copytree(test_tmp_dir / "cache", cache)
    f04 = next(cache.glob("gait_v0400mmps_*.json"))
    f04.write_text(f04.read_text()[:1000])  # truncated: corrupt
    blocker = test_tmp_dir / "not_a_dir"
    blocker.write_text("x")
    proc = node_factory(name="bipgait_faults", extra_args=[
        "-p", f"cache_dir:={cache}", "-p", f"bag_dir:={blocker / 'bags'}"])
    _wait_for_service(ros_node, proc, "/bipgait_faults/get_gait")
    call = lambda v: call_service(ros_node, GetGait, "/bipgait_faults/get_gait",  # noqa: E731
                                  GetGait.Request(speed=v), SOLVE_TIMEOUT)
    r05 = call(0.5)
    assert r05.success and r05.from_cache and r05.bag_path == ""
    assert "not recorded" in r05.message
    r04 = call(0.4)
    assert r04.success and not r04.from_cache, r04.message  # recomputed, not served
    assert "seed table (0.40 m/s)" in r04.message and r04.bag_path == ""
    log = proc.output()
    assert "not served, will recompute" in log and "cannot be created" in log
    assert proc.popen.poll() is None
    assert call(0.4).from_cache


def test_solver_failure_is_reported_and_not_cached(node_factory, ros_node, test_tmp_dir):
    from bipgait_interfaces.srv import GetGait

    cache, bags = test_tmp_dir / "fail_cache", test_tmp_dir / "fail_bags"
    proc = node_factory(name="bipgait_fail", extra_args=[
        "-p", f"cache_dir:={cache}", "-p", f"bag_dir:={bags}", "-p", "max_iter:=3",
        "-p", "stream_on_success:=true"])
    _wait_for_service(ros_node, proc, "/bipgait_fail/get_gait")
    r = call_service(ros_node, GetGait, "/bipgait_fail/get_gait", GetGait.Request(speed=0.6),
                     SOLVE_TIMEOUT)
    assert r.success is False
    assert "solver failure" in r.message and "Maximum_Iterations_Exceeded" in r.message
    assert r.bag_path == "" and r.trajectory.points == []
    assert list(cache.glob("*.json")) == [] and list(bags.iterdir()) == []
    bad = call_service(ros_node, GetGait, "/bipgait_fail/get_gait", GetGait.Request(speed=9.0), 20)
    assert "valid speeds are" in bad.message
    assert proc.popen.poll() is None
