"""The paper's variants as options on the same NLP (issue 6): each solves and verifies.

Coarser knots than the defaults keep these solves short; the full-resolution figures
of every variant are in docs/RESULTS.md (benchmarks/compare_variants.py). The variants
are compared on the paper's formulation (GaitOptions.paper), as in that table: what they
check is about the DS closure, the force split and the solver, not about the
gait-quality constraints (test_quality.py), which were the defaults' change.
"""
import pytest

from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.pipeline import solve_and_verify
from bipgait_ros.gait.slsqp import SlsqpSolver
from bipgait_ros.gait.solve import GaitSolver

SPEED = 1.3
COARSE = dict(knots_ds=4, knots_ss=6, quadrature_per_interval=5)  # longer intervals: more Gauss points


@pytest.fixture(scope="module")
def default(paper_coarse):
    """The paper's formulation at COARSE, shared with test_quality.py (conftest.py)."""
    assert paper_coarse.solution.options == GaitOptions.paper(**COARSE)
    assert paper_coarse.solution.speed == SPEED
    return paper_coarse


def test_torque_optimal_split_never_costs_more_torque(robot, default, from_paper_coarse):
    # warm from the pseudo-inverse's optimum (conftest.py): on 2026-12-18 the cold guess's
    # optimum to 1e-9 in J, in 15 iterations instead of 110
    solver = GaitSolver(robot, GaitOptions.paper(force_split="torque_optimal", **COARSE))
    result = solve_and_verify(solver, SPEED, warm_start=from_paper_coarse(solver.options))
    assert result.cycle.verification["passed"]
    # the torque-optimal point of the DS solution line minimises u^T W u pointwise, so
    # its optimum cannot be worse than the pseudo-inverse's (up to solver tolerance)
    assert result.cycle.figures["J"] <= default.cycle.figures["J"] * (1 + 1e-6)


def test_penalty_closure_solves_and_reports_its_drift(robot, default):
    result = solve_and_verify(GaitSolver(robot, GaitOptions.paper(closure="penalty", closure_weight=1e10, **COARSE)), SPEED)
    drift = result.cycle.verification["max_violation"]["closure_drift"]
    assert 1e-9 < drift < 1e-3  # not exact, as a penalty cannot be; within 1 mm
    assert default.cycle.verification["max_violation"]["closure_drift"] < 1e-9


def test_slsqp_reaches_the_same_optimum_as_ipopt(robot, default):
    result = solve_and_verify(SlsqpSolver(robot, GaitOptions.paper(**COARSE)), SPEED,
                              warm_start=default.solution)
    assert result.solution.report.name == "slsqp"
    assert result.cycle.figures["J"] == pytest.approx(default.cycle.figures["J"], rel=1e-4)
