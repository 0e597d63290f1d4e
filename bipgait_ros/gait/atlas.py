"""A gait atlas: optimal steps over a sweep of speeds, each warm-started from its neighbour.

The sweep starts from a cold solve at the first speed that solves and walks outward
in both directions, warm-starting every speed from the last verified neighbour; where
a warm start fails the pipeline retries that speed from a cold guess, and only then does
the sweep record a failure and go on.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from bipgait_ros.gait.pipeline import GaitFailure, GaitResult, solve_and_verify
from bipgait_ros.gait.solve import GaitSolver, Progress


@dataclass
class AtlasEntry:
    speed: float
    result: GaitResult | None
    failure: str = ""
    warm_from: float | None = None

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


def parse_speeds(spec: str) -> list[float]:
    """'0.2:1.6:0.1' -> [0.2, 0.3, ..., 1.6] (inclusive), or a comma list '0.4,1.3'."""
    try:
        if ":" in spec:
            start, stop, step = (float(x) for x in spec.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            n = int(np.floor((stop - start) / step + 1e-9)) + 1
            return [round(start + k * step, 6) for k in range(n)]
        return [float(x) for x in spec.split(",")]
    except ValueError:
        raise ValueError(f"speeds {spec!r}: give START:STOP:STEP with STEP > 0 and STOP >= START, "
                         "or a comma-separated list") from None


def _attempt(solver: GaitSolver, speed: float, warm: GaitResult | None, on_progress=None) -> AtlasEntry:
    try:
        result = solve_and_verify(solver, speed, warm_start=warm.solution if warm else None,
                                  on_progress=on_progress)
        return AtlasEntry(speed, result, warm_from=warm.solution.speed if warm else None)
    except GaitFailure as exc:
        return AtlasEntry(speed, None, f"{exc.reason}: {exc}", warm_from=warm.solution.speed if warm else None)


def sweep(solver: GaitSolver, speeds: list[float], start_speed: float | None = None, log=print,
          on_progress: Callable[[float, Progress], None] | None = None) -> Atlas:
    """Solve every speed, warm-starting from the neighbour already solved. ``log`` gets a
    line per speed solved; ``on_progress(speed, progress)`` each solver iteration."""
    speeds = sorted(speeds)
    start = speeds.index(min(speeds, key=lambda v: abs(v - start_speed))) if start_speed else 0
    atlas = Atlas()
    for direction in (range(start, len(speeds)), range(start - 1, -1, -1)):
        warm = next((e.result for e in atlas.entries if e.speed == speeds[start] and e.result), None)
        for k in direction:
            report = None if on_progress is None else (lambda p, v=speeds[k]: on_progress(v, p))
            entry = _attempt(solver, speeds[k], warm, report)  # falls back to cold by itself
            atlas.entries.append(entry)
            log(f"{speeds[k]:.3f} m/s: " + ("verified" if entry.result else entry.failure))
            if entry.result is not None:
                warm = entry.result
    return atlas
