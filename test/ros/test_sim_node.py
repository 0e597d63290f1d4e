"""bipgait_sim closes the loop on the bipgait node's stream over (loopback) DDS.

The session's bipgait node serves 0.4 m/s and streams it; a bipgait_sim process tracks
that stream in MuJoCo and publishes the simulated robot; this test listens to both and
compares them stamp by stamp.
"""
from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest

pytest.importorskip("mujoco")

SOLVE_TIMEOUT = 900.0
LISTEN_S = 6.0
SWITCH_LISTEN_S = 3.0


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.fixture
def sim_process(ros_env, test_tmp_dir, venv_bin):
    log_path = test_tmp_dir / f"bipgait_sim-{int(time.time() * 1000)}.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([str(venv_bin / "bipgait_sim"), "--ros-args", "-p",
                                 "reference:=/bipgait"], env=ros_env, stdin=subprocess.DEVNULL,
                                stdout=log, stderr=subprocess.STDOUT, cwd=str(test_tmp_dir))
    try:
        yield proc, log_path
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_bipgait_sim_tracks_the_stream(bipgait_node, call_get_gait, ros_node, sim_process, robot):
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from geometry_msgs.msg import WrenchStamped

    proc, log_path = sim_process
    got = {k: [] for k in ("ref_js", "ref_od", "js", "od", "l", "r")}
    qos = QoSProfile(depth=4000, reliability=ReliabilityPolicy.RELIABLE)
    topics = (("ref_js", JointState, "/bipgait/joint_states"),
              ("ref_od", Odometry, "/bipgait/base_odom"),
              ("js", JointState, "/bipgait_sim/joint_states"),
              ("od", Odometry, "/bipgait_sim/base_odom"),
              ("l", WrenchStamped, "/bipgait_sim/l_foot_wrench"),
              ("r", WrenchStamped, "/bipgait_sim/r_foot_wrench"))
    first_od = 0  # simulated odometry messages of the 0.4 m/s stream
    subs = [ros_node.create_subscription(t, name, lambda m, k=k: got[k].append(m), qos)
            for k, t, name in topics]
    try:
        # the sim node subscribes before the stream (re)starts: wait for it to match
        deadline = time.monotonic() + 60.0
        while ros_node.count_subscribers("/bipgait/joint_states") < 2:
            assert proc.poll() is None, log_path.read_text()
            assert time.monotonic() < deadline, "bipgait_sim did not subscribe within 60 s"
            rclpy.spin_once(ros_node, timeout_sec=0.1)
        # served -> streamed; then another gait: the stream switches on its tick grid
        for speed, seconds in ((0.4, LISTEN_S), (0.5, SWITCH_LISTEN_S)):
            response = call_get_gait(speed, timeout=SOLVE_TIMEOUT)
            assert response.success, response.message
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                rclpy.spin_once(ros_node, timeout_sec=0.02)
            first_od = first_od if speed != 0.4 else len(got["od"])
    finally:
        for s in subs:
            ros_node.destroy_subscription(s)
    assert proc.poll() is None, log_path.read_text()
    assert got["js"], "bipgait_sim published nothing:\n" + log_path.read_text()

    # simulated samples carry the stamps of reference samples (on a busy machine the
    # node may lag behind the stream: at least 1 s of it within the 6 s listened to)
    ref = {_stamp(m): m for m in got["ref_js"]}
    ref_od = {_stamp(m): m for m in got["ref_od"]}
    sim = [m for m in got["js"] if _stamp(m) in ref]
    assert len(sim) >= 200 and len(sim) >= 0.9 * len(got["js"]), (len(sim), len(got["js"]), len(ref))
    assert np.all(np.diff([_stamp(m) for m in sim]) > 0)
    sim = sim[40:]  # the first 0.2 s after the (re)start: the contacts settle
    err = np.array([np.subtract(m.position, ref[_stamp(m)].position) for m in sim])
    gaps = np.diff(sorted(ref)).max() * 1e-9
    assert np.abs(err).max() < 0.25, (np.abs(err).max(axis=0), f"largest gap in the "
                                      f"reference stream {gaps:.3f} s", log_path.read_text())
    assert list(sim[0].name) == list(ref[_stamp(sim[0])].name)
    # it walks: the simulated base stays up and advances with the reference
    od = [m for m in got["od"][:first_od] if _stamp(m) in ref_od][40:]
    z = np.array([[m.pose.pose.position.z, ref_od[_stamp(m)].pose.pose.position.z] for m in od])
    assert np.abs(z[:, 0] - z[:, 1]).max() < 0.1
    x = np.array([m.pose.pose.position.x for m in od])
    assert x[-1] - x[0] > 0.5 * 0.4 * (len(od) / 200.0)
    # the simulated soles carry the weight on average
    fz = np.array([m.wrench.force.z for m in got["l"]]).mean() + np.array(
        [m.wrench.force.z for m in got["r"]]).mean()
    assert fz == pytest.approx(robot.weight, rel=0.15)
    log = log_path.read_text()
    assert "Traceback" not in log
    assert "(restart 2)" in log, log  # the switch to 0.5 m/s restarted the robot on it
    assert "fell" not in log, log
