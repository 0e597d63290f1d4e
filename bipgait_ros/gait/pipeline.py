"""Solve, verify, classify: one call from a speed to a trusted gait or a named failure.

Used by the command line and by the node's service layer alike, so both say the same
thing about the same solve.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable

from bipgait_ros.gait.cycle import GaitCycle
from bipgait_ros.gait.guess import GuessShape
from bipgait_ros.gait.seeds import SeedTable
from bipgait_ros.gait.solve import GaitSolution, GaitSolver, Progress, SolveCancelled
from bipgait_ros.gait.verify import sample_and_verify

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


def solve_and_verify(
    solver: GaitSolver,
    speed: float,
    warm_start: GaitSolution | None = None,
    shape: GuessShape = GuessShape(),
    on_progress: Callable[[Progress], None] | None = None,
    cancel: threading.Event | None = None,
    retry_cold: bool = True,
    seeds: SeedTable | None = None,
) -> GaitResult:
    """A verified optimum at ``speed``, or :class:`GaitFailure` saying why not.

    A seed table (``seeds.py``) that spans ``speed`` gives the warm start unless
    ``warm_start`` is nearer: a cached neighbour 0.1 m/s away loses to the table's optimum
    at the speed itself (with the gait-quality defaults the 0.4 -> 0.5 m/s warm start
    falls back to a long cold solve, the table's 0.5 m/s optimum takes 0-1 iterations).

    A warm start that fails (no optimum, or one that fails verification) is retried once
    from the cold guess (unless ``retry_cold`` is false, as for timing warm starts): a
    neighbour's optimum is a convenience, never a reason to fail.
    """
    if seeds is not None and seeds.covers(speed):
        seeded = seeds.warm_start(solver.options, speed)
        if warm_start is None or abs(seeded.speed - speed) <= abs(warm_start.speed - speed):
            warm_start = seeded
    if warm_start is not None and not retry_cold:
        return _solve_once(solver, speed, warm_start, shape, on_progress, cancel)
    if warm_start is not None:
        try:
            return _solve_once(solver, speed, warm_start, shape, on_progress, cancel)
        except GaitFailure as exc:
            if exc.reason == "cancelled":
                raise
            result = _solve_once(solver, speed, None, shape, on_progress, cancel)
            result.solution.notes["warm_start_failed"] = (
                f"{warm_start.notes.get('seed_table') or f'from {warm_start.speed:.3f} m/s'}: {exc}")
            return result
    return _solve_once(solver, speed, None, shape, on_progress, cancel)


def _solve_once(solver, speed, warm_start, shape, on_progress, cancel) -> GaitResult:
    try:
        solution = solver.solve(speed, warm_start=warm_start, shape=shape,
                                on_progress=on_progress, cancel=cancel)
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
    cycle = sample_and_verify(solver.nlp, solution)
    if not cycle.verification["passed"]:
        raise GaitFailure(
            "verification_failed",
            f"the optimum at {speed} m/s violates constraints on the 1 kHz grid: "
            + "; ".join(cycle.verification["failures"]),
            solution, cycle,
        )
    return GaitResult(solution, cycle)
