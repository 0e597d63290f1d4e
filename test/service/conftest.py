"""Fixtures of the ROS-free service tests: a known verified gait and a fake solver pool.

``solved_04`` is the verified 0.4 m/s gait on the default settings, kept in pytest's
cache folder; later sessions reuse it while it still loads (same model, same options)
and verifies. Without it (a fresh clone, as in CI) it is the cold 0.4 m/s solve of the
session's `bipgait solve` run (``solved``, test/conftest.py), re-verified here, rather
than the same cold solve a second time in this process.
"""
from __future__ import annotations

import tempfile
import threading
import time
from concurrent.futures import Future
from pathlib import Path

import pytest

@pytest.fixture(scope="session")
def solved_04(pytestconfig, request):
    """(GaitSolution, GaitCycle) at 0.4 m/s, verified, default ServiceSettings options."""
    from bipgait_ros.export.files import SolutionFileError, read_solution
    from bipgait_ros.gait.nlp import GaitNLP
    from bipgait_ros.gait.verify import sample_and_verify
    from bipgait_ros.service.settings import ServiceSettings, load_robot_for

    settings = ServiceSettings()
    robot = load_robot_for(settings)
    options = settings.gait_options()
    nlp = GaitNLP(robot, options)
    cache = getattr(pytestconfig, "cache", None)  # None under -p no:cacheprovider
    folder = Path(cache.mkdir("bipgait_service")) if cache else Path(tempfile.mkdtemp())
    stored = folder / "solution_v0400.json"

    def load(path):
        solution = read_solution(path, robot.source_sha256, options)
        if len(solution.z) != nlp.n_z:
            raise SolutionFileError("the NLP changed size")
        cycle = sample_and_verify(nlp, solution)
        if not cycle.verification["passed"]:
            raise SolutionFileError("no longer passes verification")
        return solution, cycle

    try:
        return load(stored)
    except SolutionFileError:
        from bipgait_ros.export.files import write_solution

        code, _, stderr, out = request.getfixturevalue("solved")[0.4]
        assert code == 0, stderr
        solution, cycle = load(out / "solution.json")
        write_solution(stored, solution, robot.source_sha256)
        return solution, cycle


class FakePool:
    """SolverPool's interface without processes: 0.4 m/s 'solves' to the known gait after
    ``delay`` s, other speeds fail as infeasible; records every submit; cancellable."""

    def __init__(self, solved, delay: float = 0.3):
        self.solved = solved
        self.delay = delay
        self.submits: list[tuple[float, object]] = []
        self.cancelled: list[int] = []
        self._events: dict[int, threading.Event] = {}
        self._n = 0
        self.lock = threading.Lock()

    def submit(self, speed, warm=None, on_progress=None):
        from bipgait_ros.gait.pipeline import GaitResult
        from bipgait_ros.service.workers import TaskOutcome, TaskProgress

        with self.lock:
            self._n += 1
            task_id = self._n
            self.submits.append((speed, warm))
            cancel = self._events[task_id] = threading.Event()
        future: Future = Future()

        def run():
            t0 = time.monotonic()
            while time.monotonic() - t0 < self.delay:
                if on_progress:
                    on_progress(TaskProgress("solving", 1, 1.0, 0.0, time.monotonic() - t0))
                if cancel.wait(0.02):
                    future.set_result(TaskOutcome(reason="cancelled", message="cancelled"))
                    return
            if abs(speed - 0.4) < 1e-9:
                solution, cycle = self.solved
                future.set_result(TaskOutcome(result=GaitResult(solution, cycle)))
            else:
                future.set_result(TaskOutcome(reason="infeasible",
                                              message=f"IPOPT: Infeasible_Problem_Detected at {speed}"))

        threading.Thread(target=run, daemon=True).start()
        return task_id, future

    def cancel(self, task_id):
        with self.lock:
            self.cancelled.append(task_id)
            self._events[task_id].set()

    def wait_ready(self, timeout=None):
        return True

    def close(self):
        pass


@pytest.fixture
def fake_pool(solved_04):
    return FakePool(solved_04)


@pytest.fixture
def make_service(tmp_path, fake_pool):
    """make_service(**settings) -> GaitService on tmp_path/cache, tmp_path/bags, fake pool."""
    from bipgait_ros.service.gait_service import GaitService
    from bipgait_ros.service.settings import ServiceSettings

    made = []

    def make(pool=None, **kw):
        kw.setdefault("cache_dir", str(tmp_path / "cache"))
        kw.setdefault("bag_dir", str(tmp_path / "bags"))
        svc = GaitService(ServiceSettings(**kw), pool=pool or fake_pool)
        made.append(svc)
        return svc

    yield make
    for svc in made:
        svc.close()
