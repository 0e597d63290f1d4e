"""Session-wide test set-up: keep every ROS process of the test run on this machine.

At import time, before anything imports rclpy, this confines DDS for the pytest
process and everything it starts:

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and no ``ROS_LOCALHOST_ONLY`` (deprecated
  in Jazzy, and it would override the new variable), no static peers, no discovery
  server, no Fast DDS profile files from the caller's environment;
* a ``ROS_DOMAIN_ID`` of this session's own, reserved for the whole session with
  ament_cmake_ros's ``domain_coordinator`` (or, without it, a free one picked from the
  pid in 1..100 the same way), so concurrent test sessions do not cross-talk;
* ``ROS_LOG_DIR`` in a temporary folder, out of the home folder.

Fixtures: ``ros_env`` (the environment to hand a child process: the full environment,
as STACK.md asks), ``bipgait_node`` (a ``.venv/bin/bipgait_node`` process for the
session), ``ros_node`` (an rclpy node in the pytest process) and ``call_get_gait``;
``solved``, the session's `bipgait solve` runs (the gait tests' and, for its verified
0.4 m/s gait, the service tests'); the walk planner's fixtures.
Tests that need no ROS never touch rclpy: it is imported inside the fixtures only.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = REPO / ".venv"
NODE_EXE = VENV / "bin" / "bipgait_node"
CLI_EXE = VENV / "bin" / "bipgait"
FASTDDS_EXE = VENV / "bin" / "fastdds"
NODE_PARAMS = REPO / "config" / "bipgait_node.yaml"
GET_GAIT = "/bipgait/get_gait"
PAPER = "paper"
"""The key of ``solved``'s third run: 0.4 m/s cold with --formulation paper."""

# --- DDS confinement, at import time ------------------------------------------------
_DOMAIN_PORT_BASE = 32768  # domain_coordinator's scheme: hold port BASE + domain id


def _reserve_domain():
    """Return (domain id, handle keeping it reserved for this session)."""
    try:
        from domain_coordinator import domain_id
    except ImportError:
        domain_id = None
    if domain_id is not None:
        cm = domain_id()
        return cm.__enter__(), cm
    # Fallback: the same port-lock scheme, starting from the pid, on loopback only.
    start = os.getpid() % 100
    for k in range(100):
        candidate = (start + k) % 100 + 1
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(("127.0.0.1", _DOMAIN_PORT_BASE + candidate))
        except OSError:
            s.close()
            continue
        return candidate, s
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..100 for this test session")


for _var in ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER",
             "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
             "RMW_FASTRTPS_USE_QOS_FROM_XML"):
    os.environ.pop(_var, None)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
DOMAIN_ID, _domain_handle = _reserve_domain()
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
ROS_LOG_DIR = Path(tempfile.mkdtemp(prefix=f"bipgait-test-d{DOMAIN_ID}-"))
os.environ["ROS_LOG_DIR"] = str(ROS_LOG_DIR / "ros_log")
# ament_index lookups (get_package_share_directory) find the venv's packages.
if VENV.is_dir():
    _prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if str(VENV) not in _prefixes:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([str(VENV), *_prefixes])


def pytest_report_header(config):
    return (f"ROS: ROS_DOMAIN_ID={DOMAIN_ID} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST "
            f"ROS_LOG_DIR={os.environ['ROS_LOG_DIR']}")


def pytest_unconfigure(config):
    if hasattr(_domain_handle, "__exit__"):
        _domain_handle.__exit__(None, None, None)
    else:
        _domain_handle.close()


def pytest_sessionfinish(session, exitstatus):
    if exitstatus == 0:
        shutil.rmtree(ROS_LOG_DIR, ignore_errors=True)
    else:
        print(f"\nROS logs and node output of this session kept in {ROS_LOG_DIR}")


# --- fixtures -----------------------------------------------------------------------
@pytest.fixture(scope="session")
def ros_env() -> dict[str, str]:
    """The environment for a child process: the whole confined environment.

    Passing it whole keeps the wheels' bootstrap guard together with the
    LD_LIBRARY_PATH it set (STACK.md); never build a child's env from scratch.
    """
    return dict(os.environ)


@pytest.fixture(scope="session")
def test_tmp_dir() -> Path:
    """A folder for this session's files (ROS logs, node output, cache, bags)."""
    return ROS_LOG_DIR


class NodeProcess:
    """A ``bipgait_node`` child process and how it ended."""

    def __init__(self, popen: subprocess.Popen, log_path: Path, name: str):
        self.popen = popen
        self.log_path = log_path
        self.name = name
        self.killed = False

    @property
    def pid(self) -> int:
        return self.popen.pid

    def output(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def stop(self, first_signal=signal.SIGINT, timeout: float = 10.0) -> int:
        """Stop it: ``first_signal``, then SIGTERM, then SIGKILL, each after ``timeout``.

        Cleans Fast DDS shared memory if it had to go past the first signal.
        """
        if self.popen.poll() is None:
            ladder = [first_signal] + [s for s in (signal.SIGTERM, signal.SIGKILL)
                                       if s != first_signal]
            for sig in ladder:
                self.popen.send_signal(sig)
                try:
                    self.popen.wait(timeout=None if sig == signal.SIGKILL else timeout)
                    break
                except subprocess.TimeoutExpired:
                    self.killed = True  # had to go further than the first signal
        if self.killed:
            subprocess.run([str(FASTDDS_EXE), "shm", "clean"], env=dict(os.environ),
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           timeout=30, check=False)
        return self.popen.returncode


def start_node(env: dict[str, str], log_dir: Path, name: str = "bipgait",
               extra_args: list[str] | None = None, walk_worker: bool = False) -> NodeProcess:
    """Start ``.venv/bin/bipgait_node`` with the packaged params file in its own process;
    without ``walk_worker`` its walk worker is not started with it (walk_worker_at_start
    false: a process and a few seconds of CPU that only the walking tests use)."""
    if not NODE_EXE.exists():
        pytest.fail(f"{NODE_EXE} not found: run scripts/setup.sh first")
    log_path = log_dir / f"node-{name}-{int(time.time() * 1000)}.log"
    cmd = [str(NODE_EXE), "--ros-args", "--params-file", str(NODE_PARAMS),
           "-p", f"cache_dir:={log_dir / 'cache'}", "-p", f"bag_dir:={log_dir / 'bags'}"]
    if name != "bipgait":
        cmd += ["-r", f"__node:={name}"]
    cmd += ["-p", f"walk_worker_at_start:={str(walk_worker).lower()}", *(extra_args or [])]
    with open(log_path, "wb") as log:
        popen = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                 stderr=subprocess.STDOUT, cwd=str(log_dir))
    return NodeProcess(popen, log_path, name)


@pytest.fixture(scope="session")
def ros_node():
    """An rclpy node in the pytest process (rclpy initialised for the session)."""
    import rclpy
    from rclpy.node import Node

    rclpy.init()
    node = Node("bipgait_test_client")
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def call_service(node, srv_type, name: str, request, timeout: float = 20.0):
    """Call a service from ``node`` and return the response; fail the test on timeout."""
    import rclpy

    client = node.create_client(srv_type, name)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            pytest.fail(f"service {name} did not appear within {timeout} s")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        if not future.done():
            client.remove_pending_request(future)
            pytest.fail(f"service {name} did not answer within {timeout} s")
        return future.result()
    finally:
        node.destroy_client(client)


@pytest.fixture(scope="session")
def bipgait_node(ros_env, test_tmp_dir, ros_node):
    """A ``bipgait`` node process for the whole session, serving /bipgait/get_gait.

    Torn down with SIGINT, then SIGTERM and SIGKILL on time-outs (then
    ``fastdds shm clean``).
    """
    from bipgait_interfaces.srv import GetGait

    proc = start_node(ros_env, test_tmp_dir)
    try:
        client = ros_node.create_client(GetGait, GET_GAIT)
        deadline = time.monotonic() + 30.0
        while not client.wait_for_service(timeout_sec=0.5):
            if proc.popen.poll() is not None:
                pytest.fail(f"bipgait_node exited with {proc.popen.returncode}:\n"
                            f"{proc.output()}")
            if time.monotonic() > deadline:
                pytest.fail(f"{GET_GAIT} did not appear within 30 s:\n{proc.output()}")
        ros_node.destroy_client(client)
        yield proc
    finally:
        proc.stop(signal.SIGINT)


@pytest.fixture
def call_get_gait(bipgait_node, ros_node):
    """``call_get_gait(speed, recompute=False)`` -> GetGait.Response from the session's node."""
    from bipgait_interfaces.srv import GetGait

    def call(speed: float, recompute: bool = False, timeout: float = 20.0):
        return call_service(ros_node, GetGait, GET_GAIT,
                            GetGait.Request(speed=float(speed), recompute=recompute), timeout)

    return call


@pytest.fixture(scope="session")
def venv_bin() -> Path:
    """``.venv/bin`` of the repo (console scripts ``bipgait_node``, ``bipgait``, ...)."""
    if not VENV.is_dir():
        pytest.fail(f"{VENV} not found: run scripts/setup.sh first")
    return VENV / "bin"


@pytest.fixture
def node_factory(ros_env, test_tmp_dir):
    """``node_factory(name, extra_args)`` starts more node processes; all stopped after."""
    started: list[NodeProcess] = []

    def start(name: str = "bipgait", extra_args: list[str] | None = None) -> NodeProcess:
        proc = start_node(ros_env, test_tmp_dir, name, extra_args)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop(signal.SIGINT)


@pytest.fixture(scope="session")
def robot():
    """The packaged robot (config/bip.yaml), loaded once for the physics and gait tests."""
    from bipgait_ros.model.robot import load_robot

    return load_robot()


@pytest.fixture(scope="session")
def solved(tmp_path_factory):
    """{run: (exit code, stdout, stderr, output dir)} of `bipgait solve` at 0.4 m/s cold
    (--no-seeds, from guess.py) with the defaults and with the paper's formulation (key
    PAPER), and at 1.3 m/s from the packaged seed table, all in parallel in their own
    processes. 1.3 m/s is not solved cold here: with the gait-quality defaults that solve
    took over 10 minutes of CPU on an idle core (2026-12-17), and two cold runs end in
    different local optima (RESULTS.md); 0.4 m/s cold takes 1-2 minutes. Session-wide
    (not in test/gait/conftest.py) so that test/service reuses its 0.4 m/s gait instead
    of solving the same cold start again."""
    root = tmp_path_factory.mktemp("solve")
    runs = {0.4: ("--speed", "0.4", "--no-seeds"), 1.3: ("--speed", "1.3"),
            PAPER: ("--speed", "0.4", "--formulation", "paper", "--no-seeds")}
    procs = {v: subprocess.Popen([sys.executable, "-m", "bipgait_ros.cli", "solve", *args,
                                  "--out", str(root / f"v{v}")],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for v, args in runs.items()}
    out = {}
    for v, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=1500)
        out[v] = (proc.returncode, stdout, stderr, root / f"v{v}")
    return out


@pytest.fixture(scope="session")
def walk_planner():
    """A WalkPlanner on the default options (the node's) with the packaged steps, holding
    the 0.4 and 0.5 m/s cycles from the packaged seed table (0-1 iterations each, after
    the cycle solver's set-up). ``planner.messages``: what it logged."""
    from bipgait_ros.gait.steps import StepSolvers
    from bipgait_ros.gait.walk import WalkPlanner
    from bipgait_ros.model.robot import load_robot

    messages: list[str] = []
    planner = WalkPlanner(StepSolvers(load_robot()), log=messages.append)
    planner.messages = messages
    for v in (0.4, 0.5):
        planner.cycle(v)
    return planner


@pytest.fixture(scope="session")
def packaged_step(walk_planner):
    """``packaged_step(kind, from, to)``: that step of the walk planner, which must be one
    of the packaged steps (read and re-verified, not solved): the start into 0.4 m/s, the
    transitions between neighbouring atlas speeds, the stop from 0.4 m/s. A node on the
    defaults serves the same steps for the same (seed-table) cycles."""
    get = {"start": lambda a, b: walk_planner.start(b), "stop": lambda a, b: walk_planner.stop(a),
           "transition": walk_planner.transition}

    def step(kind: str, a: float, b: float):
        out = get[kind](a, b)
        label = f"{kind} {a:.3f} -> {b:.3f} m/s"
        assert f"{label}: stored step" in walk_planner.messages, (label, walk_planner.messages)
        return out

    return step


@pytest.fixture(scope="session")
def walk_steps(walk_planner, packaged_step):
    """(cycle 0.4, cycle 0.5 as GaitResults, the packaged transition 0.4 -> 0.5 m/s Step)."""
    return walk_planner.cycle(0.4), walk_planner.cycle(0.5), packaged_step("transition", 0.4, 0.5)
