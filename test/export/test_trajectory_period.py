"""The period as the JointTrajectory carries it (``ros_convention.trajectory_period``):
the k / rate grid plus the period's end, and joint values with exact derivatives, on the
synthetic cycle of synthetic_gait.py (smooth sinusoids with analytic derivatives)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import synthetic_gait
from bipgait_ros.export import bag as bagmod
from bipgait_ros.export import ros_convention as rc

JOINT_FIELDS = ("position", "velocity", "acceleration")


@pytest.fixture(scope="module")
def fine_period():
    """The same synthetic gait sampled at 10 kHz (0.1 ms grid): the reference values."""
    mp = pytest.MonkeyPatch()
    mp.setattr(synthetic_gait, "DT", 1e-4)
    mp.setattr(synthetic_gait, "N", int(round(synthetic_gait.STEP_TIME / 1e-4)) + 1)
    try:
        return rc.ros_period_from_cycle(synthetic_gait.make_cycle())
    finally:
        mp.undo()


@pytest.mark.parametrize("rate", [100.0, 300.0, 7.3, 1000.0])
def test_points_follow_the_rate_and_close_the_period(period, rate):
    tp = rc.trajectory_period(period, rate)
    n_grid = math.ceil(period.period * rate - 1e-6)  # k / rate < P
    assert tp.n_samples == n_grid + 1  # ... and P itself
    assert np.array_equal(tp.t[:-1], np.arange(n_grid) / rate)
    assert tp.t[-1] == period.period
    assert 0.0 < tp.t[-1] - tp.t[-2] <= 1.0 / rate + 1e-12  # the last interval may be shorter
    msg = rc.joint_trajectory_msg(tp)
    ns = [p["time_from_start"]["sec"] * 10**9 + p["time_from_start"]["nanosec"]
          for p in msg["points"]]
    assert ns[:-1] == [round(k * 1e9 / rate) for k in range(n_grid)]
    assert ns[-1] == round(period.period * 1e9)
    # the looped trajectory closes: its last point is the period's last sample
    for name in JOINT_FIELDS + ("effort",):
        assert np.array_equal(getattr(tp, name)[-1], getattr(period, name)[-1]), name


def test_on_grid_points_are_the_period_samples_exactly(period):
    tp = rc.trajectory_period(period, 200.0)  # 5 ms: every 5th sample of the 1 kHz grid
    for name in JOINT_FIELDS + ("effort",):
        assert np.array_equal(getattr(tp, name), getattr(period, name)[::5]), name


def test_between_samples_the_joint_values_are_exact_not_linear(period, fine_period):
    """At 400 Hz every other point lies half-way between two 1 kHz samples; the 10 kHz
    sampling of the same gait has a sample there. Quintic Hermite of the exact samples
    matches it (measured: 6e-16 rad, 2e-12 rad/s, 4e-10 rad/s^2); linear interpolation
    (what ``resample`` does) is off by about dt^2/8 |second derivative| (4e-6 rad,
    5e-5 rad/s, 6e-4 rad/s^2)."""
    tp = rc.trajectory_period(period, 400.0)
    truth = rc.sample(fine_period, tp.t, loop=False)
    assert np.array_equal(truth.t, tp.t)
    bounds = {"position": 1e-12, "velocity": 1e-9, "acceleration": 1e-6}
    linear = rc.resample(period, 400.0)
    for name, bound in bounds.items():
        err = np.abs(getattr(tp, name) - getattr(truth, name)).max()
        assert err < bound, (name, err)
        # the test can tell: linear interpolation misses by far more
        assert np.abs(getattr(linear, name) - getattr(truth, name)).max() > 100 * bound, name
    assert np.array_equal(tp.effort, linear.effort)  # effort: linear, as sample()


def test_bag_records_the_trajectory_it_is_given(period, tmp_path):
    tp = rc.trajectory_period(period, 100.0)
    path = bagmod.write_gait_bag(period, tmp_path, "coarse", rate_hz=200.0, start_time_ns=0,
                                 trajectory=tp)
    (msg,) = [m.msg for m in bagmod.read_bag(path, topics=["/bipgait/trajectory"])]
    assert len(msg.points) == tp.n_samples == 101
    for i in (0, 37, tp.n_samples - 1):
        assert np.allclose(msg.points[i].positions, tp.position[i], atol=0)
        assert np.allclose(msg.points[i].velocities, tp.velocity[i], atol=0)
        assert np.allclose(msg.points[i].accelerations, tp.acceleration[i], atol=0)
    streamed = [m for m in bagmod.read_bag(path, topics=["/bipgait/joint_states"])]
    assert len(streamed) == 200  # the streams keep their own rate
