"""Garbage on every input the node (and the replayer) has: NaN, infinities and huge
values in every numeric field, parameters of the wrong type, read-only parameters, bag
paths that are not bags. Each gets a clear refusal; the node keeps serving and
streaming at its rate."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest

from faultlib import assert_one_stream_at, wait_all

NAME = "bipgait_garbage"
HUGE = 1e308


def parameter(name, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    if isinstance(value, bool):
        pv = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, int):
        pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    elif isinstance(value, float):
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    elif isinstance(value, str):
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    else:
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
    return Parameter(name=name, value=pv)


BAD_PARAMETERS = [
    *[(n, v) for n in ("min_speed", "max_speed", "stream_rate_hz", "trajectory_rate_hz")
      for v in (math.nan, math.inf, -math.inf, HUGE, -HUGE, 0.0, -1.0)],
    ("bag_periods", 10**18), ("bag_periods", 0), ("bag_periods", -3),
    ("max_queued_solves", 0), ("max_queued_solves", -(2**63)),
    ("stream_rate_hz", "fast"), ("min_speed", True), ("bag_periods", 2.5),
    ("stream_on_success", "yes"), ("max_speed", [1.0, 2.0]), ("max_queued_solves", "many"),
    ("knots_ds", 3), ("cache_dir", "/tmp/elsewhere"), ("solver_workers", 10**6),
]


def test_bad_parameters_are_refused_and_the_node_keeps_serving(fault_node, clients):
    from rcl_interfaces.srv import SetParameters

    proc = fault_node(NAME)
    assert clients.get_gait(f"/{NAME}/get_gait", 0.4).success  # streaming 0.4 m/s
    client = clients.client(SetParameters, f"/{NAME}/set_parameters")
    futures = [client.call_async(SetParameters.Request(parameters=[parameter(n, v)]))
               for n, v in BAD_PARAMETERS]
    for (name, value), response in zip(BAD_PARAMETERS, wait_all(futures, 60.0)):
        result = response.results[0]
        assert result.successful is False, (name, value)
        assert result.reason, (name, value)
        assert (name in result.reason or "type" in result.reason.lower()
                or "read-only" in result.reason), (name, value, result.reason)
    r = clients.get_gait(f"/{NAME}/get_gait", 0.5)
    assert r.success and r.from_cache and "valid speeds are 0.1 to 2.0" in clients.get_gait(
        f"/{NAME}/get_gait", math.nan).message  # the range is unchanged
    assert_one_stream_at(clients, NAME, 200.0)
    assert proc.popen.poll() is None


def test_bad_goal_speeds_are_refused(fault_node, clients):
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient

    from bipgait_interfaces.action import ComputeGait

    name = "bipgait_garbage_goal"
    proc = fault_node(name)
    action = ActionClient(clients.node, ComputeGait, f"/{name}/compute_gait")
    try:
        assert action.wait_for_server(timeout_sec=30)
        for speed in (math.nan, math.inf, -math.inf, HUGE, -HUGE, 5e-324):
            (handle,) = wait_all([action.send_goal_async(ComputeGait.Goal(speed=speed))], 30.0)
            (res,) = wait_all([handle.get_result_async()], 30.0)
            assert res.status == GoalStatus.STATUS_ABORTED, speed
            assert not res.result.success, speed
            assert "valid speeds are 0.1 to 2.0 m/s" in res.result.message, res.result.message
    finally:
        action.destroy()
    assert clients.get_gait(f"/{name}/get_gait", 0.4).success
    assert proc.popen.poll() is None


REPLAY_ARGS = [
    (["../../etc"], "../../etc is"),
    (["/etc/passwd"], "neither a rosbag2 directory nor an .mcap file"),
    (["a/b/../../c.mcap"], "neither a rosbag2 directory nor an .mcap file"),
    (["x", "--rate", "nan"], "--rate nan must be a finite number > 0"),
    (["x", "--rate", "-2"], "--rate -2 must be a finite number > 0"),
    (["x", "--rate", "inf"], "--rate inf must be a finite number > 0"),
    (["x", "--delay=-inf"], "--delay -inf must be a finite number >= 0"),
]


@pytest.mark.parametrize("args, problem", REPLAY_ARGS)
def test_replay_refuses_bad_arguments_in_one_line(args, problem, venv_bin, ros_env):
    done = subprocess.run([str(venv_bin / "bipgait"), "replay", *args], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert problem in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


@pytest.mark.parametrize("params, problem", [
    (["bag:=../../etc/nothing"], "../../etc/nothing is"),
    (["bag:=/etc/passwd"], "neither a rosbag2 directory"),
    (["bag:=x", "rate:=nan"], "must be a finite number > 0"),
    (["bag:=x", "rate:=fast"], "rate"),
])
def test_replay_node_refuses_bad_parameters(params, problem, ros_env):
    args = []
    for p in params:
        args += ["-p", p]
    done = subprocess.run([sys.executable, "-m", "bipgait_ros.ros.replay", "--ros-args", *args],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    out = done.stdout + done.stderr
    assert problem in out and "Traceback" not in out, out
