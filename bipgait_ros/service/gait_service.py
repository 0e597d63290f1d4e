"""The gait server's logic, without ROS: validate, cache, de-duplicate, warm-start, solve,
record, answer.

:class:`GaitService` is what the node's ``~/get_gait`` and ``~/compute_gait`` call
(from any number of threads at once). A request goes:

1. :func:`~bipgait_ros.service.requests.check_speed` against the current speed range;
   the speed is then rounded to the cache's 1 mm/s and solved at exactly that speed.
2. The memory cache, then the disk cache (one JSON per key, validated on load: parse,
   model hash, options, and the 1 kHz verification must pass; a bad file is logged,
   removed and recomputed).
3. Otherwise a solve in a worker process (:class:`~bipgait_ros.service.workers.SolverPool`),
   warm-started from the nearest cached speed. Requests for a key already being solved
   join that solve (one solve per key); each waiter may cancel on its own, and the solve
   stops when no waiter is left.
4. A verified optimum is stored (memory, then disk, atomically) and recorded as a
   rosbag2 bag whose name the server chooses; a failure is answered with the solver's
   reason and is neither cached nor recorded.
5. The answer carries the period as the JointTrajectory serves it: resampled at
   ``trajectory_rate_hz`` (:func:`~bipgait_ros.export.ros_convention.trajectory_period`,
   built once per gait and rate); the bag's ``trajectory`` topic holds the same one.

Unwritable cache or bag directories are reported in the answer's message and the log;
the gait is still served (from memory).
"""
from __future__ import annotations

import logging
import os
import threading
import time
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
    warm_from: float | None = None
    trajectory: tuple | None = None  # (rate_hz, the period resampled for the JointTrajectory)


@dataclass
class _Flight:
    """One solve in progress and the requests waiting for it."""

    key: cachemod.CacheKey
    warm_from: float | None
    started: float
    task_id: int = 0
    waiters: int = 0
    listeners: list = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)
    answer: GaitAnswer | None = None
    last_progress: TaskProgress | None = None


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
        if self.settings.seed_dir and not self.cache_dir_error:
            from bipgait_ros.studies.seed import seed_cache

            seed_cache(self.settings.seed_dir, self.robot, self.options, self.cache_dir, self._log)
        self._disk: dict[int, Path] = cachemod.scan(self.cache_dir, self._digest)
        self.stats = {"solves": 0, "cache_hits": 0, "disk_loads": 0, "corrupt_entries": 0,
                      "joined": 0, "failures": 0}
        # ``pool``: anything with SolverPool's submit/cancel/close (tests pass a fake).
        self._pool = pool if pool is not None else SolverPool(
            self.robot_file, self.options, self.settings.solver_workers)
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
        settings = self.settings
        try:
            v = check_speed(speed, settings.min_speed, settings.max_speed)
        except InvalidRequest as exc:
            return refusal(str(exc), speed, reason="out_of_range")
        key = self.key_for(v)
        if not recompute:
            entry = self._cached(key)
            if entry is not None:
                with self._lock:
                    self.stats["cache_hits"] += 1
                self._ensure_bag(entry, settings)
                return self._answer(entry, settings, from_cache=True)
        return self._solve(key, recompute, on_progress, cancel)

    def cached_speeds(self) -> list[float]:
        with self._lock:
            return sorted({mm / 1000.0 for mm in list(self._memory) + list(self._disk)})

    def entry(self, speed: float) -> CacheEntry | None:
        """The in-memory entry of a speed, if any (no disk load, no solve)."""
        with self._lock:
            return self._memory.get(self.key_for(speed).mm_per_s)

    # ----------------------------------------------------------------- cache
    def _cached(self, key: cachemod.CacheKey) -> CacheEntry | None:
        with self._lock:
            entry = self._memory.get(key.mm_per_s)
            if entry is not None:
                return entry
            path = self._disk.get(key.mm_per_s)
        if path is None:
            return None
        return self._load_disk(key, path)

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
    def _solve(self, key, recompute, on_progress, cancel) -> GaitAnswer:
        if self._pool is None:
            return refusal("this service has no solver workers", key.speed, reason="solver_failure")
        with self._lock:
            flight = self._flights.get(key.mm_per_s)
            if flight is None:
                warm = self._nearest(key, exclude_self=True)
                flight = _Flight(key, warm.key.speed if warm else None, time.monotonic())
                self._flights[key.mm_per_s] = flight
                flight.task_id, future = self._pool.submit(
                    key.speed, warm.solution if warm else None,
                    on_progress=lambda p, f=flight: self._progress(f, p))
                future.add_done_callback(lambda fut, f=flight: self._finish(f, fut.result()))
                self._log(logging.INFO, f"solving {key} "
                          + (f"warm from {fmt_speed(warm.key.speed)} m/s" if warm else "cold"))
            else:
                self.stats["joined"] += 1
            flight.waiters += 1
            if on_progress is not None:
                flight.listeners.append(on_progress)
        while not flight.done.wait(0.05):
            if cancel is not None and cancel.is_set():
                with self._lock:
                    flight.waiters -= 1
                    if on_progress in flight.listeners:
                        flight.listeners.remove(on_progress)
                    last = flight.waiters == 0 and not flight.done.is_set()
                if last:
                    self._pool.cancel(flight.task_id)
                    self._log(logging.INFO, f"solve of {key} cancelled by its last client")
                return refusal(f"cancelled: the request for {fmt_speed(key.speed)} m/s was "
                               "cancelled before the gait was solved", key.speed, reason="cancelled")
        with self._lock:
            flight.waiters -= 1
        return flight.answer

    def _progress(self, flight: _Flight, p: TaskProgress) -> None:
        flight.last_progress = p
        with self._lock:
            listeners = list(flight.listeners)
        for listener in listeners:
            try:
                listener(p)
            except Exception:  # noqa: BLE001
                self._logger.exception("progress listener failed")

    def _finish(self, flight: _Flight, outcome: TaskOutcome) -> None:
        """Runs once per solve (pool's result thread): store, record, answer the waiters."""
        key = flight.key
        try:
            if outcome.success:
                answer = self._store_solved(flight, outcome.result)
            else:
                with self._lock:
                    self.stats["failures"] += 1
                label = outcome.reason.replace("_", " ")
                self._log(logging.WARNING if outcome.reason != "cancelled" else logging.INFO,
                          f"no gait at {key}: {outcome.reason}: {outcome.message}")
                answer = refusal(f"{label}: {outcome.message}", key.speed, reason=outcome.reason)
        except Exception as exc:  # noqa: BLE001 - the waiters must get an answer
            self._logger.exception("storing the solved gait failed")
            answer = refusal(f"internal error while storing the gait: {exc}", key.speed,
                             reason="solver_failure")
        flight.answer = answer
        with self._lock:
            self._flights.pop(key.mm_per_s, None)
        flight.done.set()

    def _store_solved(self, flight: _Flight, result) -> GaitAnswer:
        key = flight.key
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
        how = f"warm-started from {fmt_speed(flight.warm_from)} m/s" if flight.warm_from is not None \
            else "cold start"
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
        if entry.bag_path == str(path) and os.path.isdir(entry.bag_path):
            return
        with self._bag_lock:  # one writer per bag name
            if not (path / "metadata.yaml").is_file():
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
                    entry.bag_path = ""
                    entry.bag_error = str(exc)
                    return
            entry.bag_path = str(path)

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
