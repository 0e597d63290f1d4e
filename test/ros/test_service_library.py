"""The ROS-free part of the service: request checks, settings, the answer stub."""
from __future__ import annotations

import math

import pytest

from bipgait_ros.service import (
    InvalidRequest,
    InvalidSettings,
    ServiceSettings,
    check_speed,
)
from bipgait_ros.service.answer import refusal

RANGE = "valid speeds are 0.1 to 2.0 m/s"


@pytest.mark.parametrize("speed, problem", [
    (0.0, "speed 0.0 m/s is not positive"),
    (-1.0, "speed -1.0 m/s is not positive"),
    (math.nan, "speed nan m/s is not a finite number"),
    (math.inf, "speed inf m/s is not a finite number"),
    (-math.inf, "speed -inf m/s is not a finite number"),
    (0.05, "speed 0.05 m/s is below the minimum speed"),
    (2.5, "speed 2.5 m/s is above the maximum speed"),
    ("fast", "speed 'fast' is not a number"),
    (None, "speed None is not a number"),
])
def test_check_speed_says_what_is_wrong_and_what_is_valid(speed, problem):
    with pytest.raises(InvalidRequest) as err:
        check_speed(speed, 0.1, 2.0)
    assert str(err.value) == f"{problem}; {RANGE}"
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("speed", [0.1, 0.4, 2.0, 1])
def test_check_speed_accepts_the_closed_range(speed):
    assert check_speed(speed, 0.1, 2.0) == float(speed)


def test_refusal_carries_nothing_but_the_message():
    answer = refusal("speed 'x' is not a number", "x", reason="out_of_range")
    assert answer.success is False and answer.reason == "out_of_range"
    assert answer.cycle is None and answer.period is None and answer.bag_path == ""
    assert math.isnan(answer.speed)


@pytest.mark.parametrize("kwargs, word", [
    ({"min_speed": 0.0}, "min_speed"),
    ({"max_speed": math.nan}, "max_speed"),
    ({"min_speed": 1.5, "max_speed": 1.0}, "min_speed"),
    ({"stream_rate_hz": -1.0}, "stream_rate_hz"),
    ({"knots_ds": 0}, "knots_ds"),
])
def test_settings_check(kwargs, word):
    with pytest.raises(InvalidSettings, match=word):
        ServiceSettings(**kwargs).check()
    assert ServiceSettings().check() == ServiceSettings()


def test_empty_paths_mean_defaults(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    s = ServiceSettings()
    assert s.resolved_cache_dir() == tmp_path / "bipgait_ros"
    assert s.resolved_bag_dir() == tmp_path / "bipgait_ros" / "bags"
    assert s.resolved_robot_file().name == "bip.yaml"
    assert ServiceSettings(bag_dir=str(tmp_path / "b")).resolved_bag_dir() == tmp_path / "b"
