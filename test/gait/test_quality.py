"""The gait-quality constraints (issue 11): each option solves, verifies and changes what
it should, and the paper's formulation stays reachable.

Every option is switched on alone on top of the paper's formulation, at coarse knots
(as test_variants.py) and 1.3 m/s, where the paper's optimum breaks each of them: a
40 ms double support with 285 % of the weight, friction and unilaterality met only
within the 2 N tolerance between check points, the swing toe 0.5 mm into the obstacle.
The full-resolution defaults are checked on `bipgait solve`'s output (test_solve.py).
"""
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from bipgait_ros.gait.cycle import SINGLE_SUPPORT
from bipgait_ros.gait.nlp import PAPER_FORMULATION, GaitOptions, clearance_profile
from bipgait_ros.gait.pipeline import solve_and_verify
from bipgait_ros.gait.solve import GaitSolver
from bipgait_ros.model.kinematics import Kinematics
from bipgait_ros.service.cache import options_hash
from bipgait_ros.service.settings import InvalidSettings, ServiceSettings

SPEED = 1.3
COARSE = dict(knots_ds=4, knots_ss=6, quadrature_per_interval=5)
PAPER_COARSE_J = 6547.105266863882
"""J at 1.3 m/s of the coarse optimum before the gait-quality options existed (main at
c433f25, the same COARSE options): the paper preset must give it back."""


def solve_full(robot, start=None, **fields):
    """(cycle, solution, nlp) of the paper's formulation with ``fields`` changed: from the
    cold guess, or warm from ``start(options)`` (from_paper_coarse, conftest.py: the
    paper's optimum). Warm where that reaches the cold guess's optimum in fewer
    iterations: on 2026-12-18 the same J to 1e-9 for the clearance profile (65
    iterations, not 310), without its back-off (45, not 215), the contact back-off (11,
    not 162) and the force bound (70, not 123); from the paper's optimum the longer
    double support did not converge in 3000 iterations, so it starts cold."""
    solver = GaitSolver(robot, GaitOptions.paper(**COARSE, **fields))
    result = solve_and_verify(solver, SPEED, warm_start=start and start(solver.options))
    assert result.cycle.verification["passed"], result.cycle.verification["failures"]
    return result.cycle, result.solution, solver.nlp


def solve(robot, start=None, **fields):
    return solve_full(robot, start, **fields)[0]


@pytest.fixture(scope="module")
def paper(paper_coarse):
    """The paper's formulation at COARSE, solved once for this module and test_variants.py
    (conftest.py)."""
    assert paper_coarse.solution.options == GaitOptions.paper(**COARSE)
    assert paper_coarse.solution.speed == SPEED
    assert paper_coarse.cycle.verification["passed"], paper_coarse.cycle.verification["failures"]
    return paper_coarse.cycle


def swing_heights(robot, cycle):
    """Swing heel and toe heights (A9, B9) on the single-support samples, and their tau."""
    kin = Kinematics(robot)
    q = ca.SX.sym("q", 9)
    feet = ca.Function("swing", [q], [ca.vertcat(kin.heel(q, 2)[1], kin.toe(q, 2)[1])])
    ss = cycle.phase == SINGLE_SUPPORT
    heights = np.array(feet.map(int(ss.sum()))(cycle.q[ss].T))
    return heights, (cycle.t[ss] - cycle.t_ds) / cycle.t_ss


def normal_force(cycle):
    return cycle.forces[:, [1, 3, 5, 7]].sum(axis=1)


def test_paper_preset_reproduces_the_former_optimum(paper):
    assert paper.figures["J"] == pytest.approx(PAPER_COARSE_J, rel=1e-6)


@pytest.fixture(scope="module")
def profile(robot, from_paper_coarse):
    """The paper's formulation with the defaults' clearance profile (height, windows, back-off)."""
    o = GaitOptions()
    return solve(robot, from_paper_coarse, swing_clearance="profile", clearance_height=o.clearance_height,
                 clearance_window=o.clearance_window, clearance_backoff=o.clearance_backoff)


def test_clearance_profile_keeps_heel_and_toe_above_the_margin(robot, paper, profile):
    o = GaitOptions()
    margin, window = o.clearance_height, o.clearance_window
    cycle = profile
    heights, tau = swing_heights(robot, cycle)
    inside = (tau >= window) & (tau <= 1.0 - window)
    assert heights[:, inside].min() >= margin
    # in the windows: above the ramp, and the toe leaves and the heel lands on the ground
    assert np.all(heights >= clearance_profile(tau, margin, window) - 1e-12)
    assert heights[1, 0] < 1e-3 and abs(heights[0, -1]) < 1e-9
    assert cycle.verification["max_violation"]["swing_clearance"] == 0.0
    old, _ = swing_heights(robot, paper)
    old_tau = (paper.t[paper.phase == SINGLE_SUPPORT] - paper.t_ds) / paper.t_ss
    assert old[:, (old_tau >= window) & (old_tau <= 1.0 - window)].min() < margin  # what changed


def clearance_margin(robot, cycle) -> float:
    """The swing heel's and toe's lowest height, per unit of the clearance profile's ramp,
    above clearance_height, m: 0 where a foot sits on the profile, b where it keeps b
    (raised by the ramp, as the NLP raises it) above; on the 1 kHz samples where the
    ramp is at least half way up (it vanishes at lift-off and touch-down)."""
    o = GaitOptions()
    heights, tau = swing_heights(robot, cycle)
    ramp = clearance_profile(tau, 1.0, o.clearance_window)
    up = ramp >= 0.5
    return float((heights[:, up] / ramp[up]).min() - o.clearance_height)


def test_clearance_backoff_raises_the_swing_foot_where_the_clearance_is_active(robot, from_paper_coarse, profile):
    """The back-off is what the NLP adds to the profile's height at its check instants:
    without it the swing heel sits on the profile where the clearance binds (in the
    touch-down ramp at 1.3 m/s) and may dip below it between the instants; with it the
    foot passes the back-off higher there, and the 1 kHz grid shows no violation."""
    o = GaitOptions()
    bare = solve(robot, from_paper_coarse, swing_clearance="profile", clearance_height=o.clearance_height,
                 clearance_window=o.clearance_window, clearance_backoff=0.0)
    assert clearance_margin(robot, bare) == pytest.approx(0.0, abs=2e-4)
    assert clearance_margin(robot, profile) == pytest.approx(o.clearance_backoff, abs=2e-4)
    assert profile.verification["max_violation"]["swing_clearance"] == 0.0


def contact_margins(robot, solution, nlp) -> float:
    """The smallest friction/unilaterality margin at the NLP's own instants, N."""
    g = np.array(nlp.constraints(solution.z, SPEED)).ravel()
    rows = np.isin(nlp.g_family, ["friction", "unilaterality"])
    return float(g[rows].min() * robot.weight)


def test_contact_backoff_leaves_no_violation_on_the_fine_grid(robot, from_paper_coarse):
    """The NLP keeps 5 N to spare at its instants and the 1 kHz grid shows no violation.
    (At 1.3 m/s the paper's contact constraints are not active at its instants; where
    they are, 0.4 m/s, test_solve.py compares the paper's 0.93 N of friction violation
    with the defaults' none.)"""
    cycle, solution, nlp = solve_full(robot, from_paper_coarse, contact_backoff=5.0)
    violations = cycle.verification["max_violation"]
    assert violations["friction"] == 0.0 and violations["unilaterality"] == 0.0
    assert contact_margins(robot, solution, nlp) >= 5.0 - 1e-5


def test_minimum_double_support(robot, paper):
    bound = 0.08
    # with the back-offs: at these coarse knots the longer DS alone left 0.7 mm of the
    # swing foot inside the paper's obstacle, and with the clearance profile but no
    # contact back-off 2.7 N of friction violation, between the NLP's instants
    cycle = solve(robot, min_double_support=bound, swing_clearance="profile", clearance_backoff=0.003,
                  contact_backoff=5.0)
    # IPOPT relaxes variable bounds by bound_relax_factor max(1, |bound|) = 1e-8 (s here)
    assert cycle.t_ds >= bound - 1e-8
    assert paper.t_ds < bound


def test_peak_normal_force_bound(robot, paper, from_paper_coarse):
    bound = 2.2
    cycle = solve(robot, from_paper_coarse, max_normal_force=bound, contact_backoff=5.0)
    assert normal_force(cycle).max() <= bound * robot.weight
    assert cycle.verification["max_violation"]["normal_force"] == 0.0
    assert normal_force(paper).max() > bound * robot.weight


def test_options_reach_the_node_settings_and_the_cache_key():
    assert ServiceSettings().gait_options() == GaitOptions()
    paper = ServiceSettings(formulation="paper").gait_options()
    assert paper == GaitOptions.paper()
    assert {k: getattr(paper, k) for k in PAPER_FORMULATION} == PAPER_FORMULATION
    keys = {options_hash(o) for o in (GaitOptions(), paper, GaitOptions(min_double_support=0.2),
                                      GaitOptions(clearance_height=0.03), GaitOptions(contact_backoff=1.0),
                                      GaitOptions(max_normal_force=2.5), GaitOptions(swing_clearance="obstacle"))}
    assert len(keys) == 7


@pytest.mark.parametrize("fields, message", [
    (dict(formulation="walking"), "formulation"),
    (dict(swing_clearance="arc"), "swing_clearance must be one of"),
    (dict(max_normal_force=0.9), "max_normal_force"),
    (dict(min_double_support=-0.1), "min_double_support"),
    (dict(clearance_window=0.0), "clearance_window"),
])
def test_bad_quality_settings_are_refused_with_what_is_valid(fields, message):
    with pytest.raises(InvalidSettings, match=message):
        ServiceSettings(**fields).check()


def test_solve_refuses_a_bad_quality_flag(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bipgait_ros.cli", "solve", "--speed", "0.4",
                           "--out", str(tmp_path / "x"), "--max-normal-force", "0.5"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert "max_normal_force = 0.5 cannot be met" in proc.stderr and "or 0 for no bound" in proc.stderr
    assert not (tmp_path / "x").exists()
