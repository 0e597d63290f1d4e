"""The streamer under concurrent callers: one stream per topic set, at its rate, with
header stamps that only increase across every switch, restart and rate change.

An in-process stream node (publishing from the streamer's thread) and the session's
client node (subscribing) over loopback DDS; a synthetic gait (test/export).
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "export"))

NS = "/streamtest"


@pytest.fixture(scope="module")
def periods():
    """Two period objects of the synthetic gait (each play of one restarts it)."""
    from synthetic_gait import make_cycle

    from bipgait_ros.export import ros_convention as rc

    return rc.ros_period_from_cycle(make_cycle()), rc.ros_period_from_cycle(make_cycle())


@pytest.fixture
def streamer(ros_node):
    from rclpy.node import Node

    from bipgait_ros.ros.streamer import GaitStreamer

    node = Node("stream_under_test")
    s = GaitStreamer(node, 200.0, prefix=f"{NS}/")
    yield s
    close = getattr(s, "close", s.stop)  # (the streamer before the fix had no close)
    close()
    node.destroy_node()


def collect(ros_node, seconds: float, start=None):
    """(arrival times, stamps in ns) of ~/joint_states received over ``seconds``;
    ``start()`` runs once the subscription is up."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    got = []
    sub = ros_node.create_subscription(
        JointState, f"{NS}/joint_states",
        lambda m: got.append((time.monotonic(), m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)),
        QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    try:
        end = time.monotonic() + 1.0  # let the subscription match
        while time.monotonic() < end:
            rclpy.spin_once(ros_node, timeout_sec=0.02)
        if start is not None:
            start()
        got.clear()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(ros_node, timeout_sec=0.01)
    finally:
        ros_node.destroy_subscription(sub)
    return np.array([t for t, _ in got]), np.array([s for _, s in got], dtype=np.int64)


def arrival_rate(arrivals) -> float:
    """Messages per second received, leaving out the first quarter (what was queued
    before the change under test may still be arriving)."""
    a = arrivals[len(arrivals) // 4:]
    return (len(a) - 1) / (a[-1] - a[0])


def test_concurrent_plays_leave_exactly_one_stream(streamer, periods, ros_node):
    """Defect 1 of issue 13: answers finishing together each started a stream thread
    (600 Hz of interleaved streams instead of 200 Hz)."""
    n = 8
    barrier = threading.Barrier(n)

    def answer(i):
        barrier.wait()
        streamer.play(periods[i % 2], None, rate_hz=200.0)

    def burst():
        threads = [threading.Thread(target=answer, args=(i,)) for i in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    burst()
    arrivals, stamps = collect(ros_node, 3.0, start=burst)
    rate = arrival_rate(arrivals)
    assert rate == pytest.approx(200.0, rel=0.1), f"{rate:.1f} Hz: more than one stream"
    assert np.all(np.diff(stamps) > 0), "stamps go backwards: interleaved streams"


def test_stamps_increase_across_switches_with_the_ros_clock_behind(streamer, periods, ros_node):
    """Defect 3 of issue 13: a new stream's first stamp came before the old stream's last.
    The stream node's ROS clock is held still (as under use_sim_time with a paused
    /clock, or a clock stepped back), so a stream that starts at 'now' would go back."""
    from rclpy.time import Time

    clock = streamer.node.get_clock()
    clock._set_ros_time_is_active(True)
    clock.set_ros_time_override(Time(seconds=1000))
    streamer.play(periods[0], None, rate_hz=200.0)

    def switches():
        for i in range(6):
            time.sleep(0.3)
            if i == 3:
                streamer.stop()
                time.sleep(0.2)
            streamer.play(periods[(i + 1) % 2], None, rate_hz=200.0)

    arrivals, stamps = collect(
        ros_node, 2.5, start=lambda: threading.Thread(target=switches, daemon=True).start())
    steps = np.diff(stamps)
    assert len(stamps) > 300
    assert steps.min() > 0, f"a stamp went back by {-steps.min() / 1e6:.3f} ms"
    # a switch continues the tick grid: every step is a whole number of 5 ms ticks
    ticks = steps / 5e6
    assert np.allclose(ticks, np.round(ticks), atol=2e-4), sorted(set(np.round(steps / 1e3)))


def test_rate_change_applies_at_once_and_stamps_keep_increasing(streamer, periods, ros_node):
    streamer.play(periods[0], None, rate_hz=200.0)
    arrivals, stamps = collect(ros_node, 2.0, start=lambda: streamer.set_rate(500.0))
    assert streamer.rate_hz == 500.0
    assert arrival_rate(arrivals) == pytest.approx(500.0, rel=0.1)
    assert np.all(np.diff(stamps) > 0)
    assert streamer.stop() is True and streamer.stop() is False
