"""Design studies on Dask: every robot variant x every speed, resumable, one task per variant.

A study (:func:`plan_study`) is the product of ``--vary`` fields (:mod:`.variants`) and a
list of speeds. Each variant is one Dask task (:func:`solve_variant`) that runs the atlas
chain of :func:`bipgait_ros.gait.atlas.sweep` on one worker: a cold solve at the middle
speed, outward warm starts, a cold retry where a warm start fails and a multi-start
(:func:`bipgait_ros.gait.multistart.multistart_in_process`) where that fails too.

Why one task per variant and not per (variant, speed): the chain is sequential (each
speed starts from its neighbour's optimum) and the solver's set-up is per variant (the
NLP is built for that robot and its derivative blocks compiled, 3-50 s, more than a warm
solve's 0.3-1 s); per-speed tasks would either rebuild the solver wherever Dask places
them or need worker affinity. Parallelism comes from the variants (a study has tens);
what a killed task loses is bounded by writing every speed's result as soon as it is
settled (:mod:`.store`), so a rerun of the task resumes the chain from the disk.

Failures: a task that raises or whose worker dies is submitted once more (it resumes
from what the first attempt wrote); if that fails too, every speed it left unsettled is
recorded with ``failure_reason`` "task_failed" and the exception, never dropped. On a
LocalCluster the scheduler is told not to rerun a task whose worker died
(``allowed-failures`` 0), so "retried once" means once; an external scheduler applies its
own ``distributed.scheduler.allowed-failures`` before this retry.

Workers must see ``--out`` at the same path (one machine, or a shared filesystem), and
have bipgait_ros installed: they write the gait directories themselves.
"""
from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from bipgait_ros.export.files import atomic_write_text, gait_summary, write_gait_directory, write_gait_json
from bipgait_ros.gait.atlas import AtlasEntry, parse_range
from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.studies import store
from bipgait_ros.studies.variants import StudyError, Variant, Vary, make_variants

EVENT_TOPIC = "bipgait-sweep"
REJECTED_FILE = "rejected_gait.json"  # as `bipgait solve`: figures of a solve that failed verification
_SOLVE_LOCK = threading.Lock()
"""One solve per worker process: IPOPT's linear solver (MUMPS) keeps global state, so a
worker started with several threads must not run two variants at once."""


@dataclass(frozen=True)
class Study:
    """A validated design study: where it goes, its variants, speeds and solver options."""

    out: Path
    robot_text: str
    base_robot_sha256: str
    varies: tuple[Vary, ...]
    variants: tuple[Variant, ...]
    speeds: tuple[float, ...]
    start_speed: float
    options: GaitOptions
    retry_failed: bool = False
    gait_plots: bool = True
    multistart: bool = True

    def definition(self) -> dict:
        """sweep.json: what the sweep is (resuming checks the base robot and options)."""
        return {"base_robot_sha256": self.base_robot_sha256, "options": self.options.as_dict(),
                "vary": [v.spec for v in self.varies], "speeds": list(self.speeds),
                "start_speed": self.start_speed,
                "variants": {v.name: {"robot_sha256": v.robot_sha256, "params": dict(v.params)}
                             for v in self.variants}}


def plan_study(robot_file: str | Path, vary: list[str], speeds: str, out: str | Path,
               options: GaitOptions = GaitOptions(), start_speed: float | None = None,
               **flags) -> Study:
    """Validate everything a sweep needs before anything is written; :class:`StudyError`
    says what is wrong and what is valid."""
    try:
        text = Path(robot_file).read_text()
    except OSError as exc:
        raise StudyError(f"cannot read the robot file: {exc}") from None
    from bipgait_ros.model.robot import RobotConfigError, robot_from_bytes

    try:
        base = robot_from_bytes(text.encode(), robot_file)
    except RobotConfigError as exc:
        raise StudyError(f"the robot file is not valid: {exc}") from None
    if not vary:
        raise StudyError("give at least one --vary PATH=START:STOP:STEP (e.g. links.trunk.mass=56:86:10)")
    varies, variants = make_variants(text, vary)
    try:
        speed_list = sorted(set(parse_range(speeds, "--speeds")))
    except ValueError as exc:
        raise StudyError(str(exc)) from None
    if not speed_list or min(speed_list) <= 0:
        raise StudyError(f"--speeds {speeds!r}: speeds must be positive (m/s)")
    if len({store.gait_dir_name(v) for v in speed_list}) != len(speed_list):
        raise StudyError(f"--speeds {speeds!r}: speeds must differ by at least 1 mm/s")
    if start_speed is None:
        start_speed = speed_list[len(speed_list) // 2]
    return Study(Path(out), text, base.source_sha256, tuple(varies), tuple(variants),
                 tuple(speed_list), float(start_speed), options, **flags)


@dataclass(frozen=True)
class VariantTask:
    """What one Dask task needs: plain data, pickled to the worker."""

    out: str
    variant: Variant
    speeds: tuple[float, ...]
    start_speed: float
    options: GaitOptions
    retry_failed: bool
    gait_plots: bool
    multistart: bool
    attempt: int


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"  # called outside a Dask worker


def _event(msg: dict) -> None:
    try:
        from distributed import get_worker

        get_worker().log_event(EVENT_TOPIC, msg)
    except (ImportError, ValueError):
        pass


def _row(task: VariantTask, speed: float) -> dict:
    v = task.variant
    return {"variant": v.name, "robot_sha256": v.robot_sha256, "params": dict(v.params), "speed": speed,
            "verified": False, "failure_reason": "", "failure": "", "warm_from": None,
            "solve_time_s": None, "worker": _worker_address(), "attempt": task.attempt,
            "gait_dir": f"{store.VARIANTS_DIR}/{v.name}/{store.gait_dir_name(speed)}"}


def _persist(task: VariantTask, entry: AtlasEntry) -> dict:
    """Write one settled speed: the gait directory if verified, then row.json."""
    gdir = Path(task.out) / _row(task, entry.speed)["gait_dir"]
    row = _row(task, entry.speed)
    row.update(warm_from=entry.warm_from, solve_time_s=entry.wall_time_s)
    for debris in gdir.glob(".*.tmp"):  # of an atomic write whose process was killed
        debris.unlink(missing_ok=True)
    if entry.result is not None:
        (gdir / REJECTED_FILE).unlink(missing_ok=True)
        write_gait_directory(gdir, entry.result, task.variant.robot_sha256, plots=task.gait_plots)
        row.update(verified=True, gait=gait_summary(entry.result.cycle, entry.result.solution))
    else:
        for stale in ("gait.json", "solution.json"):  # of an attempt killed before its row.json
            (gdir / stale).unlink(missing_ok=True)
        row.update(failure_reason=entry.error.reason if entry.error else "solver_failure",
                   failure=entry.failure)
        if entry.error is not None and entry.error.cycle is not None:
            gdir.mkdir(parents=True, exist_ok=True)
            write_gait_json(gdir / REJECTED_FILE, entry.error.cycle, entry.error.solution)
            row["gait"] = gait_summary(entry.error.cycle, entry.error.solution)
    store.write_row(gdir, row)
    return row


def solve_variant(task: VariantTask) -> dict:
    """The Dask task: solve the variant's speeds that are not settled on disk yet.

    Returns {"variant", "solved", "verified", "skipped", "worker", "setup_time_s"}.
    """
    from bipgait_ros.gait.atlas import sweep
    from bipgait_ros.gait.multistart import guess_grid, multistart_in_process, spread
    from bipgait_ros.gait.seeds import find_seed_table
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import robot_from_bytes

    vdir = store.variant_dir(task.out, task.variant.name)
    robot_path = vdir / store.ROBOT_FILE
    try:
        robot = robot_from_bytes(robot_path.read_bytes(), robot_path)
    except FileNotFoundError:
        raise RuntimeError(f"worker {_worker_address()} cannot see {robot_path}: --out must be a "
                           "directory every worker sees at the same path (a shared filesystem)") from None
    if robot.source_sha256 != task.variant.robot_sha256:
        raise RuntimeError(f"{robot_path} is not the variant's robot file (hash differs)")
    done = store.settled(vdir, list(task.speeds), robot.source_sha256, task.options, task.retry_failed)
    summary = {"variant": task.variant.name, "solved": 0, "verified": 0, "skipped": len(done),
               "worker": _worker_address(), "setup_time_s": 0.0}
    if len(done) == len(task.speeds):
        return summary

    def fallback(speed):
        result, starts = multistart_in_process(solver, speed, guess_grid())
        if result is None:
            return None, f"multi-start: no verified optimum from {len(starts)} cold guesses"
        result.solution.notes["multistart"] = {"spread": spread(starts), "starts": starts}
        return result, ""

    def on_entry(entry: AtlasEntry) -> None:
        row = _persist(task, entry)
        summary["solved"] += 1
        summary["verified"] += bool(row["verified"])
        _event({"variant": task.variant.name, "speed": entry.speed, "verified": row["verified"],
                "failure": row["failure"], "solve_time_s": entry.wall_time_s,
                "settled": summary["skipped"] + summary["solved"], "total": len(task.speeds),
                "worker": row["worker"]})

    with _SOLVE_LOCK:
        solver = GaitSolver(robot, task.options)
        summary["setup_time_s"] = solver.setup_time_s
        # the variant's first speed from the packaged table (the base robot's optima) where
        # its options fit, not the cold guess (docs/SWEEP.md)
        seeds, _ = find_seed_table(robot.source_sha256, task.options, solver.nlp)
        sweep(solver, list(task.speeds), task.start_speed, log=lambda m: None, done=done,
              on_entry=on_entry, fallback=fallback if task.multistart else None, seeds=seeds)
    return summary


# --- the client side ------------------------------------------------------------------
def prepare(study: Study) -> list[Variant]:
    """Write sweep.json and each variant's robot.yaml; return the variants with speeds
    still to solve (raises :class:`store.SweepMismatch` for another sweep's --out)."""
    store.open_sweep(study.out, study.definition())
    todo = []
    for variant in study.variants:
        vdir = store.variant_dir(study.out, variant.name)
        vdir.mkdir(parents=True, exist_ok=True)
        robot_path = vdir / store.ROBOT_FILE
        if not robot_path.exists() or robot_path.read_text() != variant.robot_text:
            atomic_write_text(robot_path, variant.robot_text)
        done = store.settled(vdir, list(study.speeds), variant.robot_sha256, study.options, study.retry_failed)
        if len(done) < len(study.speeds):
            todo.append(variant)
    return todo


@dataclass
class SweepOutcome:
    rows: list[dict]
    submitted: int = 0
    solved: int = 0
    task_failures: list[str] = field(default_factory=list)
    wall_time_s: float = 0.0

    @property
    def verified(self) -> int:
        return sum(bool(r["verified"]) for r in self.rows)


class Progress:
    """Per-variant progress lines on a terminal; silent when ``stream`` is not a TTY."""

    def __init__(self, study: Study, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty()
        self.total = len(study.variants) * len(study.speeds)
        self.lock = threading.Lock()

    def say(self, text: str, always: bool = False) -> None:
        if self.enabled or always:
            with self.lock:
                print(text, file=self.stream, flush=True)

    def event(self, event) -> None:
        _, msg = event
        state = "verified" if msg["verified"] else f"FAILED ({msg['failure'][:120]})"
        self.say(f"  {msg['variant']}: {msg['speed']:.3f} m/s {state}, {msg['solve_time_s']:.1f} s "
                 f"[{msg['settled']}/{msg['total']} of this variant] on {msg['worker']}")


def _submit(client, study: Study, variant: Variant, attempt: int):
    task = VariantTask(str(study.out), variant, study.speeds, study.start_speed, study.options,
                       study.retry_failed, study.gait_plots, study.multistart, attempt)
    return client.submit(solve_variant, task, key=f"variant-{variant.name}-a{attempt}-{uuid.uuid4().hex[:8]}",
                         pure=False, retries=0)


def _record_task_failure(study: Study, variant: Variant, exc: BaseException) -> int:
    """Every speed the variant's task left unsettled: a row saying the task failed, and why."""
    vdir = store.variant_dir(study.out, variant.name)
    done = store.settled(vdir, list(study.speeds), variant.robot_sha256, study.options)
    n = 0
    for speed in study.speeds:
        if speed in done:
            continue
        task = VariantTask(str(study.out), variant, study.speeds, study.start_speed, study.options,
                           study.retry_failed, study.gait_plots, study.multistart, 2)
        row = _row(task, speed)
        row.update(failure_reason=store.TASK_FAILED, worker="",
                   failure=f"the variant's task failed twice, last: {type(exc).__name__}: {exc}")
        store.write_row(Path(study.out) / row["gait_dir"], row)
        n += 1
    return n


def run_study(study: Study, client, progress: Progress | None = None, heatmap_speed: float | None = None,
              on_task_done=None) -> SweepOutcome:
    """Run the study's missing speeds on ``client`` (a ``distributed.Client``; None will
    do when :func:`prepare` found nothing to solve) and write sweep.parquet and the plots;
    a KeyboardInterrupt leaves every settled speed on disk."""
    from distributed import as_completed

    started = time.perf_counter()
    progress = progress or Progress(study)
    todo = prepare(study)
    if todo and client is None:
        raise ValueError(f"{len(todo)} variants have speeds to solve: run_study needs a Dask client")
    outcome = SweepOutcome(rows=[])
    progress.say(f"sweep: {len(study.variants)} variants x {len(study.speeds)} speeds; "
                 f"{len(todo)} variants with speeds to solve, {len(study.variants) - len(todo)} complete",
                 always=True)
    if todo:
        client.subscribe_topic(EVENT_TOPIC, progress.event)
    try:
        # No more tasks in flight than the cluster has threads: a worker then holds only
        # the task it runs, and its death fails no variant queued behind it.
        waiting = [(variant, 1) for variant in todo]
        attempts = {}
        queue = as_completed()

        def fill():
            while waiting and len(attempts) < max(1, sum(client.nthreads().values())):
                variant, attempt = waiting.pop(0)
                future = _submit(client, study, variant, attempt)
                attempts[future] = (variant, attempt)
                queue.add(future)
                outcome.submitted += 1

        fill()
        for future in queue:
            variant, attempt = attempts.pop(future)
            try:
                summary = future.result()
            except Exception as exc:  # noqa: BLE001 - a task error or a lost worker (KilledWorker)
                if attempt == 1:
                    progress.say(f"  {variant.name}: task failed ({type(exc).__name__}: {exc}); retrying once",
                                 always=True)
                    waiting.insert(0, (variant, 2))
                else:
                    n = _record_task_failure(study, variant, exc)
                    outcome.task_failures.append(f"{variant.name}: {type(exc).__name__}: {exc}")
                    progress.say(f"  {variant.name}: task failed again; {n} speeds recorded as "
                                 f"{store.TASK_FAILED}", always=True)
                fill()
                continue
            fill()
            outcome.solved += summary["solved"]
            progress.say(f"variant {variant.name} done on {summary['worker']}: solved {summary['solved']} "
                         f"({summary['verified']} verified), {summary['skipped']} from earlier runs")
            store.write_table(study.out / store.TABLE_FILE, store.table_rows(study.out, study.variants,
                                                                              study.speeds))
            if on_task_done is not None:
                on_task_done(summary)
    finally:
        if todo:
            with contextlib.suppress(Exception):
                client.unsubscribe_topic(EVENT_TOPIC)
        outcome.rows = store.table_rows(study.out, study.variants, study.speeds)
        store.write_table(study.out / store.TABLE_FILE, outcome.rows)
        outcome.wall_time_s = time.perf_counter() - started
    from bipgait_ros.studies.plots import write_study_plots

    write_study_plots(outcome.rows, study, heatmap_speed)
    return outcome


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, dashboard_address: str = "127.0.0.1:8787"):
    """A ``distributed.Client``: of the scheduler at ``scheduler`` (an address such as
    tcp://host:8786), else of a LocalCluster of ``workers`` single-threaded processes on
    this machine's cores, listening on loopback only."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError) as exc:
            raise StudyError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        with client:
            yield client
        return
    n = workers or len(os.sched_getaffinity(0))
    # A task whose worker died goes back to the sweep (which retries it once), not to the
    # scheduler's own reruns.
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=dashboard_address, silence_logs=50) as cluster, \
                Client(cluster) as client:
            yield client


def dashboard_link(client) -> str | None:
    """The dashboard's address if the scheduler serves one (bokeh installed)."""
    try:
        if "dashboard" in client.scheduler_info().get("services", {}):
            return client.dashboard_link
    except Exception:  # noqa: BLE001 - an old scheduler without the field
        return None
    return None
