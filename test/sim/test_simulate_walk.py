"""A walk tracked in MuJoCo: the library path (check_walk) and `bipgait simulate --walk`.

The library path is checked on four cycle steps of the 0.4 m/s gait (a valid walk: each
cycle step ends in the next one's start state) against the looped gait; the command line
on a walk from rest to rest made of the packaged start and stop steps (no solve).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from bipgait_ros.cli import main
from bipgait_ros.gait.steps import Step
from bipgait_ros.gait.walk import Walk
from bipgait_ros.sim.check import check_walk
from bipgait_ros.sim.model import SimSettingsError
from bipgait_ros.sim.simulate import SimSettings, simulate


@pytest.fixture(scope="module")
def cycle_walk(served):
    walk = Walk()
    for _ in range(4):
        walk.append(Step.from_cycle(served(0.4)))
    return walk


def test_a_walk_of_cycle_steps_tracks_the_looped_gait(cycle_walk, cycle_04):
    """Four cycle steps are two periods of the gait: the walk's reference (built as its
    bag is, ros_period_from_walk) is the looped period's (built as the node streams it),
    and the robot does the same."""
    run, metrics, extra = check_walk(cycle_walk)
    looped = simulate(cycle_04, SimSettings(periods=2))
    assert run.t.shape == looped.t.shape
    for field in ("qpos", "qvel", "ctrl", "wrench"):
        assert np.allclose(getattr(run.ref, field), getattr(looped.ref, field), atol=1e-8), field
    # contact flags take the nearest sample: half-way between two (times summed over other
    # steps) they may differ by rounding, only next to a switch
    differ = np.flatnonzero((run.ref.contact != looped.ref.contact).any(axis=1))
    switches = np.flatnonzero(np.diff(looped.ref.contact.astype(int), axis=0).any(axis=1))
    assert all(np.abs(switches - k).min() <= 1 for k in differ), differ
    assert not run.fell and not looped.fell
    # the same reference to 1e-9 N m gives the same motion up to the contacts' sensitivity
    assert np.abs(run.qpos - looped.qpos).max() < 0.01
    assert metrics["speed"]["commanded_m_s"] == pytest.approx(0.4, abs=1e-3)
    assert extra["inverse_dynamics"]["max_abs_torque_error_Nm"] < 1e-6
    steps = metrics["steps"]
    assert [s["kind"] for s in steps] == ["cycle"] * 4 and all(s["completed"] for s in steps)
    t_step = cycle_04.step_time
    assert [s["start_s"] for s in steps] == pytest.approx([k * t_step for k in range(4)])
    assert max(s["max_abs_error_rad"] for s in steps) == pytest.approx(metrics["tracking"]["max_abs_rad"])
    assert sum(s["slip_m"] for s in steps) == pytest.approx(metrics["slip"]["total_m"], rel=1e-6)


def test_a_walk_is_simulated_once(cycle_walk):
    with pytest.raises(SimSettingsError, match="periods must be 1"):
        check_walk(cycle_walk, SimSettings(periods=2))


def test_simulate_walk_from_rest_to_rest(tmp_path, capsys):
    """`bipgait simulate --walk` on a real plan: from rest into 0.4 m/s and back to rest
    (the packaged start and stop steps, re-verified: no solve), tracked to its end."""
    out = tmp_path / "walk"
    code = main(["simulate", "--walk", "0:0.4,2:0", "--out", str(out), "--no-animation"])
    assert code == 0, capsys.readouterr().err
    assert "walked it to the end" in capsys.readouterr().out
    doc = json.loads((out / "sim.json").read_text())
    assert doc["plan"] == [{"step": 0, "speed": 0.4}, {"step": 2, "speed": 0.0}]
    assert doc["settings"]["periods"] == 1
    kinds = [g["kind"] for g in doc["gait"]]
    assert kinds[0] == "start" and kinds[-1] == "stop" and set(kinds[1:-1]) == {"cycle"}, kinds
    result = doc["result"]
    assert result["fell"] is False
    assert len(result["steps"]) == len(kinds) and all(s["completed"] for s in result["steps"])
    assert doc["inverse_dynamics"]["max_abs_torque_error_Nm"] < 1e-6
    for name in ("joints.png", "ground_forces.png"):
        assert (out / name).stat().st_size > 10_000


@pytest.mark.parametrize("args, words", [
    (["--walk", "0:0.4,4:0", "--periods", "3"], "a walk is simulated once"),
    (["--walk", "0:0.4"], "a plan ends with a stop"),
    (["--walk", "0:0.4,x"], "give STEP:SPEED"),
    (["--walk", "0:9,4:0"], "out of range"),
])
def test_bad_walk_arguments_say_what_is_valid(args, words, tmp_path, capsys):
    code = main(["simulate", *args, "--out", str(tmp_path / "x")])
    assert code == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_speed_and_walk_exclude_each_other(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--speed", "0.4", "--walk", "0:0.4,4:0", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
