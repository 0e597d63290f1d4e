"""`bipgait simulate` and the closed-loop run: outputs, fall detection, bad input."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from PIL import Image

from bipgait_ros.cli import main
from bipgait_ros.sim.controller import TrackingGains
from bipgait_ros.sim.metrics import run_metrics
from bipgait_ros.sim.simulate import SimSettings, simulate

FIELDS = ("fell", "fall_time_s", "periods_walked", "speed", "tracking", "slip", "contact",
          "torque", "energy")


def test_simulate_at_0_4_writes_its_outputs(tmp_path, venv_bin, ros_env):
    out = tmp_path / "sim04"
    done = subprocess.run([str(venv_bin / "bipgait"), "simulate", "--speed", "0.4", "--periods", "2",
                           "--out", str(out)], env=ros_env, stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "walked 2 periods" in done.stdout
    doc = json.loads((out / "sim.json").read_text())
    res = doc["result"]
    assert all(k in res for k in FIELDS)
    assert res["fell"] is False and res["fall_time_s"] is None
    assert res["periods_walked"] == pytest.approx(2.0, abs=1e-3)
    assert res["speed"]["commanded_m_s"] == 0.4
    assert 0.2 < res["speed"]["achieved_m_s"] < 0.6
    assert 0.0 < res["tracking"]["rms_rad"] <= res["tracking"]["max_abs_rad"] < 0.5
    assert set(res["tracking"]["per_joint"]) == {"l_hip_pitch", "l_knee_pitch", "l_ankle_pitch",
                                                 "r_hip_pitch", "r_knee_pitch", "r_ankle_pitch"}
    assert res["slip"]["total_m"] >= 0.0
    for foot in ("left", "right"):
        timing = res["contact"]["feet"][foot]
        assert timing["lift_off"]["reference_events"] >= 1
        assert 0.5 < timing["agreement"] <= 1.0
    torque = res["torque"]
    assert all(torque["peak_abs_Nm"][j] <= torque["limits_Nm"][j] + 1e-9 for j in torque["limits_Nm"])
    assert res["energy"]["total_J"] > 0
    assert doc["inverse_dynamics"]["max_abs_torque_error_Nm"] < 1e-6
    assert doc["settings"]["gains"] == {"kp": [3000.0, 3000.0, 1000.0], "kd": [60.0, 60.0, 10.0],
                                        "trunk_kp": 8000.0, "trunk_kd": 400.0}
    for name in ("joints.png", "ground_forces.png"):
        assert (out / name).stat().st_size > 10_000
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames > 20


def test_zero_gains_fall_and_the_fall_is_reported(cycle_04):
    off = TrackingGains(kp=0.0, kd=0.0, trunk_kp=0.0, trunk_kd=0.0)
    run = simulate(cycle_04, SimSettings(periods=2, gains=off))
    assert run.fell and run.fall_time is not None
    assert run.fall_time < 2 * run.period.period
    assert run.t.shape[0] == pytest.approx(run.fall_time / run.dt, abs=1)
    m = run_metrics(run)
    assert m["fell"] and m["fall_period"] < 2.0 and m["fall_reason"]
    # the default gains on the same gait do not fall in those 2 periods
    ok = simulate(cycle_04, SimSettings(periods=2))
    assert not ok.fell and ok.duration == pytest.approx(2 * ok.period.period, abs=ok.dt)
    assert np.all(np.abs(ok.tau) <= ok.biped.torque_limits() + 1e-9)


@pytest.mark.parametrize("args, words", [
    (["--cone", "soft"], "invalid choice"),
    (["--timestep", "0"], "timestep must be in (0, 0.01]"),
    (["--kp", "1,2"], "expected 1 or 3 comma-separated numbers"),
    (["--solref", "0.02"], "expected 2 comma-separated numbers"),
    (["--kd", "-5"], "kd must be one non-negative number"),
    (["--periods", "0"], "periods must be a positive integer"),
])
def test_bad_simulate_arguments_say_what_is_valid(args, words, tmp_path, capsys):
    try:
        code = main(["simulate", "--speed", "0.4", "--out", str(tmp_path / "x"), *args])
    except SystemExit as exc:  # argparse
        code = exc.code
    assert code == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_the_servo_applies_the_pd_law_clamped(robot):
    """MuJoCo's affine servos apply tau_ref + Kp (q_ref - q) + Kd (dq_ref - dq), clamped."""
    import mujoco

    from bipgait_ros.sim.controller import TrackingController
    from bipgait_ros.sim.model import build

    biped = build(robot)
    ctl = TrackingController(TrackingGains(kp=(3000.0, 2000.0, 1000.0), kd=(50.0, 40.0, 5.0),
                                           trunk_kp=0.0, trunk_kd=0.0), biped)
    rng = np.random.default_rng(3)
    d = mujoco.MjData(biped.model)
    for scale in (0.01, 0.5):  # inside the limits, then saturating
        q, dq = rng.normal(0, scale, 9), rng.normal(0, 10 * scale, 9)
        ref_q, ref_dq, ff = rng.normal(0, scale, 9), rng.normal(0, 10 * scale, 9), rng.normal(0, 50, 6)
        tau_cmd, ctrl = ctl.command(q, dq, ref_q, ref_dq, ff, (True, True))
        want = ff + np.array([3000, 2000, 1000] * 2) * (ref_q[3:] - q[3:]) \
            + np.array([50, 40, 5] * 2) * (ref_dq[3:] - dq[3:])
        assert np.allclose(tau_cmd, want)
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, dq, ctrl
        mujoco.mj_forward(biped.model, d)
        limits = biped.torque_limits()
        assert np.allclose(d.actuator_force, np.clip(want, -limits, limits))
    assert np.any(np.abs(want) > limits)  # the second case did saturate


def test_the_trunk_correction_holds_the_trunk(cycle_04):
    runs = {tk: simulate(cycle_04, SimSettings(periods=1, gains=TrackingGains(trunk_kp=tk, trunk_kd=tk / 20)))
            for tk in (0.0, 8000.0)}
    err = {tk: np.abs(r.qpos[:, 2] - r.ref.qpos[:, 2]).max() for tk, r in runs.items()}
    assert err[8000.0] < 0.5 * err[0.0], err


@pytest.mark.parametrize("speed", [0.4, 1.3])
def test_the_defaults_walk_ten_periods(served, speed):
    """Issue 11's criterion at the defaults (gait options, controller, model): the served
    gait walks 10 periods at the commanded speed, no torque at its limit. The gain and
    settings ranges around it are benchmarks/bench_sim.py's (docs/SIMULATION.md)."""
    run = simulate(served(speed).cycle, SimSettings())
    m = run_metrics(run)
    assert not m["fell"], m["fall_reason"]
    assert m["periods_walked"] == pytest.approx(10.0, abs=1e-3)
    assert m["speed"]["ratio"] == pytest.approx(1.0, abs=0.03)
    assert m["tracking"]["max_abs_rad"] < 0.1
    assert m["torque"]["saturated_steps"] == 0
