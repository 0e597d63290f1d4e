"""The interior-point method on the condensed system (gait/ipm.py) and the solver that
uses it before IPOPT (solve.CondensedSolver; issue 12): its linear algebra, a textbook
NLP, the warm starts at 0.4 and 1.3 m/s and a transition step reaching IPOPT's optima,
and the hand-over to IPOPT, budgets and cancellation."""
import threading

import casadi as ca
import numpy as np
import pytest

from bipgait_ros.gait.ipm import (MAX_ITER, SUCCESS, CondensedIPM, IpmOptions, _inertia, _LdlSolver,
                                  _NullSpace, _RowBlock)
from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.pipeline import WARM_SETTINGS
from bipgait_ros.gait.solve import SCREENING, Budget, CondensedSolver, SolveCancelled
from bipgait_ros.gait.steps import StepSolvers, solve_problem, transition_problem
from bipgait_ros.gait.verify import sample_and_verify
from bipgait_ros.model.robot import load_robot
from bipgait_ros.service.settings import packaged_robot_file
from scipy.linalg import lapack


def test_inertia_is_the_eigenvalues_signs():
    rng = np.random.default_rng(3)
    for n_neg in (0, 3, 7):
        q, _ = np.linalg.qr(rng.normal(size=(12, 12)))
        eig = np.concatenate([-rng.uniform(0.1, 5, n_neg), rng.uniform(0.1, 5, 12 - n_neg)])
        m = (q * eig) @ q.T
        factor, pivots, info = lapack.dsytrf(m, lower=1)
        assert info == 0
        assert _inertia(factor, pivots, 1e-300) == (12 - n_neg, n_neg, 0)
    singular = np.diag([1.0, -2.0, 0.0])
    factor, pivots, _ = lapack.dsytrf(singular, lower=1)
    assert _inertia(factor, pivots, 1e-300) == (1, 1, 1)


def test_null_space_solver_solves_the_saddle_point_system_and_tells_its_inertia():
    """W indefinite but positive definite on A's null space: the right inertia, the same
    solution as a dense solve and as the Bunch-Kaufman path; negative there: refused."""
    rng = np.random.default_rng(4)
    a = rng.normal(size=(3, 8))
    b = rng.normal(size=(8, 8))
    w = b @ b.T + np.eye(8) - 3.0 * a.T @ a  # indefinite, as the condensed W often is
    k = np.block([[w, a.T], [a, np.zeros((3, 3))]])
    rhs = rng.normal(size=11)
    space = _NullSpace.of(a)
    solver = space.factorised(w)
    assert np.min(np.linalg.eigvalsh(w)) < 0 and solver is not None
    assert np.allclose(solver.solve(rhs), np.linalg.solve(k, rhs), rtol=1e-9, atol=1e-12)
    factor, pivots, _ = lapack.dsytrf(k, lower=1)
    assert _inertia(factor, pivots, 1e-300) == (8, 3, 0)
    assert np.allclose(_LdlSolver(factor, pivots).solve(rhs), np.linalg.solve(k, rhs), rtol=1e-9, atol=1e-12)
    assert space.factorised(-b @ b.T - np.eye(8)) is None
    assert _NullSpace.of(np.vstack([a, a[0]])) is None  # rank deficient: to the LDL path


def test_the_grouped_gram_product_is_the_sparse_one():
    """J_I^T D J_I by groups of rows with the same columns equals the sparse product, for
    rows of mixed widths and a row selection (the inequality rows of a Jacobian)."""
    rng = np.random.default_rng(7)
    dense = np.zeros((40, 12))
    for row in range(40):
        start, width = rng.integers(0, 8), rng.choice([1, 3, 4])  # repeated supports, some alone
        dense[row, start:start + width] = rng.normal(size=min(width, 12 - start))
    dense[5] = 0.0  # a row with no entries
    matrix = ca.sparsify(ca.DM(dense))
    sparsity, values = matrix.sparsity(), np.array(matrix.nonzeros())
    rows = np.flatnonzero(rng.uniform(size=40) < 0.7)
    block = _RowBlock(sparsity, rows)
    weights = rng.uniform(0.1, 10.0, len(rows))
    j = dense[rows]
    np.testing.assert_allclose(block.gram(values, weights), j.T @ np.diag(weights) @ j, rtol=1e-13, atol=1e-13)
    assert len({batch[0].shape[2] for batch in block._batches}) > 1  # groups of several widths


def hs071() -> CondensedIPM:
    """Hock & Schittkowski's problem 71 (IPOPT's own example) as nlpsol's functions."""
    x, p = ca.SX.sym("x", 4), ca.SX.sym("p", 1)
    f = x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]
    g = ca.vertcat(x[0] * x[1] * x[2] * x[3], ca.sumsqr(x))
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", 2)
    hess = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])
    return CondensedIPM(ca.Function("fg", [x, p], [f, g]), ca.Function("gf", [x, p], [f, ca.gradient(f, x)]),
                        ca.Function("jg", [x, p], [g, ca.jacobian(g, x)]),
                        ca.Function("h", [x, p, lam_f, lam_g], [hess]), IpmOptions(max_iter=50))


def test_the_method_solves_hs071_from_its_standard_start():
    """f* = 17.0140173 at (1, 4.743, 3.82115, 1.37941): an equality, an inequality and
    bounds, from the infeasible start (1, 5, 5, 1) without multipliers."""
    result = hs071().solve([1.0, 5.0, 5.0, 1.0], [0.0], [1.0] * 4, [5.0] * 4, [25.0, 40.0], [np.inf, 40.0])
    assert result.status == SUCCESS
    assert result.f == pytest.approx(17.0140173, rel=1e-7)
    assert np.allclose(result.x, [1.0, 4.7429994, 3.8211503, 1.3794082], atol=1e-6)
    # the inequality holds to IPOPT's bound relaxation (1e-8 relative), as IPOPT's optimum does
    assert result.g[1] == pytest.approx(40.0, abs=1e-7) and result.g[0] >= 25.0 * (1 - 1.01e-8)
    # CasADi's signs: x1 sits at its lower bound (negative lam_x), the product at its lower bound
    assert result.lam_x[0] < 0 and result.lam_g[0] < 0
    stopped = hs071().solve([1.0, 5.0, 5.0, 1.0], [0.0], [1.0] * 4, [5.0] * 4, [25.0, 40.0], [np.inf, 40.0],
                            stop=lambda k, f, v: k >= 2)
    assert stopped.iterations == 2 and not stopped.success


@pytest.fixture(scope="module")
def condensed():
    return CondensedSolver(load_robot(packaged_robot_file()), GaitOptions())


@pytest.mark.parametrize("screening", (None, SCREENING), ids=("whole", "screened"))
@pytest.mark.parametrize("start_speed, speed", ((0.5, 0.4), (1.2, 1.3)))
def test_warm_starts_reach_ipopts_optimum(condensed, table, start_speed, speed, screening):
    """From the table's neighbour 0.1 m/s away to its entry at 0.4 / 1.3 m/s (IPOPT's best
    verified optimum there): the same J to 1e-6, verified on the 1 kHz grid, without IPOPT."""
    solution = condensed.solve(speed, warm_start=table.warm_start(condensed.options, start_speed),
                               settings=WARM_SETTINGS, screening=screening)
    assert solution.report.success and solution.report.name == "condensed"
    assert "IPOPT" not in solution.report.message
    assert solution.report.iterations < 60
    cycle = sample_and_verify(condensed.nlp, solution)
    assert cycle.verification["passed"], cycle.verification["failures"]
    reference = table.J[int(np.argmin(np.abs(table.speeds - speed)))]
    assert cycle.figures["J"] == pytest.approx(reference, rel=1e-6)


def test_a_transition_step_reaches_ipopts_optimum(walk_planner, packaged_step):
    """The transition 0.4 -> 0.5 m/s from the bridge guess: the packaged step's J (IPOPT's
    optimum) to 1e-6, verified with its junctions, by the condensed method alone."""
    solvers = StepSolvers(walk_planner.solvers.robot, walk_planner.solvers.options,
                          cycle=walk_planner.solvers.cycle, step_solver=CondensedSolver)
    a, b = walk_planner.cycle(0.4), walk_planner.cycle(0.5)
    step = solve_problem(transition_problem(solvers, a, b))
    report = step.solution.report
    assert report.success and report.name == "condensed" and "IPOPT" not in report.message
    assert step.verification["passed"]
    assert step.figures["J"] == pytest.approx(packaged_step("transition", 0.4, 0.5).figures["J"], rel=1e-6)


def test_where_the_method_stops_short_ipopt_goes_on_from_the_same_start(condensed, table):
    start = table.warm_start(condensed.options, 1.2)
    condensed.solve(1.3, warm_start=start, settings=WARM_SETTINGS)  # makes the whole NLP's instance
    (ipm,) = [m for key, m in condensed._ipms.items() if key is None]
    kept = ipm.options
    ipm.options = IpmOptions(max_iter=2)
    try:
        solution = condensed.solve(1.3, warm_start=start, settings=WARM_SETTINGS)
    finally:
        ipm.options = kept
    assert solution.report.success
    assert f"condensed IPM: {MAX_ITER} after 2 iterations" in solution.report.message
    assert "IPOPT from the same start" in solution.report.message
    assert sample_and_verify(condensed.nlp, solution).figures["J"] == pytest.approx(
        table.J[int(np.argmin(np.abs(table.speeds - 1.3)))], rel=1e-6)


def test_budgets_and_cancellation_stop_the_method(condensed, table):
    start = table.warm_start(condensed.options, 1.2)
    stopped = condensed.solve(1.3, warm_start=start, settings=WARM_SETTINGS, budget=Budget(iterations=3))
    assert stopped.report.status == "User_Requested_Stop" and stopped.report.iterations == 3
    assert "stopped at its budget of 3 iterations" in stopped.report.message
    cancel, seen = threading.Event(), []

    def progress(p):
        seen.append(p.iteration)
        if p.iteration == 2:
            cancel.set()

    with pytest.raises(SolveCancelled):
        condensed.solve(1.3, warm_start=start, settings=WARM_SETTINGS, on_progress=progress, cancel=cancel)
    assert seen[:3] == [0, 1, 2]
