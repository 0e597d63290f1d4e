"""The gait server's logic, without ROS: validate, cache, de-duplicate, warm-start, solve,
record, answer.

:class:`GaitService` is what the node's ``~/get_gait`` and ``~/compute_gait`` call
(from any number of threads at once). :meth:`GaitService.request` returns at once with
a future of the answer; the slow steps run on the service's I/O threads and in the
solver processes, never in the caller's thread. A request goes:

1. :func:`~bipgait_ros.service.requests.check_speed` against the current speed range;
   the speed is then rounded to the cache's 1 mm/s and solved at exactly that speed.
2. The memory cache, then the disk cache (one JSON per key, validated on load: parse,
   model hash, options, and the 1 kHz verification must pass; a bad file is logged,
   removed and recomputed).
3. Otherwise a solve in a worker process (:class:`~bipgait_ros.service.workers.SolverPool`),
   warm-started from the nearest cached speed. Requests for a key already being solved
   join that solve (one solve per key); each waiter may cancel on its own, and the solve
   stops when no waiter is left. At most ``max_queued_solves`` distinct new speeds are
   solving or queued; one more is refused at once (reason ``busy``).
4. A verified optimum is stored (memory, then disk, atomically) and recorded as a
   rosbag2 bag whose name the server chooses (an existing one is read whole first and
   recorded again if damaged); a failure is answered with the solver's reason and is
   neither cached nor recorded.
5. The answer carries the period as the JointTrajectory serves it: resampled at
   ``trajectory_rate_hz`` (:func:`~bipgait_ros.export.ros_convention.trajectory_period`,
   built once per gait and rate); the bag's ``trajectory`` topic holds the same one.

Unwritable cache or bag directories (or a full disk) are reported in the answer's
message and the log; the gait is still served (from memory). Temporary files left by a
writer that was killed are removed at start-up.
"""
from __future__ import annotations

import logging
import math
import os
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from bipgait_ros.service import cache as cachemod
from bipgait_ros.service.answer import GaitAnswer, refusal
from bipgait_ros.service.requests import InvalidRequest, check_speed, fmt_speed
from bipgait_ros.service.settings import ServiceSettings, load_robot_for
from bipgait_ros.service.workers import SolverPool, TaskOutcome, TaskProgress

FIGURE_FIELDS = {
    # gait.json name -> answer / ROS field name
    "speed": "speed", "step_length": "step_length", "step_time": "step_time",
    "t_ds": "t_ds", "t_ss": "t_ss", "ds_share": "ds_share", "J": "j", "J_ds": "j_ds",
    "J_ss": "j_ss", "J_normalized": "j_normalized", "energy_per_step": "energy_per_step",
    "mean_power": "mean_power", "energy_per_meter": "energy_per_meter",
    "peak_normal_force_ratio": "peak_normal_force_ratio",
}


IO_THREADS = 4
"""Threads for disk loads, warm-start look-ups and cache/bag writes (GIL-bound work)."""


@dataclass
class CacheEntry:
    """A verified gait in memory: solution, cycle, ROS period, figures, where it is kept."""

    key: cachemod.CacheKey
    solution: object
    cycle: object
    period: object
    figures: dict
    peak_torque: dict
    cache_path: str = ""
    bag_path: str = ""
    bag_error: str = ""
    bag_signature: tuple | None = None  # (size, mtime) of the bag's files when checked
    warm_from: float | None = None
    trajectory: tuple | None = None  # (rate_hz, the period resampled for the JointTrajectory)


class GaitRequest:
    """One client's request in progress (:meth:`GaitService.request`).

    ``future``: a ``concurrent.futures.Future`` of its :class:`GaitAnswer` (done at once
    for refusals and gaits in memory); :meth:`cancel` withdraws it (the solve stops when
    its last request is withdrawn); ``on_progress`` receives the solver's progress.
    """

    def __init__(self, service: "GaitService", speed, on_progress=None):
        self.service = service
        self.speed = speed
        self.on_progress = on_progress
        self.future: Future = Future()
        self.flight: _Flight | None = None

    def answer(self, answer: GaitAnswer) -> None:
        if not self.future.done():
            self.future.set_result(answer)

    def cancel(self) -> None:
        self.service._withdraw(self)


@dataclass
class _Flight:
    """One load or solve of a key in progress and the requests waiting for it.

    ``solving`` False: the key is read from the disk cache (a bad file turns it into a
    solve); True: it counts against ``max_queued_solves``."""

    key: cachemod.CacheKey
    solving: bool
    started: float

    @property
    def speed(self) -> float:
        return self.key.speed

    warm_from: float | None = None
    task_id: int = 0
    withdrawn: bool = False
    waiters: list = field(default_factory=list)
    last_progress: TaskProgress | None = None


def _signature(bag: Path) -> tuple | None:
    """(name, size, mtime) of the files of a bag directory; None if there is none. A
    bag changed (cut short, rewritten) after it was checked has another signature."""
    try:
        return tuple(sorted((e.name, e.stat().st_size, e.stat().st_mtime_ns)
                            for e in os.scandir(bag) if e.is_file()))
    except OSError:
        return None


def bag_name(key: cachemod.CacheKey, rate_hz: float, n_periods: int,
             trajectory_rate_hz: float) -> str:
    """The server's name for the recording of a gait: never derived from client text.

    Everything that changes the bag's content is in the name (the stream rate, the
    trajectory's point rate ``t<rate>hz``, the number of periods), so a bag recorded
    with other settings is never reused for an answer it does not match."""
    name = (f"gait_v{key.mm_per_s:04d}mmps_{key.short}_{float(rate_hz):g}hz"
            f"_t{float(trajectory_rate_hz):g}hz")
    return name if n_periods == 1 else f"{name}_x{int(n_periods)}"


class GaitService:
    """Serves verified optimal gaits by speed; thread-safe; see the module docstring.

    ``pool``: the solver (default: a :class:`SolverPool` of ``settings.solver_workers``
    processes). ``log(level, message)`` receives the service's log lines (``logging`` levels);
    default: the ``bipgait_ros.service`` logger.
    """

    def __init__(self, settings: ServiceSettings, *, log: Callable[[int, str], None] | None = None,
                 pool=None):
        self.settings = settings.check()
        self._logger = logging.getLogger("bipgait_ros.service")
        self._log = log or (lambda level, msg: self._logger.log(level, msg))
        self.robot = load_robot_for(self.settings)
        self.robot_file = self.settings.resolved_robot_file()
        self.options = self.settings.gait_options()
        self.model_sha256 = self.robot.source_sha256
        self._digest = cachemod.make_key(1.0, self.model_sha256, self.options).digest
        self._lock = threading.RLock()
        self._nlp_lock = threading.Lock()
        self._bag_lock = threading.Lock()
        self._nlp = None
        self._memory: dict[int, CacheEntry] = {}
        self._flights: dict[int, _Flight] = {}
        self.cache_dir = self.settings.resolved_cache_dir()
        self.bag_dir = self.settings.resolved_bag_dir()
        self.cache_dir_error = self._ensure_dir(self.cache_dir, "cache")
        self.bag_dir_error = self._ensure_dir(self.bag_dir, "bag")
        self._remove_abandoned()
        if self.settings.seed_dir and not self.cache_dir_error:
            from bipgait_ros.studies.seed import seed_cache

            seed_cache(self.settings.seed_dir, self.robot, self.options, self.cache_dir, self._log)
        self._disk: dict[int, Path] = cachemod.scan(self.cache_dir, self._digest)
        self.stats = {"solves": 0, "cache_hits": 0, "disk_loads": 0, "corrupt_entries": 0,
                      "joined": 0, "failures": 0}
        # ``pool``: anything with SolverPool's submit/cancel/close (tests pass a fake).
        self._pool = pool if pool is not None else SolverPool(
            self.robot_file, self.options, self.settings.solver_workers)
        # Disk loads, warm-start look-ups, cache and bag writes run here, never in the
        # caller's thread: a request returns at once with a future (see request()).
        self._io = ThreadPoolExecutor(max_workers=IO_THREADS, thread_name_prefix="bipgait-io")
        self._prewarm_thread: threading.Thread | None = None
        self._closed = False

    # ----------------------------------------------------------------- lifecycle
    def start_prewarm(self) -> None:
        """Solve ``settings.prewarm_speeds`` in the background, nearest-first warm starts."""
        speeds = list(self.settings.prewarm_speeds)
        if not speeds:
            return

        def run():
            for v in speeds:
                if self._closed:
                    return
                answer = self.get_gait(v)
                self._log(logging.INFO if answer.success else logging.WARNING,
                          f"pre-warm {fmt_speed(v)} m/s: {answer.message}")

        self._prewarm_thread = threading.Thread(target=run, name="bipgait-prewarm", daemon=True)
        self._prewarm_thread.start()

    def update_settings(self, settings: ServiceSettings) -> None:
        """Take new run-time settings (speed range, stream rate, ...); the read-only ones
        (:data:`ServiceSettings.READ_ONLY`) must not change."""
        settings.check()
        for name in ServiceSettings.READ_ONLY:
            if getattr(settings, name) != getattr(self.settings, name):
                raise ValueError(f"{name} is fixed at start-up; restart the node to change it")
        self.settings = settings

    def wait_ready(self, timeout: float | None = None) -> bool:
        return self._pool is not None and self._pool.wait_ready(timeout)

    def close(self) -> None:
        self._closed = True
        if self._pool is not None:
            self._pool.close()
        self._io.shutdown(wait=True, cancel_futures=True)
        with self._lock:
            flights, self._flights = list(self._flights.values()), {}
        for flight in flights:
            for req in flight.waiters:
                req.answer(refusal("the service is shutting down", flight.key.speed,
                                   reason="cancelled"))

    @property
    def nlp(self):
        """The GaitNLP of these options in this process (for verifying cache files)."""
        with self._nlp_lock:
            if self._nlp is None:
                from bipgait_ros.gait.nlp import GaitNLP

                self._nlp = GaitNLP(self.robot, self.options)
            return self._nlp

    # ----------------------------------------------------------------- requests
    def key_for(self, speed: float) -> cachemod.CacheKey:
        return cachemod.make_key(speed, self.model_sha256, self.options)

    def get_gait(self, speed, recompute: bool = False,
                 on_progress: Callable[[TaskProgress], None] | None = None,
                 cancel: threading.Event | None = None) -> GaitAnswer:
        """The answer to one request (blocks until solved, failed or cancelled)."""
        req = self.request(speed, recompute, on_progress)
        while True:
            try:
                return req.future.result(timeout=0.05)
            except FutureTimeout:
                if cancel is not None and cancel.is_set():
                    req.cancel()

    def request(self, speed, recompute: bool = False,
                on_progress: Callable[[TaskProgress], None] | None = None) -> GaitRequest:
        """Start answering one request; returns at once (:class:`GaitRequest`).

        Refusals and gaits in memory whose bag is recorded are answered before it
        returns; a request for a key being loaded or solved joins that work; a disk
        entry is loaded, a new speed solved, in the background. A new speed beyond
        ``max_queued_solves`` distinct ones already solving or queued is refused
        (reason ``busy``); cached gaits are always served.
        """
        settings = self.settings
        req = GaitRequest(self, speed, on_progress)
        try:
            v = check_speed(speed, settings.min_speed, settings.max_speed)
        except InvalidRequest as exc:
            req.answer(refusal(str(exc), speed, reason="out_of_range"))
            return req
        key = self.key_for(v)
        with self._lock:
            if self._closed:
                req.answer(refusal("the service is shutting down", v, reason="cancelled"))
                return req
            entry = None if recompute else self._memory.get(key.mm_per_s)
            if entry is None:
                flight = self._flights.get(key.mm_per_s)
                if flight is not None:
                    self.stats["joined"] += 1
                    flight.waiters.append(req)
                    req.flight = flight
                    return req
                solving = recompute or key.mm_per_s not in self._disk
                if solving and self._pool is None:
                    req.answer(refusal("this service has no solver workers", v,
                                       reason="solver_failure"))
                    return req
                queued = sum(f.solving for f in self._flights.values())
                if solving and queued >= settings.max_queued_solves:
                    req.answer(self._busy(key, queued, settings))
                    return req
                flight = _Flight(key, solving, time.monotonic(), waiters=[req])
                req.flight = flight
                self._flights[key.mm_per_s] = flight
            else:
                self.stats["cache_hits"] += 1
        if entry is not None:
            if self._bag_ready(entry, settings):
                req.answer(self._answer(entry, settings, from_cache=True))
            else:
                self._background(self._record_and_answer, req, entry, settings)
            return req
        self._background(self._solve if flight.solving else self._load, flight)
        return req

    def _busy(self, key, queued: int, settings: ServiceSettings) -> GaitAnswer:
        cached = self.cached_speeds()
        have = (f"{len(cached)} solved gaits ({fmt_speed(cached[0])} to {fmt_speed(cached[-1])} "
                "m/s) are served at once" if cached else "no gait is solved yet")
        return refusal(
            f"busy: {queued} new speeds are being solved or wait for a solver "
            f"(max_queued_solves = {settings.max_queued_solves}), so "
            f"{fmt_speed(key.speed)} m/s is not queued; ask again when one finishes ({have})",
            key.speed, reason="busy")

    def _background(self, fn, *args) -> None:
        """Run ``fn(*args)`` on the I/O threads (inline once they are shut down)."""
        try:
            self._io.submit(self._guarded, fn, *args)
        except RuntimeError:  # shut down: finish here so no request waits forever
            self._guarded(fn, *args)

    def _guarded(self, fn, *args) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - every waiter must get an answer
            self._logger.exception("serving a request failed")
            target = args[0]  # a _Flight or a GaitRequest
            answer = refusal(f"internal error while serving the gait: {exc}",
                             getattr(target, "speed", math.nan), reason="solver_failure")
            if isinstance(target, _Flight):
                self._land(target, answer)
            else:
                target.answer(answer)

    def _record_and_answer(self, req: GaitRequest, entry: CacheEntry, settings) -> None:
        self._ensure_bag(entry, settings)
        req.answer(self._answer(entry, settings, from_cache=True))

    def _withdraw(self, req: GaitRequest) -> None:
        """A client gave up: answer it 'cancelled'; the last one stops the solve."""
        flight = req.flight
        stop = False
        with self._lock:
            if flight is not None and req in flight.waiters:
                flight.waiters.remove(req)
                if not flight.waiters and flight.solving:
                    flight.withdrawn = stop = True
                    if self._flights.get(flight.key.mm_per_s) is flight:
                        del self._flights[flight.key.mm_per_s]  # a new request starts afresh
        req.answer(refusal(f"cancelled: the request for {fmt_speed(req.speed)} m/s was "
                           "cancelled before the gait was solved", req.speed, reason="cancelled"))
        if stop and flight.task_id:
            self._pool.cancel(flight.task_id)
            self._log(logging.INFO, f"solve of {flight.key} cancelled by its last client")

    def cached_speeds(self) -> list[float]:
        with self._lock:
            return sorted({mm / 1000.0 for mm in list(self._memory) + list(self._disk)})

    def entry(self, speed: float) -> CacheEntry | None:
        """The in-memory entry of a speed, if any (no disk load, no solve)."""
        with self._lock:
            return self._memory.get(self.key_for(speed).mm_per_s)

    # ----------------------------------------------------------------- cache
    def _bag_ready(self, entry: CacheEntry, settings: ServiceSettings) -> bool:
        """Whether the entry's bag for these settings is recorded and unchanged since it
        was checked (or cannot be recorded): a stat, no read."""
        if self.bag_dir_error:
            return True
        name = bag_name(entry.key, settings.stream_rate_hz, settings.bag_periods,
                        settings.trajectory_rate_hz)
        return entry.bag_path == str(self.bag_dir / name) and entry.bag_signature == _signature(
            self.bag_dir / name)

    def _load(self, flight: _Flight) -> None:
        """I/O thread: a disk entry into memory, then answer; a bad file is solved."""
        key = flight.key
        with self._lock:
            path = self._disk.get(key.mm_per_s)
        entry = self._load_disk(key, path) if path is not None else None
        if entry is None:
            with self._lock:
                flight.solving = True
            self._solve(flight)
            return
        settings = self.settings
        self._ensure_bag(entry, settings)
        with self._lock:
            self.stats["cache_hits"] += 1
        self._land(flight, self._answer(entry, settings, from_cache=True))

    def _land(self, flight: _Flight, answer: GaitAnswer) -> None:
        """Give every request of ``flight`` its answer; the key is free again."""
        with self._lock:
            if self._flights.get(flight.key.mm_per_s) is flight:
                del self._flights[flight.key.mm_per_s]
            waiters, flight.waiters = list(flight.waiters), []
        for req in waiters:
            req.answer(answer)

    def _load_disk(self, key: cachemod.CacheKey, path: Path) -> CacheEntry | None:
        try:
            solution, cycle = cachemod.load_entry(path, key, self.nlp, self.options)
        except cachemod.CacheError as exc:
            with self._lock:
                self.stats["corrupt_entries"] += 1
                self._disk.pop(key.mm_per_s, None)
            self._log(logging.WARNING, f"cache entry {path.name} not served, will recompute: {exc}")
            try:
                path.unlink()
            except OSError as err:
                self._log(logging.WARNING, f"cannot remove the bad cache file {path}: {err}")
            return None
        entry = self._make_entry(key, solution, cycle, cache_path=str(path))
        with self._lock:
            self.stats["disk_loads"] += 1
            self._memory.setdefault(key.mm_per_s, entry)
            return self._memory[key.mm_per_s]

    def _nearest(self, key: cachemod.CacheKey, exclude_self: bool) -> CacheEntry | None:
        """The cached entry nearest in speed (memory first, else loaded from disk)."""
        while True:
            with self._lock:
                candidates = set(self._memory) | set(self._disk)
                if exclude_self:
                    candidates.discard(key.mm_per_s)
                if not candidates:
                    return None
                mm = min(candidates, key=lambda m: (abs(m - key.mm_per_s), m))
                entry = self._memory.get(mm)
                path = self._disk.get(mm)
            if entry is not None:
                return entry
            entry = self._load_disk(replace(key, mm_per_s=mm), path)
            if entry is not None:
                return entry

    def _make_entry(self, key, solution, cycle, cache_path="", warm_from=None) -> CacheEntry:
        import numpy as np

        from bipgait_ros.export.ros_convention import ros_period_from_cycle

        period = ros_period_from_cycle(cycle)
        figures = {FIGURE_FIELDS[k]: float(cycle.figures[k]) for k in FIGURE_FIELDS}
        # families have different units (N, m, rad): the response carries the worst as a
        # fraction of its family's tolerance; gait.json has each in its own unit
        figures["max_violation"] = float(cycle.verification["worst_fraction"])
        figures["solve_time_s"] = float(solution.report.solve_time_s)
        peak = dict(zip(period.joint_names, np.abs(period.effort).max(axis=0).tolist()))
        return CacheEntry(key, solution, cycle, period, figures, peak, cache_path=cache_path,
                          warm_from=warm_from)

    # ----------------------------------------------------------------- solving
    def _solve(self, flight: _Flight) -> None:
        """I/O thread: warm start from the nearest cached speed, hand the solve to a
        worker; its outcome comes back through :meth:`_finish`."""
        key = flight.key
        warm = self._nearest(key, exclude_self=True)
        with self._lock:
            if flight.withdrawn:
                return
            flight.warm_from = warm.key.speed if warm else None
            flight.task_id, future = self._pool.submit(
                key.speed, warm.solution if warm else None,
                on_progress=lambda p, f=flight: self._progress(f, p))
        # the worker's chain picks the start (the seed table first), so say what it was given
        self._log(logging.INFO, f"solving {key} "
                  + (f"(cached neighbour for its warm starts: {fmt_speed(warm.key.speed)} m/s)" if warm
                     else "(no cached neighbour: from the seed table, else the cold guess)"))
        future.add_done_callback(
            lambda fut, f=flight: self._background(self._finish, f, fut.result()))

    def _progress(self, flight: _Flight, p: TaskProgress) -> None:
        flight.last_progress = p
        with self._lock:
            listeners = [r.on_progress for r in flight.waiters if r.on_progress is not None]
        for listener in listeners:
            try:
                listener(p)
            except Exception:  # noqa: BLE001
                self._logger.exception("progress listener failed")

    def _finish(self, flight: _Flight, outcome: TaskOutcome) -> None:
        """I/O thread, once per solve: store, record, answer the waiters."""
        key = flight.key
        if outcome.success:
            answer = self._store_solved(flight, outcome.result)
        else:
            with self._lock:
                self.stats["failures"] += 1
            label = outcome.reason.replace("_", " ")
            self._log(logging.WARNING if outcome.reason != "cancelled" else logging.INFO,
                      f"no gait at {key}: {outcome.reason}: {outcome.message}")
            answer = refusal(f"{label}: {outcome.message}", key.speed, reason=outcome.reason)
        self._land(flight, answer)

    def _store_solved(self, flight: _Flight, result) -> GaitAnswer:
        key = flight.key
        start = result.solution.initial_guess
        if not start.startswith("warm start from"):  # the table's entry or the cold guess won
            flight.warm_from = None
        entry = self._make_entry(key, result.solution, result.cycle, warm_from=flight.warm_from)
        notes = []
        if not self.cache_dir_error:
            try:
                entry.cache_path = str(cachemod.write_entry(self.cache_dir, key, result.solution,
                                                            result.cycle))
            except OSError as exc:
                notes.append(f"not cached on disk ({exc})")
                self._log(logging.ERROR, f"cannot write the cache file of {key}: {exc}")
        else:
            notes.append(f"not cached on disk ({self.cache_dir_error})")
        with self._lock:
            self.stats["solves"] += 1
            self._memory[key.mm_per_s] = entry
            if entry.cache_path:
                self._disk[key.mm_per_s] = Path(entry.cache_path)
        settings = self.settings
        self._ensure_bag(entry, settings)
        rep = result.solution.report
        failed = len(result.solution.notes.get("attempts", [])) - 1
        how = (f"warm-started from {fmt_speed(flight.warm_from)} m/s" if flight.warm_from is not None
               else f"warm-started from the {start.split(' after ')[0]}" if start.startswith("seed table")
               else "cold start") + (f", after {failed} warm starts that did not converge" if failed > 0 else "")
        msg = (f"solved {fmt_speed(key.speed)} m/s ({how}): {rep.name.upper()} {rep.status}, "
               f"{rep.iterations} iterations, {rep.solve_time_s:.2f} s; verified on the 1 kHz grid")
        self._log(logging.INFO, f"{msg}; cache {entry.cache_path or '-'}; bag {entry.bag_path or '-'}")
        return self._answer(entry, settings, from_cache=False, message=msg, extra_notes=notes)

    # ----------------------------------------------------------------- trajectory
    def trajectory_of(self, entry: CacheEntry, rate_hz: float):
        """The entry's period resampled for the JointTrajectory at ``rate_hz``
        (:func:`~bipgait_ros.export.ros_convention.trajectory_period`), built once per
        rate: answers at one rate share one object (the node builds its message once)."""
        from bipgait_ros.export.ros_convention import trajectory_period

        rate_hz = float(rate_hz)
        held = entry.trajectory
        if held is not None and held[0] == rate_hz:
            return held[1]
        trajectory = trajectory_period(entry.period, rate_hz)
        entry.trajectory = (rate_hz, trajectory)
        return trajectory

    # ----------------------------------------------------------------- recording
    def _ensure_bag(self, entry: CacheEntry, settings: ServiceSettings) -> None:
        """Record the entry's bag with these settings (stream rate, trajectory rate,
        periods), or reuse the existing one of that name."""
        from bipgait_ros.export.bag import write_gait_bag

        rate = float(settings.stream_rate_hz)
        traj_rate = float(settings.trajectory_rate_hz)
        periods = int(settings.bag_periods)
        if self.bag_dir_error:
            entry.bag_path = ""
            return
        name = bag_name(entry.key, rate, periods, traj_rate)
        path = self.bag_dir / name
        if entry.bag_path == str(path) and entry.bag_signature == _signature(path):
            return
        with self._bag_lock:  # one writer per bag name
            if path.exists() and not self._bag_whole(path):
                self._discard_bag(path)
            if not path.exists():
                try:
                    write_gait_bag(entry.period, self.bag_dir, name, rate_hz=rate, n_periods=periods,
                                   trajectory=self.trajectory_of(entry, traj_rate),
                                   custom_data={"bipgait.cache_key": entry.key.digest,
                                                "bipgait.model_sha256": self.model_sha256,
                                                "bipgait.trajectory_rate_hz": repr(traj_rate)})
                except FileExistsError:
                    pass
                except OSError as exc:
                    self._log(logging.ERROR, f"cannot record the bag {path}: {exc}")
                    entry.bag_path, entry.bag_signature = "", None
                    entry.bag_error = str(exc)
                    return
            entry.bag_path, entry.bag_signature, entry.bag_error = str(path), _signature(path), ""

    def _bag_whole(self, path: Path) -> bool:
        """Read the whole existing bag before reusing it (once per process and file)."""
        from bipgait_ros.export.bag import BagError, check_bag

        try:
            check_bag(path)
            return True
        except (BagError, OSError) as exc:
            self._log(logging.WARNING, f"bag not served, will record it again: {exc}")
            return False

    def _discard_bag(self, path: Path) -> None:
        """Move a damaged bag aside (``<name>.damaged-<time>``) for inspection or
        ``bipgait bag recover``; its name is then free for a new recording."""
        aside = path.with_name(f"{path.name}.damaged-{time.strftime('%Y%m%dT%H%M%S')}")
        try:
            os.rename(path, aside)
            self._log(logging.WARNING, f"moved the damaged bag to {aside}")
        except OSError as exc:
            self._log(logging.ERROR, f"cannot move the damaged bag {path} aside: {exc}")

    # ----------------------------------------------------------------- answers
    def _answer(self, entry: CacheEntry, settings: ServiceSettings, *, from_cache: bool,
                message: str = "", extra_notes=()) -> GaitAnswer:
        notes = list(extra_notes)
        if not entry.bag_path:
            why = self.bag_dir_error or entry.bag_error or "not written"
            notes.append(f"not recorded ({why})")
        if from_cache:
            message = (f"served from the cache: {fmt_speed(entry.key.speed)} m/s, solved earlier "
                       f"in {entry.solution.report.solve_time_s:.2f} s")
        if entry.bag_path:
            notes.append(f"bag {entry.bag_path}")
        return GaitAnswer(
            success=True,
            message="; ".join([message] + notes),
            speed=entry.key.speed,
            from_cache=from_cache,
            warm_started=entry.warm_from is not None and not from_cache,
            bag_path=entry.bag_path,
            figures=dict(entry.figures),
            peak_torque=dict(entry.peak_torque),
            cycle=entry.cycle,
            period=entry.period,
            trajectory=self.trajectory_of(entry, settings.trajectory_rate_hz),
            key=entry.key,
        )

    def _remove_abandoned(self) -> None:
        """Start-up: remove the temporary files of writers that were killed (half cache
        files, half bags), so they never pile up; live writers' files are locked."""
        from bipgait_ros.export.bag import remove_abandoned_bags

        removed = []
        if not self.cache_dir_error:
            removed += cachemod.remove_abandoned_temp_files(self.cache_dir)
        if not self.bag_dir_error:
            removed += remove_abandoned_bags(self.bag_dir)
        for path in removed:
            self._log(logging.WARNING, f"removed {path}, left half-written by a writer that died")

    def _ensure_dir(self, path: Path, what: str) -> str:
        """'' if ``path`` is a writable directory (created if needed), else why not."""
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            msg = f"the {what} directory {path} cannot be created: {exc.strerror or exc}"
            self._log(logging.ERROR, msg + "; serving from memory only")
            return msg
        if not os.access(path, os.W_OK | os.X_OK):
            msg = f"the {what} directory {path} is not writable"
            self._log(logging.ERROR, msg + "; serving from memory only")
            return msg
        return ""


__all__ = ["GaitService", "CacheEntry", "bag_name", "FIGURE_FIELDS"]
