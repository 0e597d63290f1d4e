"""A gait atlas: optimal steps over a sweep of speeds, each warm-started from its neighbour.

The sweep starts from a cold solve at the first speed that solves and walks outward
in both directions, warm-starting every speed from the last verified neighbour; where
a warm start fails the pipeline retries that speed from a cold guess; where that fails
too, an optional ``fallback`` (the design-study sweep's multi-start) gets the speed, and
only then does the sweep record a failure and go on. A resumed sweep hands over the
speeds it has (``done``): they are not solved again but warm-start their neighbours.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from bipgait_ros.gait.pipeline import GaitFailure, GaitResult, solve_and_verify
from bipgait_ros.gait.seeds import SeedTable
from bipgait_ros.gait.solve import GaitSolution, GaitSolver, Progress


@dataclass
class AtlasEntry:
    speed: float
    result: GaitResult | None
    failure: str = ""
    warm_from: float | None = None
    error: GaitFailure | None = None   # the last failure (its reason, and what it solved)
    wall_time_s: float = 0.0           # warm start, cold retry and fallback together

    def row(self) -> dict:
        out = {"speed": self.speed, "verified": self.result is not None, "warm_from": self.warm_from}
        if self.result is None:
            out["failure"] = self.failure
            return out
        f, rep = self.result.cycle.figures, self.result.solution.report
        for key in ("step_length", "step_time", "t_ds", "t_ss", "ds_share", "J", "J_normalized",
                    "energy_per_step", "mean_power", "energy_per_meter", "peak_torque",
                    "peak_normal_force_ratio"):
            out[key] = f[key]
        out["solver"] = {"status": rep.status, "iterations": rep.iterations, "solve_time_s": rep.solve_time_s,
                         "initial_guess": self.result.solution.initial_guess}
        return out


@dataclass
class Atlas:
    entries: list[AtlasEntry] = field(default_factory=list)

    def rows(self) -> list[dict]:
        return [e.row() for e in sorted(self.entries, key=lambda e: e.speed)]

    def feasible_range(self) -> tuple[float, float] | None:
        ok = [e.speed for e in self.entries if e.result is not None]
        return (min(ok), max(ok)) if ok else None


def parse_range(spec: str, what: str = "speeds") -> list[float]:
    """'0.2:1.6:0.1' -> [0.2, 0.3, ..., 1.6] (inclusive), or a comma list '0.4,1.3'."""
    try:
        if ":" in spec:
            start, stop, step = (float(x) for x in spec.split(":"))
            if not step > 0 or not stop >= start:
                raise ValueError
            n = int(np.floor((stop - start) / step + 1e-9)) + 1
            return [round(start + k * step, 6) for k in range(n)]
        values = [float(x) for x in spec.split(",")]
        if not all(np.isfinite(values)):
            raise ValueError
        return values
    except ValueError:
        raise ValueError(f"{what} {spec!r}: give START:STOP:STEP with STEP > 0 and STOP >= START, "
                         "or a comma-separated list of numbers") from None


def parse_speeds(spec: str) -> list[float]:
    return parse_range(spec, "speeds")


def _attempt(solver: GaitSolver, speed: float, warm: GaitSolution | None, fallback,
             on_progress=None, seeds=None) -> AtlasEntry:
    started = time.perf_counter()
    entry = AtlasEntry(speed, None, warm_from=warm.speed if warm else None)
    try:
        entry.result = solve_and_verify(solver, speed, warm_start=warm, on_progress=on_progress, seeds=seeds)
    except GaitFailure as exc:
        entry.failure, entry.error = f"{exc.reason}: {exc}", exc
        if fallback is not None:
            entry.result, failure = fallback(speed)
            if entry.result is None:
                entry.failure += f"; {failure}"
            else:
                entry.warm_from = None
    entry.wall_time_s = time.perf_counter() - started
    return entry


def sweep(solver: GaitSolver, speeds: list[float], start_speed: float | None = None, log=print,
          done: dict[float, GaitSolution | None] | None = None,
          on_entry: Callable[[AtlasEntry], None] | None = None,
          fallback: Callable[[float], tuple[GaitResult | None, str]] | None = None,
          on_progress: Callable[[float, Progress], None] | None = None,
          seeds: SeedTable | None = None) -> Atlas:
    """Solve every speed, warm-starting from the neighbour already solved.

    ``log`` gets a line per speed solved; ``on_progress(speed, progress)`` each solver
    iteration. ``done``: speeds settled earlier, not solved again: their solution (a
    warm start for the neighbours) or None (a recorded failure). ``on_entry``: called
    with each new entry as soon as it is settled (to keep it on disk).
    ``fallback(speed)``: tried where the warm and the cold start both failed; returns
    (result or None, why not). ``seeds``: a seed table that starts a speed with no
    neighbour solved yet (the first) instead of the cold guess: another robot file's
    (seeds.find_seed_table) for a changed robot's sweep.
    """
    speeds = sorted(speeds)
    start = speeds.index(min(speeds, key=lambda v: abs(v - start_speed))) if start_speed else 0
    atlas = Atlas()
    solved = dict(done or {})
    for direction in (range(start, len(speeds)), range(start - 1, -1, -1)):
        warm = solved.get(speeds[start])
        for k in direction:
            if speeds[k] in solved:  # settled earlier (or the start, going down)
                warm = solved[speeds[k]] or warm
                continue
            report = None if on_progress is None else (lambda p, v=speeds[k]: on_progress(v, p))
            entry = _attempt(solver, speeds[k], warm, fallback, report,  # falls back to cold by itself
                             seeds if warm is None else None)
            atlas.entries.append(entry)
            solved[speeds[k]] = entry.result.solution if entry.result else None
            log(f"{speeds[k]:.3f} m/s: " + ("verified" if entry.result else entry.failure))
            if on_entry is not None:
                on_entry(entry)
            if entry.result is not None:
                warm = entry.result.solution
    return atlas
