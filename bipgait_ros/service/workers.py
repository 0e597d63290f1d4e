"""Solver worker processes: IPOPT runs off the caller's process (CasADi holds the GIL).

Each worker is a ``multiprocessing`` 'spawn' process that builds one
:class:`~bipgait_ros.gait.solve.GaitSolver` at start and keeps it for every task. A
task is one :func:`~bipgait_ros.gait.pipeline.solve_and_verify` call; its progress and
result come back through the worker's own pipe (throttled), its cancellation goes
through a per-worker ``multiprocessing.Event`` handed to the solver as ``cancel``
(IPOPT's iteration callback checks it every iteration). Pipe, task queue and event are
made anew at each start of a worker, so a worker killed mid-message or holding a lock
cannot block its successor; a worker dies with the node (PR_SET_PDEATHSIG).

The parent owns the cancel events: it clears a worker's event before handing it a task
and sets it to cancel that task, so a late cancel cannot hit the next task. A worker
that dies (crash, kill) fails its task with ``solver_failure`` and is restarted.

Children inherit the parent's whole environment (STACK.md: the ROS wheels' bootstrap
guard must travel with its LD_LIBRARY_PATH).
"""
from __future__ import annotations

import itertools
import logging
import multiprocessing as mp
import multiprocessing.connection as mp_connection
import os
import pickle
import queue
import threading
import time
import traceback
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Callable

PROGRESS_INTERVAL_S = 0.2
"""Worker-side throttle of progress messages (the first and last are always sent)."""
MAX_FAILED_STARTS = 3
"""A worker that dies this many times in a row before it is ready is not restarted:
tasks then fail with the reason instead of a restart loop."""
IDLE_CHECK_S = 1.0
"""An idle worker checks this often that its parent is still alive."""

_log = logging.getLogger("bipgait_ros.service.workers")


@dataclass(frozen=True)
class TaskProgress:
    """What a running task reports: IPOPT's iteration, cost, violation, elapsed time."""

    stage: str
    iteration: int
    cost: float
    constraint_violation: float
    elapsed_s: float


@dataclass
class TaskOutcome:
    """A finished task: ``result`` (a GaitResult) or ``reason`` + ``message``."""

    result: object = None
    reason: str = ""
    message: str = ""

    @property
    def success(self) -> bool:
        return self.result is not None


# --------------------------------------------------------------------------- worker side
def _exit_with_parent(parent_pid: int) -> None:
    """Die with the node: SIGKILL'ed parents leave no orphan solver behind (Linux
    PR_SET_PDEATHSIG; elsewhere the idle loop's parent check does it)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(0)


def _worker_main(index: int, robot_file: str, options, tasks, conn, cancel,
                 parent_pid: int) -> None:
    """The body of one worker process. ``conn``: this worker's own pipe to the parent
    (one writer, so a worker killed mid-message can only break its own pipe)."""
    _exit_with_parent(parent_pid)
    results = _Sender(conn)
    try:
        from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify
        from bipgait_ros.gait.seeds import find_seed_table
        from bipgait_ros.gait.solve import GaitSolver
        from bipgait_ros.model.robot import load_robot

        solver = GaitSolver(load_robot(robot_file), options)
        # a speed with no cached neighbour starts from the packaged seed table, if it fits
        seeds, _ = find_seed_table(solver.robot.source_sha256, options, solver.nlp)
    except BaseException:  # noqa: BLE001 - report whatever stops the set-up
        results.put((index, None, "setup_failed", traceback.format_exc()))
        return
    results.put((index, None, "ready", solver.setup_time_s))
    while True:
        try:
            task = tasks.get(timeout=IDLE_CHECK_S)
        except queue.Empty:
            if os.getppid() != parent_pid:
                return
            continue
        if task is None:
            return
        task_id, speed, warm = task
        last = [0.0]

        def on_progress(p, task_id=task_id, last=last):
            now = time.monotonic()
            if p.iteration == 1 or now - last[0] >= PROGRESS_INTERVAL_S:
                last[0] = now
                results.put((index, task_id, "progress", TaskProgress(
                    "solving", p.iteration, p.cost, p.constraint_violation, p.elapsed_s)))

        try:
            result = solve_and_verify(solver, speed, warm_start=warm, on_progress=on_progress,
                                      cancel=cancel, seeds=seeds)
            results.put((index, task_id, "done", result))
        except GaitFailure as exc:
            results.put((index, task_id, "failed", (exc.reason, str(exc))))
        except BaseException as exc:  # noqa: BLE001 - a bug must not kill the worker
            results.put((index, task_id, "failed", (
                "solver_failure", f"the solver raised {type(exc).__name__}: {exc}")))


class _Sender:
    """``put`` of a result tuple on the worker's pipe."""

    def __init__(self, conn):
        self.conn = conn

    def put(self, item) -> None:
        self.conn.send(item)


# --------------------------------------------------------------------------- parent side
class _Worker:
    """One solver process and what belongs to that process alone: its task queue, its
    cancel event and its result pipe are made anew at each (re)start, so a worker killed
    while holding one of their locks or mid-message cannot block its successor."""

    def __init__(self, index: int, robot_file: str, options):
        self.index = index
        self.ready = False
        self.failed_starts = 0  # deaths in a row before being ready
        self.task_id: int | None = None
        self.args = (robot_file, options)
        self.process = None
        self.tasks = self.cancel = self.conn = None

    def start(self, ctx) -> None:
        self.tasks, self.cancel = ctx.Queue(), ctx.Event()
        self.conn, child_conn = ctx.Pipe(duplex=False)
        self.ready = False
        self.process = ctx.Process(
            target=_worker_main, name=f"bipgait-solver-{self.index}", daemon=True,
            args=(self.index, *self.args, self.tasks, child_conn, self.cancel, os.getpid()))
        self.process.start()
        child_conn.close()  # the child's end: EOF here once the child is gone


@dataclass
class _Task:
    task_id: int
    speed: float
    warm: object
    future: Future
    on_progress: Callable[[TaskProgress], None] | None
    started: float = 0.0
    cancelled: bool = False


class SolverPool:
    """``workers`` solver processes for one (robot file, GaitOptions).

    :meth:`submit` returns a ``concurrent.futures.Future`` of a :class:`TaskOutcome`;
    :meth:`cancel` stops a queued or running task (its outcome: reason ``cancelled``).
    Thread-safe.
    """

    def __init__(self, robot_file, options, workers: int = 1):
        # One BLAS/OpenMP thread per solver (as `bipgait solve`): IPOPT's factorisations
        # are small and extra threads only compete. Children inherit the environment.
        for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(name, "1")
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._queue: list[_Task] = []
        self._running: dict[int, _Task] = {}
        self._workers = [_Worker(i, str(robot_file), options) for i in range(workers)]
        self._closed = False
        self.setup_times: list[float] = []
        self.setup_error = ""
        for w in self._workers:
            w.start(self._ctx)
        self._reader = threading.Thread(target=self._read_results, name="bipgait-solver-results",
                                        daemon=True)
        self._reader.start()

    # -- API
    def submit(self, speed: float, warm=None,
               on_progress: Callable[[TaskProgress], None] | None = None) -> tuple[int, Future]:
        future: Future = Future()
        with self._lock:
            if self._closed or self.setup_error:
                future.set_result(TaskOutcome(
                    reason="solver_failure",
                    message=self.setup_error and f"no solver: {self.setup_error.strip().splitlines()[-1]}"
                    or "the solver pool is shut down"))
                return 0, future
            task = _Task(next(self._ids), float(speed), warm, future, on_progress)
            self._queue.append(task)
            self._dispatch_locked()
        return task.task_id, future

    def cancel(self, task_id: int) -> None:
        with self._lock:
            for task in self._queue:
                if task.task_id == task_id:
                    self._queue.remove(task)
                    task.future.set_result(TaskOutcome(
                        reason="cancelled", message="cancelled before the solve started"))
                    return
            for w in self._workers:
                if w.task_id == task_id:
                    self._running[task_id].cancelled = True
                    w.cancel.set()

    def wait_ready(self, timeout: float | None = None) -> bool:
        """Wait until every worker has built its solver (or one failed)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            with self._lock:
                if self.setup_error or all(w.ready for w in self._workers):
                    return not self.setup_error
            if deadline is not None and time.monotonic() > deadline:
                return False
            time.sleep(0.05)

    @property
    def busy(self) -> int:
        with self._lock:
            return len(self._running) + len(self._queue)

    def close(self, timeout: float = 2.0) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            pending = list(self._queue) + list(self._running.values())
            self._queue.clear()
            for w in self._workers:
                w.cancel.set()
                try:
                    w.tasks.put(None)
                except (OSError, ValueError):
                    pass
        for task in pending:
            if not task.future.done():
                task.future.set_result(TaskOutcome(reason="cancelled",
                                                   message="the service is shutting down"))
        for w in self._workers:
            if w.process is None:
                continue
            if not w.ready:  # still building its solver: nothing to save, don't wait
                w.process.terminate()
            w.process.join(timeout)
            if w.process.is_alive():
                w.process.kill()
                w.process.join(timeout)

    # -- internals
    def _dispatch_locked(self) -> None:
        for w in self._workers:
            if not self._queue:
                return
            if w.ready and w.task_id is None and w.process.is_alive():
                task = self._queue.pop(0)
                w.cancel.clear()
                w.task_id = task.task_id
                task.started = time.monotonic()
                self._running[task.task_id] = task
                w.tasks.put((task.task_id, task.speed, task.warm))

    def _finish_locked(self, w: _Worker, outcome: TaskOutcome) -> None:
        task = self._running.pop(w.task_id, None)
        w.task_id = None
        if task is not None and not task.future.done():
            if task.cancelled and outcome.success:
                pass  # finished before the cancel landed: a result is a result
            task.future.set_result(outcome)

    def _read_results(self) -> None:
        """Reads every worker's pipe; a pipe at EOF (or garbled) means its worker died."""
        while True:
            with self._lock:
                if self._closed:
                    return
                conns = {w.conn: (w, w.process) for w in self._workers if w.conn is not None}
            for conn in mp_connection.wait(list(conns), timeout=0.5):
                w, process = conns[conn]
                try:
                    message = conn.recv()
                except (EOFError, OSError, pickle.UnpicklingError, ValueError):
                    self._worker_died(w, process)
                    continue
                self._handle(w, *message)
            self._check_alive()

    def _handle(self, w: _Worker, index: int, task_id, kind: str, payload) -> None:
        callback = None
        with self._lock:
            if kind == "ready":
                w.ready = True
                self.setup_times.append(float(payload))
                self._dispatch_locked()
            elif kind == "setup_failed":
                self.setup_error = str(payload)
                _log.error("solver worker %d could not build its solver:\n%s", index, payload)
                self._fail_all_locked(
                    f"the solver could not be built: {payload.strip().splitlines()[-1]}")
            elif kind == "progress":
                task = self._running.get(task_id)
                callback = task.on_progress if task is not None else None
            elif w.task_id == task_id:
                if kind == "done":
                    outcome = TaskOutcome(result=payload)
                else:
                    outcome = TaskOutcome(reason=payload[0], message=payload[1])
                self._finish_locked(w, outcome)
                self._dispatch_locked()
        if callback is not None:
            try:
                callback(payload)
            except Exception:  # noqa: BLE001 - a listener must not stop the reader
                _log.exception("progress listener failed")

    def _fail_all_locked(self, message: str) -> None:
        for task in self._queue + list(self._running.values()):
            if not task.future.done():
                task.future.set_result(TaskOutcome(reason="solver_failure", message=message))
        self._queue.clear()
        self._running.clear()
        for w in self._workers:
            w.task_id = None

    def _check_alive(self) -> None:
        with self._lock:
            dead = [(w, w.process) for w in self._workers
                    if w.process is not None and not w.process.is_alive()]
        for w, process in dead:
            self._worker_died(w, process)

    def _worker_died(self, w: _Worker, process) -> None:
        """Fail the dead worker's task with the reason, start a new process (once per
        dead ``process``)."""
        with self._lock:
            if self._closed or self.setup_error or w.process is not process:
                return
            w.process.join(timeout=2.0)  # a broken pipe may come just before the exit
            if w.process.is_alive():  # garbled pipe, live process: it cannot report again
                w.process.kill()
                w.process.join(timeout=2.0)
            code = w.process.exitcode
            how = (f"killed by signal {-code}" if code is not None and code < 0
                   else f"exit code {code}")
            w.failed_starts = 0 if w.ready else w.failed_starts + 1
            if w.failed_starts >= MAX_FAILED_STARTS:  # dies before it is ready: give up
                self.setup_error = (f"the solver process died {w.failed_starts} times before "
                                    f"it was ready (last: {how})")
                _log.error("solver worker %d: %s; not restarting it", w.index, self.setup_error)
                self._fail_all_locked(self.setup_error)
                return
            _log.error("solver worker %d died (%s); restarting it", w.index, how)
            if w.task_id is not None:
                self._finish_locked(w, TaskOutcome(
                    reason="solver_failure",
                    message=f"the solver process died ({how}) during the solve; a new "
                            "solver process is started, ask again to retry"))
            w.conn.close()
            w.start(self._ctx)
