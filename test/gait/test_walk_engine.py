"""The walk engine's rules (gait/walk_engine.py) and the walk as a stream samples it
(export/walk_stream.py), on real verified steps: the 0.4 and 0.5 m/s cycles from the seed
table, the transition between them and the start into 0.4 m/s (packaged steps, read, not
solved: the session's ``walk_steps`` and ``packaged_step``).

The step source here hands out those steps through futures the test completes, so that
the timing rules (ready in time or not, failure, supersession, timeout) are exercised
deterministically; the node tests (test/ros/test_walking_node.py) run the real source.
"""
from __future__ import annotations

import math
from concurrent.futures import Future

import numpy as np
import pytest

from bipgait_ros.export import ros_convention as rc
from bipgait_ros.export.walk_stream import WalkSampler
from bipgait_ros.gait.pipeline import GaitFailure
from bipgait_ros.gait.steps import Step
from bipgait_ros.gait.walk import WalkPlanner
from bipgait_ros.gait.walk_engine import EngineState, Route, SpeedRequest, WalkEngine

HORIZON = 0.15


class Source:
    """Routes as futures the test settles; check_speed is WalkPlanner's own."""

    def __init__(self):
        self.limits = WalkPlanner(None)
        self.asked: list[tuple[float, float, Future]] = []
        self.cancelled: list[Future] = []

    def check_speed(self, speed):
        return self.limits.check_speed(speed)

    def route(self, a, b):
        f = Future()
        self.asked.append((a, b, f))
        return f

    def cancel(self, future):
        self.cancelled.append(future)


@pytest.fixture
def steps(walk_steps):
    a, b, transition = walk_steps
    return Step.from_cycle(a), Step.from_cycle(b), transition


def walking(steps, **kw):
    source = Source()
    events = []
    engine = WalkEngine(source, HORIZON, on_change=events.append, **kw)
    engine.begin(steps[0])
    return engine, source, events


@pytest.mark.parametrize("speed, says", [
    (math.nan, "finite"), (float("inf"), "finite"), (5.0, "out of range"), (-0.4, "out of range"),
    (0.05, "out of range"), ("fast", "finite number"),
])
def test_bad_speeds_are_refused_with_what_is_valid(steps, speed, says):
    engine, source, events = walking(steps)
    response = engine.command(SpeedRequest(speed)).result(timeout=0)
    assert not response.accepted and says in response.reason
    assert "give 0 (stop) or a speed in [0.2, 1.6]" in response.reason or "finite" in response.reason
    assert source.asked == [] and engine.target == 0.4 and events[-1] == response.reason


def test_a_change_starts_at_the_first_boundary_after_its_route_is_ready(steps):
    cycle_a, cycle_b, transition = steps
    engine, source, events = walking(steps)
    answer = engine.command(SpeedRequest(0.5, 0.1))
    assert source.asked[0][:2] == (0.4, 0.5) and not answer.done()
    assert engine.target == 0.5 and engine.current_speed() == pytest.approx(cycle_a.speed)
    pending = engine.planned(0.1)[-1]
    assert (pending.kind, pending.committed, math.isnan(pending.duration)) == ("transition", False, True)
    # not ready: the walk goes on in 0.4 m/s cycles, step after step
    t_step = cycle_a.step_time
    for k in range(1, 4):
        engine.advance(k * t_step - 0.01)
    assert [s.kind for s in engine.walk.steps] == ["cycle"] * 4
    assert {s.to_speed for s in engine.walk.steps} == {0.4}
    source.asked[0][2].set_result(Route(0.4, 0.5, (transition,), cycle_b))
    assert not answer.done()  # solved between boundaries: it waits for the next one
    n = len(engine.walk.steps)
    boundary = engine.duration
    engine.advance(boundary - HORIZON + 1e-3)
    response = answer.result(timeout=0)
    assert response.accepted and response.start_step == n and response.start_time == pytest.approx(boundary)
    assert [s.kind for s in engine.walk.steps[n:]] == ["transition", "cycle"]
    assert engine.walk.steps[-1].to_speed == 0.5 and engine.target == 0.5
    assert [p.kind for p in response.planned if p.index >= n] == ["transition", "cycle"]
    assert all(p.committed for p in response.planned)
    assert engine.walk.verify()["passed"]
    # the change never touched the steps committed before it
    assert all(s is cycle_a for s in engine.walk.steps[:n])
    assert engine.state(boundary + 0.01) == EngineState.WALKING
    assert engine.current_speed(boundary + 0.01) == pytest.approx(transition.speed)


def test_a_speed_off_the_grid_is_walked_at_the_nearest_grid_speed_and_the_answer_says_so(steps):
    cycle_a, cycle_b, transition = steps
    engine, source, events = walking(steps)
    answer = engine.command(SpeedRequest(0.53, 0.1))
    assert source.asked[0][:2] == (0.4, 0.5)  # 0.53 m/s asked as the grid's 0.5
    source.asked[0][2].set_result(Route(0.4, 0.5, (transition,), cycle_b))
    engine.advance(engine.duration - HORIZON + 1e-3)
    response = answer.result(timeout=0)
    assert response.accepted and response.speed == 0.5
    assert response.reason.startswith("0.53 m/s is walked as 0.50 m/s (the nearest speed of the walk's grid); 0.50 m/s")
    # a command on the grid says nothing of it; one already walked answers at once
    again = engine.command(SpeedRequest(0.5)).result(timeout=0)
    assert again.accepted and again.reason == "walking at 0.50 m/s already"
    near = engine.command(SpeedRequest(0.48)).result(timeout=0)
    assert near.reason == "0.48 m/s is walked as 0.50 m/s (the nearest speed of the walk's grid); walking at 0.50 m/s already"


def test_a_failed_route_keeps_the_current_gait_and_says_why(steps):
    engine, source, events = walking(steps)
    answer = engine.command(SpeedRequest(0.5))
    source.asked[0][2].set_exception(GaitFailure("infeasible", "no feasible optimum for the transition"))
    response = answer.result(timeout=0)
    assert not response.accepted and "keeping 0.40 m/s" in response.reason and "infeasible" in response.reason
    assert engine.target == 0.4 and events[-1] == response.reason
    engine.advance(3.0)
    assert {(s.kind, s.to_speed) for s in engine.walk.steps} == {("cycle", 0.4)}


def test_a_route_that_does_not_continue_the_walk_is_dropped(steps):
    cycle_a, cycle_b, transition = steps
    engine, source, events = walking(steps)
    answer = engine.command(SpeedRequest(0.5))
    # the transition leads into 0.5 m/s; a 0.4 m/s cycle after it is a jump at the junction
    source.asked[0][2].set_result(Route(0.4, 0.5, (transition,), cycle_a))
    engine.advance(engine.duration)
    response = answer.result(timeout=0)
    assert not response.accepted and "does not continue" in response.reason
    assert all(s is cycle_a for s in engine.walk.steps)


def test_a_later_command_supersedes_and_a_slow_route_times_out(steps):
    now = [0.0]
    engine, source, events = walking(steps, solve_timeout_s=5.0, clock=lambda: now[0])
    first = engine.command(SpeedRequest(0.5))
    second = engine.command(SpeedRequest(0.7))
    assert "superseded" in first.result(timeout=0).reason and source.cancelled == [source.asked[0][2]]
    now[0] = 6.0
    engine.advance(0.5)
    response = second.result(timeout=0)
    assert not response.accepted and "not solved within 5 s" in response.reason
    assert engine.target == 0.4 and source.cancelled[-1] is source.asked[1][2]
    same = engine.command(SpeedRequest(0.4)).result(timeout=0)
    assert same.accepted and same.start_step == 0 and "already" in same.reason


def test_stop_and_start_routes_are_asked_from_and_to_rest(steps):
    engine, source, _ = walking(steps)
    engine.command(SpeedRequest(0.0))
    assert source.asked[-1][:2] == (0.4, 0.0)
    assert engine.planned()[-1].kind == "stop"
    idle = WalkEngine(Source())
    assert idle.state() == EngineState.IDLE and idle.step_index(0.0) == -1
    idle.command(SpeedRequest(0.5))
    assert idle.source.asked[-1][:2] == (0.0, 0.5) and idle.planned()[-1].kind == "start"
    assert idle.command(SpeedRequest(0.0)).result(timeout=0).accepted  # drops the start


def _continuity(batch, dt):
    """Largest jump of each quantity between consecutive samples, over what its rate allows."""
    out = {}
    for name, value, rate, accel in (("position", batch.position, batch.velocity, batch.acceleration),
                                     ("base", batch.base_pose, batch.base_rate, batch.base_accel)):
        jump = np.abs(np.diff(value, axis=0))
        allowed = dt * np.maximum(np.abs(rate[1:]), np.abs(rate[:-1])) + 0.5 * dt**2 * np.maximum(
            np.abs(accel[1:]), np.abs(accel[:-1])).max(axis=0)
        out[name] = float((jump - allowed).max())
    dv = np.abs(np.diff(batch.velocity, axis=0))
    out["velocity"] = float((dv - dt * np.abs(batch.acceleration).max(axis=0) * 1.5).max())
    return out


def test_the_sampled_walk_is_continuous_and_equals_the_walk_export(steps):
    cycle_a, cycle_b, transition = steps
    engine, source, _ = walking(steps)
    engine.command(SpeedRequest(0.5))
    source.asked[0][2].set_result(Route(0.4, 0.5, (transition,), cycle_b))
    sampler = WalkSampler(engine)
    rate = 200.0
    times = np.arange(0, 700) / rate  # 3.5 s: 0.4 cycles, the transition, 0.5 cycles
    batches = [sampler.sample(times[i:i + 20]) for i in range(0, len(times), 20)]
    stream = rc.concatenate(batches, times)
    kinds = [engine.walk.steps[k].kind for k in sorted({int(k) for k in
                                                        np.searchsorted(engine.start_times, times, "right") - 1})]
    assert "transition" in kinds and kinds[-1] == "cycle" and engine.walk.steps[-1].to_speed == 0.5
    jumps = _continuity(stream, 1.0 / rate)
    assert all(v <= 1e-6 for v in jumps.values()), jumps
    assert np.all(np.diff(stream.base_pose[:, 0]) > 0)  # odometry advances, no jump back
    # the same values as the whole walk's export (what a walk bag records)
    steps_used = engine.walk.steps
    whole = rc.ros_period_from_walk(steps_used, engine.walk.x_offsets)
    ref = rc.sample(whole, times, loop=False)
    for name in ("position", "velocity", "effort", "base_pose", "l_wrench", "r_wrench"):
        np.testing.assert_allclose(getattr(stream, name), getattr(ref, name), atol=1e-9, err_msg=name)
    # a step or phase switch in every batch that has one, and the phase of each row
    assert len(sampler.indices) == 20


def test_from_rest_a_route_is_committed_when_solved_at_walk_time_zero(steps, packaged_step):
    """Nothing streams at rest, so the first route (the start step, then its cycle) goes in
    as soon as it is solved."""
    cycle_a = steps[0]
    start = packaged_step("start", 0.0, 0.4)
    engine = WalkEngine(Source(), HORIZON)
    answer = engine.command(SpeedRequest(0.4))
    assert engine.state() == EngineState.IDLE and not engine.walk.steps
    engine.source.asked[0][2].set_result(Route(0.0, 0.4, (start,), cycle_a))
    response = answer.result(timeout=0)
    assert response.accepted and (response.start_step, response.start_time) == (0, 0.0)
    assert engine.state(0.01) == EngineState.START_STEP and engine.speed == 0.4
    assert engine.state(start.step_time + 0.01) == EngineState.WALKING
    engine.advance(2.0)
    assert engine.duration >= 2.0 + HORIZON and engine.walk.verify()["passed"]
    assert [s.kind for s in engine.walk.steps[:2]] == ["start", "cycle"]
