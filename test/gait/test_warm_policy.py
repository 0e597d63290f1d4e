"""The fallback chain of warm starts (pipeline.warm_attempts, issue 12): a warm start that
exceeds its iteration budget gives way to the next start and the request still gets a
verified optimum, every attempt named in the solution's notes; the chosen warm-start
settings reach the seed table's optimum from a neighbour."""
import numpy as np
import pytest

from bipgait_ros.gait import pipeline
from bipgait_ros.gait.pipeline import (WARM_BUDGET, WARM_LAST_BUDGET, WARM_SETTINGS, WARM_SETTINGS_ALT,
                                       solve_and_verify, warm_attempts)
from bipgait_ros.gait.seeds import options_sha256
from bipgait_ros.gait.solve import WARM_PRIMAL_DUAL, Budget, GaitSolution


def j_at(table, speed):
    return table.J[int(np.argmin(np.abs(table.speeds - speed)))]


def test_chain_tries_the_table_then_the_neighbour_then_the_other_entry_then_other_settings(solver, table):
    seeded = table.warm_starts(solver.options, 0.42)
    assert [s.speed for s in seeded] == [0.45, 0.4]  # the sweep's side (from 0.8 m/s down), the other
    assert [s.speed for s in table.warm_starts(solver.options, 1.3)] == [1.3]
    neighbour = table.warm_start(solver.options, 0.44)
    chain = warm_attempts(neighbour, seeded, 0.42)
    assert [(a.start, a.settings, a.budget) for a in chain] == [
        (seeded[0], WARM_SETTINGS, WARM_BUDGET), (neighbour, WARM_SETTINGS, WARM_BUDGET),
        (seeded[1], WARM_SETTINGS, WARM_BUDGET), (seeded[0], WARM_SETTINGS_ALT, WARM_LAST_BUDGET)]
    assert [(a.start, a.settings, a.budget) for a in warm_attempts(neighbour, [], 0.42)] == [
        (neighbour, WARM_SETTINGS, WARM_BUDGET), (neighbour, WARM_SETTINGS_ALT, WARM_LAST_BUDGET)]
    assert [a.screened for a in chain] == [True, True, True, False]  # the last on the whole NLP
    assert warm_attempts(None, [], 0.42) == []
    # at a table speed its optimum starts with pushes of 1e-9: it comes back unchanged,
    # and with it the boundary states the packaged steps were solved between
    (at_table,) = table.warm_starts(solver.options, 1.3)
    assert warm_attempts(None, [at_table], 1.3)[0].settings == WARM_PRIMAL_DUAL
    assert not warm_attempts(None, [at_table], 1.3)[0].screened
    # solver policy stays out of the options that key the cache, the table and the steps
    assert options_sha256(solver.options) == table.options_sha256


def test_a_warm_start_over_its_budget_falls_back_and_returns_a_verified_optimum(solver, table, monkeypatch):
    """A budget of 2 iterations stops the table's starts and a poor cached neighbour (the
    0.4 m/s optimum labelled 1.26 m/s); the last warm attempt (the table's entry with the
    other settings) still reaches the optimum a single table start finds."""
    speed = 1.225
    direct = solve_and_verify(solver, speed, seeds=table, retry_cold=False)
    k = int(np.argmin(np.abs(table.speeds - 0.4)))
    poor = GaitSolution(1.26, table.z[k], direct.solution.report, solver.options, "poor",
                        lam_x=table.lam_x[k], lam_g=table.lam_g[k])
    monkeypatch.setattr(pipeline, "WARM_BUDGET", Budget(iterations=2))
    result = solve_and_verify(solver, speed, warm_start=poor, seeds=table)
    sol = result.solution
    assert result.cycle.verification["passed"]
    attempts = sol.notes["attempts"]
    assert [a["start"] for a in attempts] == ["seed table (1.20 m/s)", "warm start from 1.260 m/s",
                                              "seed table (1.25 m/s)", "seed table (1.20 m/s)"]
    assert [a["settings"] for a in attempts] == [WARM_SETTINGS.name] * 3 + [WARM_SETTINGS_ALT.name]
    for failed in attempts[:3]:
        assert failed["outcome"] == "solver_failure (stopped at its budget of 2 iterations)"
        assert failed["iterations"] <= 2
    assert attempts[3]["outcome"] == "verified" and attempts[3]["iterations"] == sol.report.iterations
    assert sol.initial_guess.startswith("seed table (1.20 m/s) after seed table (1.20 m/s): solver_failure")
    assert "warm start from 1.260 m/s" in sol.notes["warm_start_failed"]
    assert result.cycle.figures["J"] == pytest.approx(direct.cycle.figures["J"], rel=1e-6)


@pytest.mark.parametrize("speed, neighbour", ((0.4, 0.42), (1.3, 1.28)))
def test_warm_settings_reach_the_table_optimum_from_a_neighbour(solver, table, speed, neighbour):
    """The neighbour solved from the table (as the node caches one), then the table speed
    warm from it alone: the table's J (its entry is the best verified optimum found there)."""
    near = solve_and_verify(solver, neighbour, seeds=table, retry_cold=False).solution
    result = solve_and_verify(solver, speed, warm_start=near, retry_cold=False)
    assert result.cycle.verification["passed"]
    assert result.solution.initial_guess == f"warm start from {neighbour:.3f} m/s"
    assert [a["settings"] for a in result.solution.notes["attempts"]] == [WARM_SETTINGS.name]
    assert result.cycle.figures["J"] == pytest.approx(j_at(table, speed), rel=1e-6)
