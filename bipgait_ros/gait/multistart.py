"""Multi-start cold solves: how the local optimum found depends on the initial guess.

The NLP is non-convex and has several local optima (the paper notes it too). A
multi-start solves from a grid of cold guesses (initial step length x double-support
share), in parallel processes on the available cores, keeps the best verified optimum
and reports the spread of all of them. This is a search, not a proof: the best of the
grid is reported as "best found", never as the global optimum.
"""
from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import threading
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict

from bipgait_ros.gait.guess import GuessShape
from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.pipeline import GaitFailure, GaitResult, solve_and_verify
from bipgait_ros.gait.solve import GaitSolver
from bipgait_ros.model.robot import load_robot

DEFAULT_STEP_LENGTHS = (0.35, 0.5, 0.65)
DEFAULT_DS_SHARES = (0.05, 0.15)

_worker_solver: GaitSolver | None = None
_progress_queue = None


def _init_worker(robot_file: str, options: GaitOptions, progress_queue=None) -> None:
    global _worker_solver, _progress_queue
    _worker_solver = GaitSolver(load_robot(robot_file), options)
    _progress_queue = progress_queue


def _solve_shape(solver: GaitSolver, speed: float, shape: GuessShape, on_progress=None):
    """One cold solve: (shape, GaitResult or None, failure text)."""
    try:
        return shape, solve_and_verify(solver, speed, shape=shape, on_progress=on_progress), ""
    except GaitFailure as exc:
        return shape, None, f"{exc.reason}: {exc}"


def _solve_one(speed: float, shape: GuessShape, index: int = 0):
    """One cold solve in a worker process; its solver iterations go to the progress
    queue as (index, Progress) when there is one."""
    queue = _progress_queue
    report = None if queue is None else (lambda p: queue.put((index, p)))
    return _solve_shape(_worker_solver, speed, shape, report)


def guess_grid(step_lengths=DEFAULT_STEP_LENGTHS, ds_shares=DEFAULT_DS_SHARES) -> list[GuessShape]:
    return [GuessShape(step_length=ls, ds_share=ds) for ls, ds in itertools.product(step_lengths, ds_shares)]


def _forward(queue, on_progress) -> None:
    """Hand the workers' (start index, Progress) to ``on_progress`` until None comes."""
    while (item := queue.get()) is not None:
        on_progress(*item)


def multistart(robot_file: str, options: GaitOptions, speed: float, shapes: list[GuessShape],
               workers: int | None = None, on_row=None,
               on_progress=None) -> tuple[GaitResult | None, list[dict]]:
    """Solve from every shape; return (best verified result or None, one row per start).
    ``on_row(row)`` is called with each start's row as its result comes in (in order);
    ``on_progress(start index, Progress)`` with the workers' solver iterations (through
    a queue, in a thread of this process)."""
    workers = max(1, min(workers or os.cpu_count() or 1, len(shapes)))
    ctx = mp.get_context("spawn")
    queue = forwarder = None
    if on_progress is not None:
        queue = ctx.Queue()
        forwarder = threading.Thread(target=_forward, args=(queue, on_progress),
                                     name="multistart-progress", daemon=True)
        forwarder.start()
    try:
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(str(robot_file), options, queue)) as pool:
            return _best_of(pool.map(_solve_one, [speed] * len(shapes), shapes,
                                     range(len(shapes))), on_row)
    finally:
        if queue is not None:
            queue.put(None)
            forwarder.join(timeout=10.0)


def multistart_in_process(solver: GaitSolver, speed: float,
                          shapes: list[GuessShape]) -> tuple[GaitResult | None, list[dict]]:
    """:func:`multistart` one start after the other with a solver already built (where
    processes cannot be started, as in a Dask worker, or the cores are taken anyway)."""
    return _best_of(_solve_shape(solver, speed, shape) for shape in shapes)


def _best_of(outcomes, on_row=None) -> tuple[GaitResult | None, list[dict]]:
    """(best verified result or None, one row per start); ``on_row(row)`` as each comes in."""
    rows, best = [], None
    for shape, result, failure in outcomes:
        row = {"guess": asdict(shape), "verified": result is not None}
        if result is None:
            row["failure"] = failure
        else:
            f, rep = result.cycle.figures, result.solution.report
            row.update({k: f[k] for k in ("J", "step_length", "step_time", "ds_share", "energy_per_meter")})
            row.update({"iterations": rep.iterations, "solve_time_s": rep.solve_time_s})
            if best is None or f["J"] < best.cycle.figures["J"]:
                best = result
        rows.append(row)
        if on_row is not None:
            on_row(row)
    return best, rows


def spread(rows: list[dict]) -> dict:
    """Summary of the local optima found: count, J range, distinct step lengths."""
    found = [r for r in rows if r["verified"]]
    if not found:
        return {"starts": len(rows), "verified": 0}
    js = [r["J"] for r in found]
    return {
        "starts": len(rows),
        "verified": len(found),
        "J_min": min(js),
        "J_max": max(js),
        "J_spread_relative": (max(js) - min(js)) / min(js),
        "step_lengths": sorted({round(r["step_length"], 3) for r in found}),
        "ds_shares": sorted({round(r["ds_share"], 3) for r in found}),
    }
