"""The bipgait node in its own process, over real (loopback-only) DDS."""
from __future__ import annotations

import math
import subprocess

import pytest

VALID_RANGE = "valid speeds are 0.1 to 2.0 m/s"  # config/bipgait_node.yaml

BAD_SPEEDS = [
    pytest.param(0.0, "not positive", id="zero"),
    pytest.param(-0.5, "not positive", id="negative"),
    pytest.param(math.nan, "not a finite number", id="nan"),
    pytest.param(math.inf, "not a finite number", id="inf"),
    pytest.param(-math.inf, "not a finite number", id="minus-inf"),
    pytest.param(0.05, "below the minimum speed", id="below-min"),
    pytest.param(2.5, "above the maximum speed", id="above-max"),
]


def test_service_answers(call_get_gait):
    response = call_get_gait(0.0)
    assert response.success is False and response.message


@pytest.mark.parametrize("speed, problem", BAD_SPEEDS)
def test_bad_speed_is_refused_with_reason_and_range(call_get_gait, speed, problem):
    response = call_get_gait(speed)
    assert response.success is False
    assert problem in response.message
    assert VALID_RANGE in response.message
    assert response.trajectory.points == []
    assert response.bag_path == ""


def test_cli_request_prints_the_answer(bipgait_node, ros_env, venv_bin):
    done = subprocess.run([str(venv_bin / "bipgait"), "request", "--speed", "nan", "--timeout", "20"],
                          env=ros_env, stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 1, done.stderr  # answered, not a success
    assert "success: false" in done.stdout
    assert f"not a finite number; {VALID_RANGE}" in done.stdout


def test_cli_request_without_node_times_out(ros_env, venv_bin):
    done = subprocess.run([str(venv_bin / "bipgait"), "request", "--speed", "0.4", "--timeout", "1",
                           "--service", "/nobody/get_gait"],
                          env=ros_env, stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 3
    assert "did not appear within 1 s" in done.stderr


def _set_double_parameter(ros_node, name: str, value: float):
    """set_parameters on the session node; the SetParametersResult."""
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = ros_node.create_client(SetParameters, "/bipgait/set_parameters")
    try:
        assert client.wait_for_service(timeout_sec=20.0)
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
        future = client.call_async(
            SetParameters.Request(parameters=[Parameter(name=name, value=pv)]))
        rclpy.spin_until_future_complete(ros_node, future, timeout_sec=20.0)
        return future.result().results[0]
    finally:
        ros_node.destroy_client(client)


def test_parameter_change_to_an_invalid_range_is_refused(bipgait_node, ros_node,
                                                         call_get_gait):
    result = _set_double_parameter(ros_node, "min_speed", 5.0)
    assert result.successful is False
    assert "min_speed" in result.reason and "max_speed" in result.reason
    # unchanged: the range is still 0.1 to 2.0
    assert VALID_RANGE in call_get_gait(0.0).message


def test_invalid_trajectory_rate_is_refused_with_the_range(bipgait_node, ros_node):
    result = _set_double_parameter(ros_node, "trajectory_rate_hz", 2000.0)
    assert result.successful is False
    assert "0 < trajectory_rate_hz <= 1000 Hz" in result.reason, result.reason
    assert _set_double_parameter(ros_node, "trajectory_rate_hz", 100.0).successful  # the default
