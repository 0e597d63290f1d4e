"""Solves at the paper's two speeds through ``bipgait solve`` (issue 4's checks).

Each speed is solved once per session (the ``solved`` fixture of conftest.py: 0.4 m/s
from the cold guess, 1.3 m/s from the seed table); the tests then read what the command
wrote, as a user would.
"""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from bipgait_ros.export.files import SAMPLE_COLUMNS
from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.verify import TOLERANCES
from bipgait_ros.model.dynamics import BipedDynamics
from bipgait_ros.model.robot import load_robot
from bipgait_ros.service.settings import packaged_robot_file

SPEEDS = (0.4, 1.3)
PAPER = "paper"
"""The ``solved`` run (conftest.py) of 0.4 m/s with --formulation paper."""
FAMILIES = ("unilaterality", "friction", "torque", "joint_bounds", "swing_clearance", "foot_ground",
            "normal_force", "closure_drift", "state_jump", "acceleration_jump", "torque_jump", "force_jump",
            "quadrature")
PAPER_J_04 = 1050.9425891556796
"""J at 0.4 m/s with the default knots before the gait-quality options (main at c433f25)."""


def bipgait(*args):
    return [sys.executable, "-m", "bipgait_ros.cli", *args]


def read_samples(path: Path):
    with open(path) as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = np.array([[float(x) for x in row] for row in reader])
    return header, rows


@pytest.mark.parametrize("speed", (0.4, 1.3))
def test_solve_is_a_verified_optimum(solved, speed):
    """0.4 m/s cold, 1.3 m/s from the seed table (conftest.py says why)."""
    code, stdout, stderr, out = solved[speed]
    assert code == 0, stderr
    assert "verified optimum" in stdout
    gait = json.loads((out / "gait.json").read_text())
    for key in ("speed", "step_length", "step_time", "t_ds", "t_ss", "ds_share", "J", "J_ds", "J_ss",
                "J_normalized", "energy_per_step", "mean_power", "energy_per_meter", "peak_torque",
                "peak_normal_force_ratio", "max_violation", "solver", "knots", "model_sha256"):
        assert key in gait, key
    assert gait["verified"] is True
    assert gait["speed"] == speed
    assert gait["step_length"] == pytest.approx(speed * gait["step_time"], rel=1e-9)  # eq. (52)
    assert gait["step_time"] == pytest.approx(gait["t_ds"] + gait["t_ss"], rel=1e-12)
    assert gait["J"] == pytest.approx(0.5 * gait["J_ds"] + 0.5 * gait["J_ss"], rel=1e-9)  # eq. (58)
    assert gait["mean_power"] == pytest.approx(gait["energy_per_step"] / gait["step_time"], rel=1e-9)
    assert set(FAMILIES) <= set(gait["max_violation"])
    # torques and foot wrenches continuous across both switches (evaluated at the switches)
    assert gait["max_violation"]["torque_jump"] < 0.5 and gait["max_violation"]["force_jump"] < 2.0
    worst = gait["worst_violation"]
    assert worst["fraction_of_tolerance"] < 1.0
    assert worst["fraction_of_tolerance"] == pytest.approx(
        gait["max_violation"][worst["family"]] / TOLERANCES[worst["family"]][0], rel=1e-12)
    assert gait["solver"]["status"] == "Solve_Succeeded"
    if speed == 0.4:
        assert gait["solver"]["initial_guess"].startswith("cold guess") and gait["solver"]["iterations"] > 0
    else:
        assert gait["solver"]["initial_guess"] == "seed table (1.30 m/s)"
    assert gait["model_sha256"] == load_robot(packaged_robot_file()).source_sha256
    assert set(gait["peak_torque"]) == {"u4", "u5", "u6", "u7", "u8", "u9"}
    assert 0.2 <= gait["step_length"] <= 1.0 and 0.0 < gait["ds_share"] < 1.0


def swing_heights(rows):
    """Swing heel and toe heights (A9, B9) and tau on the single-support samples."""
    import casadi as ca

    kin = BipedDynamics(load_robot()).kin
    q = ca.SX.sym("q", 9)
    feet = ca.Function("swing", [q], [ca.vertcat(kin.heel(q, 2)[1], kin.toe(q, 2)[1])])
    ss = rows[:, 1] == 1
    return np.array(feet.map(int(ss.sum()))(rows[ss, 2:11].T)), rows[ss, 0]


@pytest.mark.parametrize("speed", SPEEDS)
def test_defaults_meet_the_gait_quality_constraints(solved, speed):
    """Clearance outside the windows, no friction/unilaterality violation at all, the DS
    floor and the force bound, on the 1 kHz samples written by `bipgait solve`."""
    code, _, stderr, out = solved[speed]
    assert code == 0, stderr
    o = GaitOptions()
    gait = json.loads((out / "gait.json").read_text())
    header, rows = read_samples(out / "samples.csv")
    heights, t = swing_heights(rows)
    tau = (t - gait["t_ds"]) / gait["t_ss"]
    inside = (tau >= o.clearance_window) & (tau <= 1.0 - o.clearance_window)
    assert heights[:, inside].min() >= o.clearance_height
    for family in ("friction", "unilaterality", "normal_force", "swing_clearance"):
        assert gait["max_violation"][family] == 0.0, family
    # IPOPT relaxes variable bounds by bound_relax_factor max(1, |bound|) = 1e-8 (s here)
    assert gait["t_ds"] >= o.min_double_support - 1e-8
    normal = rows[:, [k for k, c in enumerate(header) if c.startswith("f") and c.endswith("_y")]].sum(axis=1)
    assert normal.max() <= o.max_normal_force * load_robot().weight
    assert gait["options"] == o.as_dict()


def test_paper_formulation_reproduces_the_former_optimum(solved):
    """--formulation paper gives back the optimum of the paper's constraints, and it breaks
    what the defaults impose (why they exist)."""
    code, stdout, stderr, out = solved[PAPER]
    assert code == 0, stderr
    gait = json.loads((out / "gait.json").read_text())
    assert gait["verified"] and gait["J"] == pytest.approx(PAPER_J_04, rel=1e-6)
    o = GaitOptions()
    assert gait["t_ds"] < o.min_double_support and gait["peak_normal_force_ratio"] > o.max_normal_force
    assert gait["max_violation"]["friction"] > 0.0  # between the NLP's check points, within 2 N
    header, rows = read_samples(out / "samples.csv")
    heights, _ = swing_heights(rows)
    assert heights.min() < 1e-3  # the toe grazes the ground past the obstacle


@pytest.mark.parametrize("speed", SPEEDS)
def test_samples_satisfy_the_equations_of_motion(solved, speed):
    """Every 1 kHz sample obeys eq. (12) with the model's own dynamics and the written forces."""
    code, _, stderr, out = solved[speed]
    assert code == 0, stderr
    header, rows = read_samples(out / "samples.csv")
    assert header == list(SAMPLE_COLUMNS)
    gait = json.loads((out / "gait.json").read_text())
    t = rows[:, 0]
    assert t[0] == 0.0 and t[-1] == pytest.approx(gait["step_time"], abs=1e-6)
    assert np.allclose(np.diff(t), 1e-3, atol=2e-6)  # uniform 1 kHz, both ends included
    dyn = BipedDynamics(load_robot())
    kin = dyn.kin
    import casadi as ca

    q_s = ca.SX.sym("q", 9)
    jac = ca.Function("contact_jacobians", [q_s], [ca.jacobian(kin.heel(q_s, 1), q_s), ca.jacobian(kin.toe(q_s, 1), q_s),
                                                   ca.jacobian(kin.heel(q_s, 2), q_s), ca.jacobian(kin.toe(q_s, 2), q_s)])
    worst = 0.0
    for row in rows[:: 7]:
        phase, q, dq, ddq, u, f = row[1], row[2:11], row[11:20], row[20:29], row[29:35], row[35:43]
        b = np.array(dyn.bias(q, dq, ddq)).ravel()
        j_h1, j_t1, j_h2, j_t2 = (np.array(j) for j in jac(q))
        generalised = dyn.D @ u + j_h1.T @ f[0:2] + j_t1.T @ f[2:4] + j_h2.T @ f[4:6] + j_t2.T @ f[6:8]
        worst = max(worst, np.abs(b - generalised).max() / (1.0 + np.abs(b).max()))
        if phase == 1:
            assert np.all(f[4:8] == 0.0)  # the swing foot is in the air
            assert f[2] == 0.0
    assert worst < 1e-5
    # the velocities and accelerations are the time derivatives of the samples: inside
    # single support, each sample-to-sample change is the trapezoidal integral of the
    # written derivative, judged on each signal's own scale. (Central differences of the
    # derivative were used until issue 11; their error, dt times the jump of the third
    # derivative at a spline knot, exceeded 1 % with the clearance profile's 1.3 m/s
    # optimum, whose swing foot angle reaches 980 rad/s^2. The trapezoid is exact for
    # the splined coordinates' piecewise-linear accelerations; the hip's follow from
    # kinematics and are smooth.)
    ss = np.flatnonzero(rows[:, 1] == 1)[1:]
    for pos, vel in ((slice(2, 11), slice(11, 20)), (slice(11, 20), slice(20, 29))):
        change = rows[ss[1:], pos] - rows[ss[:-1], pos]
        integral = 0.5 * np.diff(t[ss])[:, None] * (rows[ss[1:], vel] + rows[ss[:-1], vel])
        scale = np.abs(rows[ss, vel]).max() * np.diff(t[ss]).max()
        assert np.abs(change - integral).max() <= 0.01 * scale


def test_warm_start_from_an_output_directory(solved, tmp_path):
    # With the paper's formulation: with the defaults the warm start 0.4 -> 0.5 m/s fell
    # back to a cold solve (2026-12-15; open, see docs/RESULTS.md), which would hide
    # whether the warm-start path itself works.
    code, _, stderr, out = solved[PAPER]
    assert code == 0, stderr
    proc = subprocess.run(bipgait("solve", "--speed", "0.5", "--out", str(tmp_path / "v0.5"),
                                  "--warm-start", str(out), "--formulation", "paper"),
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    gait = json.loads((tmp_path / "v0.5" / "gait.json").read_text())
    assert "warm start from 0.400" in gait["solver"]["initial_guess"]
    cold = json.loads((out / "gait.json").read_text())
    assert gait["solver"]["iterations"] < cold["solver"]["iterations"]


def test_out_of_range_speed_is_refused_with_the_valid_range(tmp_path):
    proc = subprocess.run(bipgait("solve", "--speed", "7", "--out", str(tmp_path / "x")),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "above the maximum speed" in proc.stderr and "0.1 to 2.0 m/s" in proc.stderr
    assert not (tmp_path / "x").exists()


def test_infeasible_request_fails_with_a_reason(tmp_path):
    """Torque limits far too low for a 105 kg robot: no gait exists. (IPOPT does not prove
    it infeasible within 150 iterations either: on 2026-12-18 --max-iter 150 ended as this
    does, exit 5, Maximum_Iterations_Exceeded, after 5 s of iterations instead of 1.)"""
    data = yaml.safe_load(packaged_robot_file().read_text())
    data["limits"]["torque"] = {"hip": 5.0, "knee": 5.0, "ankle": 5.0}
    robot_file = tmp_path / "weak.yaml"
    robot_file.write_text(yaml.safe_dump(data))
    proc = subprocess.run(bipgait("solve", "--speed", "0.4", "--out", str(tmp_path / "weak"),
                                  "--robot", str(robot_file), "--max-iter", "30"),
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode in (4, 5), proc.stderr
    assert "infeasible" in proc.stderr or "solver failure" in proc.stderr
    assert not (tmp_path / "weak" / "gait.json").exists()


@pytest.mark.parametrize("speed", SPEEDS)
def test_solves_print_no_progress_through_pipes(solved, speed):
    """Not a terminal: the solve's output has its messages and no progress line."""
    code, stdout, stderr, _ = solved[speed]
    assert code == 0, stderr
    assert "model set-up" in stderr and "verified optimum" in stdout
    text = stdout + stderr
    assert "iteration " not in text and "elapsed" not in text and "\r" not in text


@pytest.mark.parametrize("speed", SPEEDS)
def test_solve_writes_a_real_time_animation(solved, speed, tmp_path):
    """animation.gif: one gait period (two steps) at 25 frames per second, its delays
    adding up to the period; `bipgait animate DIR` redraws it from the directory."""
    from bipgait_ros.export.animation import gif_delays

    code, _, stderr, out = solved[speed]
    assert code == 0, stderr
    period = 2.0 * json.loads((out / "gait.json").read_text())["step_time"]

    def frames(path):
        delays = gif_delays(path)
        return len(delays), sum(delays)

    n, total_ms = frames(out / "animation.gif")
    centis = round(100 * period)
    assert n == -(-centis // 4) and total_ms == 10 * centis    # 40 ms frames, 10 ms GIF clock
    assert abs(total_ms - 1000 * period) <= 5.0
    again = subprocess.run(bipgait("animate", str(out), "--out", str(tmp_path / "a.gif")),
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert frames(tmp_path / "a.gif") == (n, total_ms)


@pytest.mark.parametrize("speed", SPEEDS)
def test_urdf_kinematics_at_the_solved_gait_match_the_model(solved, speed):
    """The URDF (parsed by urdf_parser_py) at the joint states and odometry served for a
    solved gait puts heels, toes, knees and ankles where the model's kinematics do."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "export"))
    from urdf_fk import check_served_kinematics
    from urdf_parser_py.urdf import URDF

    from bipgait_ros.export.files import read_result_dir
    from bipgait_ros.export.ros_convention import ros_period_from_cycle
    from bipgait_ros.export.urdf import urdf_xml

    code, _, stderr, out = solved[speed]
    assert code == 0, stderr
    robot = load_robot()
    cycle = read_result_dir(out, robot)
    model = URDF.from_xml_string(urdf_xml(robot).encode())
    assert check_served_kinematics(model, cycle, ros_period_from_cycle(cycle), every=11) > 20


def test_the_condensed_solver_from_the_command_line(tmp_path):
    """`--solver condensed` at a table speed: the table's entry checked by the condensed
    interior-point method alone, verified, the table's J (its solver paths are tested in
    test_condensed.py)."""
    from bipgait_ros.gait.nlp import GaitNLP, GaitOptions
    from bipgait_ros.gait.seeds import find_seed_table
    from bipgait_ros.model.robot import load_robot
    proc = subprocess.run(bipgait("solve", "--speed", "1.3", "--solver", "condensed", "--out", str(tmp_path / "c")),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    gait = json.loads((tmp_path / "c" / "gait.json").read_text())
    assert gait["solver"]["name"] == "condensed" and "IPOPT" not in gait["solver"]["message"]
    assert "seed table" in gait["solver"]["initial_guess"] and gait["verified"]
    robot = load_robot()
    table, note = find_seed_table(robot.source_sha256, GaitOptions(), GaitNLP(robot, GaitOptions()))
    assert table is not None, note
    assert gait["J"] == pytest.approx(table.J[int(np.argmin(np.abs(table.speeds - 1.3)))], rel=1e-6)
