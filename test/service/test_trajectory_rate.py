"""``trajectory_rate_hz``: the served JointTrajectory (answer, bag) on a coarse grid with
exact derivatives, on the real 0.4 m/s gait (``solved_04``), without ROS."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy.interpolate import BPoly

from bipgait_ros.export.bag import read_bag
from bipgait_ros.export.ros_convention import joint_trajectory_msg
from bipgait_ros.service import InvalidSettings, ServiceSettings

VALID_RANGE = "0 < trajectory_rate_hz <= 1000 Hz"
# Quintic Hermite interpolation of the 100 Hz trajectory vs the 1 kHz period's positions,
# 0.4 m/s: measured 1.60e-5, 2.88e-5, 1.31e-5, 1.90e-5, 3.45e-5, 1.59e-5 rad (l_hip .. r_ankle;
# docs/NODE.md), largest in the 29 ms double supports. The bound leaves room for a re-solve.
POSITION_BOUND_RAD = 1e-4


@pytest.mark.parametrize("bad", [0.0, -100.0, math.nan, math.inf, 1000.5, 5000.0, "fast", True])
def test_invalid_trajectory_rate_is_refused_with_the_range(bad):
    with pytest.raises(InvalidSettings) as err:
        ServiceSettings(trajectory_rate_hz=bad).check()
    assert f"trajectory_rate_hz = {bad!r}" in str(err.value)
    assert VALID_RANGE in str(err.value)


@pytest.mark.parametrize("good", [1000.0, 100.0, 0.5, 250])
def test_valid_trajectory_rates(good):
    assert ServiceSettings(trajectory_rate_hz=good).check().trajectory_rate_hz == good
    assert ServiceSettings().trajectory_rate_hz == 100.0


def test_run_time_change_is_checked(make_service):
    svc = make_service()
    with pytest.raises(InvalidSettings, match=VALID_RANGE):
        svc.update_settings(ServiceSettings(cache_dir=svc.settings.cache_dir,
                                            bag_dir=svc.settings.bag_dir,
                                            trajectory_rate_hz=2000.0))
    assert svc.settings.trajectory_rate_hz == 100.0


def _times(trajectory) -> np.ndarray:
    return np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"]
                     for p in joint_trajectory_msg(trajectory)["points"]])


def _bag_trajectory(bag_path):
    (msg,) = [m.msg for m in read_bag(bag_path, topics=["/bipgait/trajectory"])]
    return msg


def test_answer_and_bag_carry_the_same_coarse_trajectory(make_service):
    svc = make_service()
    answer = svc.get_gait(0.4)
    assert answer.success, answer.message
    period, tp = answer.period, answer.trajectory
    n_grid = math.ceil(period.period * 100.0 - 1e-6)
    assert tp.n_samples == n_grid + 1  # 164 points for 1623 samples of 1.62 s
    assert period.n_samples > 9 * tp.n_samples
    t = _times(tp)
    assert np.allclose(np.diff(t[:-1]), 0.01, atol=1e-9)  # 10 ms apart ...
    assert t[-1] == pytest.approx(period.period, abs=1e-9)  # ... and the period's end
    assert 0.0 < t[-1] - t[-2] <= 0.01 + 1e-9
    bag = _bag_trajectory(answer.bag_path)
    assert len(bag.points) == tp.n_samples
    for i, point in enumerate(bag.points):
        assert list(point.positions) == tp.position[i].tolist()
        assert list(point.velocities) == tp.velocity[i].tolist()
        assert list(point.accelerations) == tp.acceleration[i].tolist()
        assert list(point.effort) == tp.effort[i].tolist()
    assert svc.get_gait(0.4).trajectory is tp  # built once per gait and rate


def test_quintic_interpolation_of_the_trajectory_reproduces_the_period(make_service):
    """What joint_trajectory_controller does between two points (quintic from positions,
    velocities, accelerations; scipy's BPoly, independent of the library) lands on the
    1 kHz period's positions."""
    answer = make_service().get_gait(0.4)
    period, tp = answer.period, answer.trajectory
    errors = []
    for j in range(6):
        spline = BPoly.from_derivatives(tp.t, np.stack(
            [tp.position[:, j], tp.velocity[:, j], tp.acceleration[:, j]], axis=1))
        errors.append(np.abs(spline(period.t) - period.position[:, j]).max())
    assert max(errors) < POSITION_BOUND_RAD, errors
    # with the points alone (linear, as without velocities) it would be far off
    linear = max(np.abs(np.interp(period.t, tp.t, tp.position[:, j])
                        - period.position[:, j]).max() for j in range(6))
    assert linear > 10 * POSITION_BOUND_RAD


def test_changing_the_rate_at_run_time_gives_a_new_trajectory_and_bag(make_service):
    svc = make_service()
    first = svc.get_gait(0.4)
    svc.update_settings(ServiceSettings(cache_dir=svc.settings.cache_dir,
                                        bag_dir=svc.settings.bag_dir, trajectory_rate_hz=50.0))
    second = svc.get_gait(0.4)
    assert second.from_cache
    assert second.trajectory.n_samples == math.ceil(second.period.period * 50.0 - 1e-6) + 1
    assert second.bag_path != first.bag_path and second.bag_path.endswith("_t50hz")
    assert len(_bag_trajectory(second.bag_path).points) == second.trajectory.n_samples
    assert os.path.isdir(first.bag_path)  # the other recording stays as it was
    assert len(_bag_trajectory(first.bag_path).points) == first.trajectory.n_samples
