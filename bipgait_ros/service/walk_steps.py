"""Where the node's walk engine gets its steps (``gait.walk_engine.StepSource``), without ROS.

* Cycles come from the :class:`~bipgait_ros.service.gait_service.GaitService` (its cache,
  seed-table warm starts and worker processes), fetched once per speed and kept, so the
  cycle a transition is solved against is exactly the cycle walked.
* Routes (transitions, start and stop steps: ``WalkPlanner.bridge`` / ``start_to`` /
  ``stop_from``) are solved in one worker process of their own (``spawn``; its
  ``WalkPlanner`` keeps its step solvers and in-memory caches across routes). A
  process, not a thread: the solve then never holds the node's interpreter, so the
  stream thread keeps its deadlines. Steps solved are written to ``<cache_dir>/steps``
  and read from there or from the packaged steps before anything is solved
  (``gait.step_cache.StepStore``, the worker planner's store).
* A route that is no longer wanted (superseded, timed out) is abandoned, not killed:
  killing would lose the worker's built solvers (tens of seconds to rebuild), and the
  step it solves is cached for the next time. Routes queue behind it meanwhile.
  (``multiprocessing.Pool``: :meth:`WalkStepSource.close` terminates the worker; a
  worker that dies loses its route, which the engine's ``solve_timeout_s`` then drops.)
"""
from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from bipgait_ros.gait.pipeline import GaitFailure, GaitResult
from bipgait_ros.gait.steps import Step
from bipgait_ros.gait.walk import WalkPlanner
from bipgait_ros.gait.walk_engine import Route

STEPS_DIR = "steps"

_planner: WalkPlanner | None = None


def _log(message: str) -> None:
    print(f"[walk steps] {message}", file=sys.stderr, flush=True)


def _init_worker(robot_file: str, options, limits: dict, store: str, parent_pid: int) -> None:
    global _planner
    from bipgait_ros.gait.nlp import BOUNDED_STEP, CYCLE_STEP, STOP_STEP
    from bipgait_ros.gait.step_cache import StepStore
    from bipgait_ros.gait.steps import StepSolvers
    from bipgait_ros.model.robot import load_robot
    from bipgait_ros.service.workers import _exit_with_parent

    _exit_with_parent(parent_pid)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _planner = WalkPlanner(StepSolvers(load_robot(robot_file), options), log=_log,
                           store=StepStore(Path(store) if store else None), **limits)
    # what reading a stored step needs, now rather than in the first speed command's wait
    for kind in (CYCLE_STEP, BOUNDED_STEP, STOP_STEP):
        _planner.solvers.nlp(kind)
    _planner.solvers.rest()


def _candidates(planner: WalkPlanner, a: float, b: float) -> list:
    """(kind, from, to) of every step a route from a to b may use (grid speeds between)."""
    grid = [v for v in planner.grid_speeds(min(a, b), max(a, b)) if v > 0.0]
    out = [("transition", u, v) for u in grid for v in grid if u != v]
    if a == 0.0:
        out += [("start", 0.0, v) for v in grid]
    if b == 0.0:
        out += [("stop", v, 0.0) for v in grid]
    return out


def _solve_route(a: float, b: float, cycles: dict) -> Route:
    """In the worker: the steps from cycle speed a (0 = rest) to b (0 = rest)."""
    planner = _planner
    planner.cycles.update(cycles)
    steps = planner.route(a, b)
    return Route(a, b, tuple(steps), planner.cycle_step(b) if b != 0.0 else None)


class WalkStepSource:
    """Routes and cycles for :class:`~bipgait_ros.gait.walk_engine.WalkEngine` (module doc).

    ``service``: the node's GaitService (cycles); ``max_speed_change``: the largest
    speed change one transition is asked to make (``WalkPlanner``)."""

    def __init__(self, service, max_speed_change: float = 0.2, speed_resolution: float = 0.1):
        settings = service.settings
        self.service = service
        self.limits = {"min_speed": max(settings.min_speed, speed_resolution), "max_speed": settings.max_speed,
                       "speed_resolution": speed_resolution, "max_speed_change": max_speed_change}
        self._check = WalkPlanner(None, **self.limits)  # only its check_speed: no solver
        cache = settings.resolved_cache_dir()
        self.store = cache / STEPS_DIR
        self._init = (str(settings.resolved_robot_file()), settings.gait_options(), self.limits,
                      str(self.store), os.getpid())
        # one worker, started by the first route or by start(): its start-up (a spawned
        # interpreter importing CasADi) takes seconds, which that route waits for
        self._pool = None
        self._pool_lock = threading.Lock()
        self._threads = ThreadPoolExecutor(2, thread_name_prefix="bipgait-walk")
        self._cycles: dict[float, GaitResult] = {}
        self._abandoned: set = set()

    # ----------------------------------------------------------------- StepSource
    def check_speed(self, speed) -> float:
        return self._check.check_speed(speed)

    def route(self, from_speed: float, to_speed: float) -> Future:
        out: Future = Future()
        self._threads.submit(self._route, from_speed, to_speed, out)
        return out

    def cancel(self, future: Future) -> None:
        self._abandoned.add(id(future))

    def start(self) -> None:
        """Start the worker process now (a node that will walk: prewarm)."""
        with self._pool_lock:
            if self._pool is None:
                self._pool = multiprocessing.get_context("spawn").Pool(1, _init_worker, self._init)

    # ----------------------------------------------------------------- cycles
    def adopt(self, speed: float, result: GaitResult) -> Step:
        """Walk ``result`` as the cycle of ``speed`` from now on (the gait a GetGait
        stream plays, taken over by a speed command); its cycle step."""
        self._cycles[speed] = result
        return Step.from_cycle(result)

    def cycle_result(self, speed: float) -> GaitResult:
        """The GaitService's verified cycle of a grid speed (blocks while it is solved)."""
        if speed not in self._cycles:
            answer = self.service.request(speed).future.result()
            entry = self.service.entry(speed)
            if not answer.success or entry is None:
                raise GaitFailure(answer.reason or "solver_failure", f"no cycle at {speed:.2f} m/s: {answer.message}")
            self._cycles.setdefault(speed, GaitResult(entry.solution, entry.cycle))
        return self._cycles[speed]

    # ----------------------------------------------------------------- internals
    def _route(self, a: float, b: float, out: Future) -> None:
        try:
            if a > 0.0 and b > 0.0:  # a chain may pass through the grid speeds between
                speeds = {v for (_, u, w) in _candidates(self._check, a, b) for v in (u, w)}
            else:  # a start or stop: the worker solves any slower cycle it falls back on
                speeds = {max(a, b)}
            cycles = {v: self.cycle_result(v) for v in sorted(speeds)}
            self.start()
            self._pool.apply_async(_solve_route, (a, b, cycles), callback=lambda r: self._settle(out, r),
                                   error_callback=lambda e: self._settle(out, error=e))
        except BaseException as exc:  # noqa: BLE001 - the engine reports it
            self._settle(out, error=exc)

    def _settle(self, out: Future, route: Route | None = None, error: BaseException | None = None) -> None:
        if id(out) in self._abandoned:
            self._abandoned.discard(id(out))
            return
        if error is not None:
            out.set_exception(error)
        else:
            out.set_result(route)

    def close(self) -> None:
        # The pool first: its worker dies with the thread that started it (PR_SET_PDEATHSIG,
        # workers._exit_with_parent), often one of these threads; killed while idle it holds
        # the pool's task-queue lock, and Pool.terminate() then waits for it forever (the
        # node hung on shutdown after a benchmark's commands).
        with self._pool_lock:
            if self._pool is not None:
                self._pool.terminate()
        self._threads.shutdown(wait=False, cancel_futures=True)
