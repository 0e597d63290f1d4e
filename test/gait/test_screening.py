"""Constraint screening (solve.Screening, issue 12): IPOPT sees the equalities and the rows
near their bounds; a screened warm start reaches the whole NLP's optimum, and a dropped row
that the screened optimum violates is imposed in another round."""
import numpy as np
import pytest

from bipgait_ros.gait.pipeline import WARM_SETTINGS
from bipgait_ros.gait.solve import SCREENING, Screening
from bipgait_ros.gait.verify import sample_and_verify


def violations(solver, solution, speed):
    """Rows of the whole NLP violated by more than 1e-7: none where no dropped row is
    crossed (the imposed ones hold to IPOPT's bound relaxation, 1e-8)."""
    g = solver.constraint_values(solution.z, speed)
    nlp = solver.nlp
    return int(np.sum((g < nlp.lbg - 1e-7) | (g > nlp.ubg + 1e-7)))


@pytest.fixture(scope="module")
def whole(solver, table):
    """1.25 m/s warm from the table's 1.2 m/s entry on the whole NLP (no screening)."""
    return solver.solve(1.25, warm_start=table.warm_start(solver.options, 1.2), settings=WARM_SETTINGS)


def test_rows_are_the_equalities_the_near_rows_the_active_and_the_imposed(solver):
    nlp = solver.nlp
    equal = nlp.lbg == nlp.ubg
    both = np.isfinite(nlp.lbg) & np.isfinite(nlp.ubg)
    g = np.where(both, (nlp.lbg + nlp.ubg) / 2, np.where(np.isfinite(nlp.lbg), nlp.lbg + 1.0, nlp.ubg - 1.0))
    assert np.min(np.minimum(g - nlp.lbg, nlp.ubg - g)[~equal]) > 0.3  # every inequality far from its bounds
    free = np.flatnonzero(~equal & (nlp.g_family != "joint_bounds"))
    joint = np.flatnonzero(nlp.g_family == "joint_bounds")
    near, moved, imposed, active = free[0], joint[0], free[5], free[9]
    g[near] = nlp.lbg[near] + 0.05 if np.isfinite(nlp.lbg[near]) else nlp.ubg[near] - 0.05
    g[moved] = nlp.lbg[moved] + 0.2  # within the joint margin (0.3 rad), not the others' 0.1
    lam = np.zeros_like(g)
    lam[active] = 1.0
    lam[free[11]] = 1e-7  # under ACTIVE_MULTIPLIER of the largest: not active
    rows = SCREENING.rows(nlp, [g], imposed=[imposed], lam_g=lam)
    assert set(rows) == set(np.flatnonzero(equal)) | {near, moved, imposed, active}
    # a second point adds its own near rows
    g2 = g.copy()
    g2[free[20]] = nlp.lbg[free[20]] - 1.0 if np.isfinite(nlp.lbg[free[20]]) else nlp.ubg[free[20]] + 1.0
    assert free[20] in SCREENING.rows(nlp, [g, g2]) and free[20] not in SCREENING.rows(nlp, [g])


@pytest.mark.parametrize("start_speed, speed", ((1.2, 1.25), (0.5, 0.4), (1.2, 1.3)))
def test_a_screened_warm_start_reaches_the_whole_nlps_optimum(solver, table, whole, start_speed, speed):
    """0.05 m/s from the start (1.25 m/s: the whole NLP's optimum from the same start) and
    0.1 m/s (0.4, 1.3 m/s, where the table holds the best verified optimum found: the same J)."""
    start = table.warm_start(solver.options, start_speed)
    screened = solver.solve(speed, warm_start=start, settings=WARM_SETTINGS, screening=SCREENING)
    if speed == 1.25:
        reference = sample_and_verify(solver.nlp, whole).figures["J"]
    else:
        reference = table.J[int(np.argmin(np.abs(table.speeds - speed)))]
    assert screened.report.success
    (only,) = screened.notes["screening"]  # one round: nothing dropped was crossed
    assert only["violated"] == 0
    assert only["rows"] < len(solver.nlp.lbg) / 3  # 540-1040 of 3378 rows
    assert violations(solver, screened, speed) == 0
    cycle = sample_and_verify(solver.nlp, screened)
    assert cycle.verification["passed"]
    assert cycle.figures["J"] == pytest.approx(reference, rel=1e-6)
    # multipliers for the whole NLP (zero on the dropped rows), so the result warm-starts anything
    assert screened.lam_g.shape == (len(solver.nlp.lbg),)
    assert np.sum(screened.lam_g != 0.0) <= only["rows"]


def test_a_crossed_dropped_row_is_imposed_in_another_round(solver, table, whole):
    """Screened at zero margins only the start's active rows are imposed; the optimum of
    that relaxation crosses dropped rows, which the next rounds impose."""
    tight = Screening(margin=0.0, joint_margin=0.0, rounds=6)
    screened = solver.solve(1.25, warm_start=table.warm_start(solver.options, 1.2), settings=WARM_SETTINGS,
                            screening=tight)
    rounds = screened.notes["screening"]
    assert len(rounds) >= 2 and rounds[0]["violated"] > 0
    assert [r["rows"] for r in rounds] == sorted(r["rows"] for r in rounds)  # rows are only added
    assert screened.report.success and screened.report.iterations == sum(r["iterations"] for r in rounds)
    assert violations(solver, screened, 1.25) == 0
    assert sample_and_verify(solver.nlp, screened).figures["J"] == pytest.approx(
        sample_and_verify(solver.nlp, whole).figures["J"], rel=1e-6)
