"""Issue 10's scenario through ``~/cmd_vel``: a node streaming 0.4 m/s (GetGait) commanded
to 0.8, 1.3, 0.4 and 0 m/s produces one continuous stream, and its bag equals it.

A node of its own on the default options (the name and client of test_walking_node.py,
which has stopped its node by then). Every step is a packaged one (the transitions between
neighbouring atlas speeds, chained; the stop from 0.4 m/s), the cycles come from the seed
table: nothing is solved (checked in its log). Last, a walk from rest stopped by SIGINT
while it walks: a clean exit, its bag written.
"""
from __future__ import annotations

import time

import pytest

from test_walking_node import (NS, RATE, Client, assert_bags_hold_the_stream, assert_continuous,
                               assert_odometry_continuous, start_walk_node, wait_for)

SPEEDS = (0.8, 1.3, 0.4, 0.0)


def _twist(speed):
    from geometry_msgs.msg import Twist

    t = Twist()
    t.linear.x = float(speed)
    return t


@pytest.fixture(scope="module")
def commanded(request, ros_env, test_tmp_dir, ros_node):
    from bipgait_interfaces.srv import GetGait

    proc, bags = start_walk_node(request, ros_env, test_tmp_dir, "cmd_vel", ["-p", f"stream_rate_hz:={RATE}"])
    client = None
    try:
        client = Client("bipgait_cmd_vel_test_client")
        r = client.call(GetGait, f"{NS}/get_gait", GetGait.Request(speed=0.4), timeout=300.0)
        assert r.success, r.message
        wait_for(lambda: len(client.js) > RATE, 30.0, "the 0.4 m/s stream")
        for speed in SPEEDS:
            client.cmd_vel.publish(_twist(speed))
            if speed:  # walking at it: a cycle step of that speed has begun
                wait_for(lambda: (m := client.last_state()) is not None and m.step_kind == "cycle"
                         and m.current_speed == pytest.approx(speed, abs=1e-3), 120.0, f"a {speed} m/s cycle")
        wait_for(lambda: (m := client.last_state()) is not None and m.state == "idle", 120.0, "rest")
        wait_for(lambda: list(bags.glob("walk_*")), 60.0, "the walk's bag")
        time.sleep(0.5)
        with client.lock:
            out = {"js": [m for _, m in client.js], "odom": [m for _, m in client.odom],
                   "states": [m for _, m in client.states], "bags": bags, "proc": proc, "client": client}
        yield out
    finally:
        if client is not None:
            client.close()
        proc.stop()


@pytest.fixture(scope="module")
def scenario_parts(walk_planner, packaged_step):
    """The ROS periods of every step the scenario can walk: cycles 0.4-1.3 m/s, the
    transitions between neighbours up and down, the stop from 0.4 m/s."""
    from bipgait_ros.export import ros_convention as rc
    from bipgait_ros.gait.steps import Step

    grid = [round(0.4 + 0.1 * k, 1) for k in range(10)]
    steps = [Step.from_cycle(walk_planner.cycle(v)) for v in grid]
    steps += [packaged_step("transition", a, b) for a, b in zip(grid, grid[1:])]
    steps += [packaged_step("transition", b, a) for a, b in zip(grid, grid[1:])]
    steps.append(packaged_step("stop", 0.4, 0.0))
    return [rc.ros_step_period(s, k) for s in steps for k in (0, 1)]


def test_the_stream_is_one_continuous_walk_through_every_speed(commanded, scenario_parts):
    assert_continuous(commanded["js"], scenario_parts)
    assert_odometry_continuous(commanded["odom"], scenario_parts)
    x = [m.pose.pose.position.x for m in commanded["odom"]]
    assert x[-1] - x[0] > 3.0  # (not monotonic: the stop's last double support settles the hip back)
    # the planned steps and phases: cycles at every commanded speed, transitions, the stop
    cycles = {round(m.current_speed, 3) for m in commanded["states"] if m.phase and m.step_kind == "cycle"}
    assert {0.4, 0.8, 1.3} <= cycles, cycles
    kinds = [m.step_kind for m in commanded["states"] if m.phase]
    assert "transition" in kinds and kinds[-1] == "stop"
    assert commanded["states"][-1].state == "idle"


def test_the_node_solved_nothing(commanded):
    log = commanded["proc"].output()
    assert "[walk steps] stop 0.400 -> 0.000 m/s: stored step" in log
    solved = [line for line in log.splitlines() if "[walk steps]" in line and "(from " in line]
    assert solved == [], solved


def test_the_walk_bag_equals_the_stream(commanded):
    bags = sorted(commanded["bags"].glob("walk_*"))
    assert len(bags) == 1
    assert_bags_hold_the_stream(bags, commanded["js"])


def test_stopped_while_walking_the_node_exits_cleanly_and_records_the_walk(commanded):
    """After the scenario (its tests above have read what they check): a new walk from
    rest, and SIGINT while it walks. The node exits 0 within 10 s, the interrupted walk's
    bag is written, and nothing is logged as an error on the way out (the walk state
    published once the context was shut down used to be)."""
    client, proc, bags = commanded["client"], commanded["proc"], commanded["bags"]
    r = client.set_speed(0.4)
    assert r.accepted, r.reason
    wait_for(lambda: (m := client.last_state()) is not None and m.step_kind == "cycle", 60.0, "a 0.4 m/s cycle")
    assert proc.stop() == 0 and not proc.killed, "the node did not exit 0 on SIGINT within 10 s"
    assert len(list(bags.glob("walk_*"))) == 2
    errors = [line for line in proc.output().splitlines() if "[ERROR]" in line]
    assert errors == [], errors
