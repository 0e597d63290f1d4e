"""Solve, verify, classify: one call from a speed to a trusted gait or a named failure.

Used by the command line and by the node's service layer alike, so both say the same
thing about the same solve.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, replace
from typing import Callable

from bipgait_ros.gait.cycle import GaitCycle
from bipgait_ros.gait.guess import GuessShape
from bipgait_ros.gait.nlp import GaitNLP
from bipgait_ros.gait.seeds import SeedTable, of_another_robot
from bipgait_ros.gait.solve import (SCREENING, WARM_PRIMAL_DUAL, Budget, GaitSolution, GaitSolver, Progress,
                                   Screening, SolveCancelled, WarmSettings)
from bipgait_ros.gait.verify import sample_and_verify

WARM_SETTINGS = WarmSettings("primal-dual, pushes 1e-6", push=1e-6)
"""How a warm attempt starts from an optimum (bench_warm.py; docs/SOLVER.md, "Robust warm starts")."""
WARM_SETTINGS_ALT = WarmSettings("primal-dual, pushes 1e-4", push=1e-4)
"""The second try from the same optimum: pushed further into the interior, another path."""
WARM_BUDGET = Budget(iterations=40, seconds=10.0)
"""Where a warm attempt with another warm start after it stops: past 40 iterations the
chain's next start is the better bet (bench_warm.py); 10 s is 6x what 40 iterations took
at load 6, for iterations turned pathologically dear."""
WARM_LAST_BUDGET = Budget(seconds=60.0)
"""The last warm attempt before the cold guess: its iterations (WARM_MAX_ITER) or a
minute, whichever comes first (a pathological warm start went on for 300 s and more)."""
WARM_OTHER_ROBOT_BUDGET = Budget(seconds=20.0)
"""That last attempt where it starts from another robot file's optimum (seeds.find_seed_table):
from the BIP's table its verified runs took 6-8 s (legs 5 % longer at 0.4 m/s, ankle torques
limited to 150 N m at 1.3 m/s), a failed one 60 s for 85 iterations (the longer legs at
1.3 m/s) before the cold guess's 30 s; docs/SOLVER.md, "A changed robot file"."""

INFEASIBLE_STATUSES = ("Infeasible_Problem_Detected", "Restoration_Failed",
                       "Converged_To_Local_Infeasibility")


class GaitFailure(RuntimeError):
    """No trusted gait. ``reason`` is one of REASONS; ``str()`` says what happened."""

    REASONS = ("out_of_range", "infeasible", "solver_failure", "verification_failed", "cancelled")

    def __init__(self, reason: str, message: str, solution: GaitSolution | None = None,
                 cycle: GaitCycle | None = None):
        super().__init__(message)
        self.reason = reason
        self.solution = solution
        self.cycle = cycle


@dataclass
class GaitResult:
    solution: GaitSolution
    cycle: GaitCycle


@dataclass(frozen=True)
class Attempt:
    """One start of the fallback chain of :func:`solve_and_verify`."""

    start: GaitSolution | None   # an earlier optimum, moved to the speed; None: the cold guess
    settings: WarmSettings = WARM_SETTINGS
    budget: Budget | None = None  # None: the solver's own limit (WARM_MAX_ITER warm, else max_iter)
    screened: bool = False        # IPOPT on the rows near their bounds (solve.Screening)


def warm_attempts(warm_start: GaitSolution | None, seeded: list[GaitSolution], speed: float) -> list[Attempt]:
    """The warm starts to try, in order, before the cold guess: the seed table's entry
    (``seeded[0]``: for a table speed its own optimum, between two the neighbour the
    table picks, ``SeedTable.warm_start``), the cached neighbour ``warm_start``, the table's other
    neighbour (``seeded[1:]``), each with WARM_SETTINGS, screened (:func:`_first_try`) and
    stopped at WARM_BUDGET; then the first of them once more with WARM_SETTINGS_ALT on the
    whole NLP (another path of iterates from the same start) and WARM_LAST_BUDGET, as a
    cold solve can take minutes (WARM_OTHER_ROBOT_BUDGET from another robot file's optimum).

    The table comes first even when the neighbour is nearer: from neighbours 0.02 m/s
    below a speed the warm start took 39-115 iterations or did not finish where the
    table's entry took 11-24 (bench_warm.py; docs/SOLVER.md, "Robust warm starts")."""
    optima = seeded[:1] + ([warm_start] if warm_start is not None else []) + seeded[1:]
    if not optima:
        return []
    last = WARM_OTHER_ROBOT_BUDGET if of_another_robot(optima[0]) else WARM_LAST_BUDGET
    return [_first_try(s, speed) for s in optima] + [Attempt(optima[0], WARM_SETTINGS_ALT, last)]


def _first_try(start: GaitSolution, speed: float) -> Attempt:
    """``start`` with WARM_SETTINGS, screened, stopped at WARM_BUDGET; except from an
    optimum at the speed itself (a table speed): pushes of 1e-9 on the whole NLP give that
    optimum back as it is (0-2 iterations), so the cycle's boundary states are the ones the
    packaged steps were solved between (to 1e-9; pushes of 1e-6, or screening, moved them
    beyond that and no packaged step was served). Another robot file's optimum
    (``seeds.find_seed_table``) is no optimum here, whatever its speed."""
    if abs(start.speed - speed) < 1e-9 and not of_another_robot(start):
        return Attempt(start, WARM_PRIMAL_DUAL, WARM_BUDGET)
    return Attempt(start, WARM_SETTINGS, WARM_BUDGET, screened=True)


def solve_and_verify(
    solver: GaitSolver,
    speed: float,
    warm_start: GaitSolution | None = None,
    shape: GuessShape = GuessShape(),
    on_progress: Callable[[Progress], None] | None = None,
    cancel: threading.Event | None = None,
    retry_cold: bool = True,
    seeds: SeedTable | None = None,
    screening: Screening | None = SCREENING,
) -> GaitResult:
    """A verified optimum at ``speed``, or :class:`GaitFailure` saying why not.

    Tries the starts of :func:`warm_attempts` (the seed table's entry for ``speed``, the
    cached neighbour ``warm_start``, the table's other entry, the first of them again with
    other settings), each with a bounded budget, and last the cold guess: a neighbour's
    optimum is a convenience, never a reason to fail, and a warm start that wanders (with
    the gait-quality defaults a start 0.02 m/s away can take hundreds of iterations where
    the table's entry takes tens) costs WARM_BUDGET iterations, not minutes. Every
    attempt is listed in the solution's ``notes["attempts"]``; the failed ones also in
    ``notes["warm_start_failed"]``, and the solution's ``initial_guess`` names the start
    that succeeded (and the failed ones before it).

    With ``retry_cold`` false only the first start is tried, with WARM_MAX_ITER
    iterations and no time limit (for timing one warm start, or polishing a table from
    given neighbours).

    Warm attempts are screened (:class:`~bipgait_ros.gait.solve.Screening`: IPOPT sees
    the rows near their bounds, 2-3x cheaper iterations) unless ``screening`` is None;
    the cold guess never is (from it, screening took 171 -> 461 iterations at 0.4 m/s:
    the rows near their bounds at a guess say little about the optimum's).
    """
    seeded = seeds.warm_starts(solver.options, speed) if seeds is not None and seeds.covers(speed) else []
    chain = warm_attempts(warm_start, seeded, speed)
    if not retry_cold and chain:
        chain = [replace(chain[0], budget=None)]
    else:
        chain.append(Attempt(None, budget=None))
    tried, failed = [], []
    for attempt in chain:
        try:
            result = _solve_once(solver, speed, attempt, shape, on_progress, cancel,
                                 screening if attempt.screened else None)
        except GaitFailure as exc:
            if exc.reason == "cancelled":
                raise
            tried.append(_attempt_note(attempt, exc.solution, exc.reason))
            failed.append(str(exc))
            if attempt is chain[-1]:
                if len(failed) > 1:
                    exc.args = (f"{exc} (before it: {'; '.join(failed[:-1])})",)
                raise
            continue
        solution = result.solution
        solution.notes["attempts"] = tried + [_attempt_note(attempt, solution, "verified")]
        if failed:
            solution.notes["warm_start_failed"] = "; ".join(failed)
            solution.initial_guess += " after " + "; ".join(
                f"{n['start']}: {n['outcome']}, {n['iterations']} iterations" for n in tried)
        return result


def _attempt_note(attempt: Attempt, solution: GaitSolution, outcome: str) -> dict:
    """One attempt for ``notes["attempts"]`` (JSON-safe)."""
    rep = solution.report
    return {"start": solution.initial_guess,
            "settings": attempt.settings.name if attempt.start is not None else "cold",
            "budget": str(attempt.budget) if attempt.budget is not None else None,
            "outcome": outcome + (f" ({rep.message})" if rep.message else ""),
            "status": rep.status, "iterations": rep.iterations, "solve_s": rep.solve_time_s,
            "screening": solution.notes.get("screening")}


def _solve_once(solver, speed, attempt: Attempt, shape, on_progress, cancel, screening) -> GaitResult:
    try:
        solution = solver.solve(speed, warm_start=attempt.start, shape=shape, on_progress=on_progress,
                                cancel=cancel, settings=attempt.settings, budget=attempt.budget,
                                screening=screening)
    except SolveCancelled as exc:
        raise GaitFailure("cancelled", str(exc)) from exc
    report = solution.report
    if not report.success:
        reason = "infeasible" if report.status in INFEASIBLE_STATUSES else "solver_failure"
        raise GaitFailure(
            reason,
            f"{report.name.upper()} did not find a feasible optimum at {speed} m/s: {report.status} "
            f"after {report.iterations} iterations, {report.solve_time_s:.1f} s ({solution.initial_guess})",
            solution,
        )
    return verified_result(solver.nlp, solution)


def verified_result(nlp: GaitNLP, solution: GaitSolution) -> GaitResult:
    """The cycle of an optimum sampled and verified on the 1 kHz grid; GaitFailure
    ("verification_failed") if it violates a constraint there."""
    cycle = sample_and_verify(nlp, solution)
    if not cycle.verification["passed"]:
        raise GaitFailure(
            "verification_failed",
            f"the optimum at {solution.speed} m/s violates constraints on the 1 kHz grid: "
            + "; ".join(cycle.verification["failures"]),
            solution, cycle,
        )
    return GaitResult(solution, cycle)
