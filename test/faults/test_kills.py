"""SIGKILL of the node in the middle of a solve, of a bag write and of a cache write,
then a restart on the same directories; SIGKILL of a solver worker; a full disk for
bags. Whatever was half-done is never served, and nothing half-written is left."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from faultlib import wait_all, wait_for_log

HERE = Path(__file__).resolve().parent


def children(pid: int) -> list[int]:
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as f:
            out += [int(c) for c in f.read().split()]
    return out


def solver_workers(pid: int) -> list[int]:
    """The node's solver processes (multiprocessing 'spawn' children, not its resource
    tracker)."""
    out = []
    for c in children(pid):
        try:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd and b"resource_tracker" not in cmd:
            out.append(c)
    return out


def gone(pid: int, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split()[2]
        except OSError:
            return True
        if state == "Z":  # a zombie waits for its (dead) parent's reaper: it has exited
            return True
        time.sleep(0.05)
    return False


def leftovers(*dirs: Path) -> list[str]:
    """Hidden temporary files or directories (half-written cache files or bags)."""
    return sorted(p.name for d in dirs for p in d.iterdir() if p.name.startswith("."))


def sigkill(proc) -> None:
    proc.popen.send_signal(signal.SIGKILL)
    proc.popen.wait(timeout=10)
    proc.killed = True  # (the conftest then cleans Fast DDS shared memory)


def ask(clients, name, speed):
    """GetGait sent, not waited for: its rclpy future."""
    from bipgait_interfaces.srv import GetGait

    client = clients.client(GetGait, f"/{name}/get_gait")
    return client.call_async(GetGait.Request(speed=float(speed)))


def test_sigkill_mid_solve_then_restart(fault_node, fault_dirs, clients):
    cache, bags = fault_dirs
    proc = fault_node("bipgait_kill_solve")
    pending = ask(clients, "bipgait_kill_solve", 0.58)
    wait_for_log(proc, "solving 0.580 m/s")
    workers = solver_workers(proc.pid)
    assert workers, "no solver process found"
    sigkill(proc)
    assert all(gone(w) for w in workers), "a solver process outlived the killed node"
    assert not pending.done()
    assert not list(cache.glob("gait_v0580mmps_*.json"))
    again = fault_node("bipgait_kill_solve")
    r = clients.get_gait("/bipgait_kill_solve/get_gait", 0.58)
    assert r.success and not r.from_cache, r.message
    assert leftovers(cache, bags) == []
    assert again.popen.poll() is None


def test_sigkill_mid_bag_write_then_restart(fault_node, fault_dirs, clients):
    """A 100-period bag at 1 kHz takes seconds to write: the node is killed while its
    half-written bag (a hidden .partial directory) grows."""
    from bipgait_ros.export.bag import check_bag

    cache, bags = fault_dirs
    proc = fault_node("bipgait_kill_bag", "bag_periods:=100", "stream_rate_hz:=1000.0")
    pending = ask(clients, "bipgait_kill_bag", 0.4)
    deadline = time.monotonic() + 60
    while not any(p.name.endswith(".partial") and any(p.glob("*.mcap")) for p in bags.iterdir()):
        assert time.monotonic() < deadline, proc.output()
        time.sleep(0.01)
    sigkill(proc)
    assert not pending.done()
    assert [p.name.endswith(".partial") for p in bags.iterdir()] == [True]  # half, hidden
    again = fault_node("bipgait_kill_bag", "bag_periods:=1")
    assert leftovers(cache, bags) == []  # removed at start-up
    assert "left half-written by a writer that died" in again.output()
    r = clients.get_gait("/bipgait_kill_bag/get_gait", 0.4)
    assert r.success and r.from_cache and r.bag_path, r.message
    assert check_bag(r.bag_path) > 0  # whole
    assert [p.name for p in bags.iterdir()] == [Path(r.bag_path).name]


def test_sigkill_mid_cache_write_then_restart(fault_dirs, fault_node, clients, ros_env,
                                              test_tmp_dir, request):
    """The node stalls in the fsync of a cache file's temporary copy (test/faults/
    stall_node.py) and is killed there; the restart removes the copy and solves again."""
    from faultlib import publisher_gids, root_conftest, wait_for_new_node

    cache, bags = fault_dirs
    log_path = test_tmp_dir / f"stall-node-{time.time_ns()}.log"
    env = dict(ros_env, BIPGAIT_STALL_PATTERN=".gait_v0590mmps_*.json.*.tmp")
    name = "bipgait_kill_cache"
    known = publisher_gids(clients, f"/{name}/joint_states")
    with open(log_path, "wb") as log:
        popen = subprocess.Popen(
            [sys.executable, str(HERE / "stall_node.py"), "--ros-args", "-r", f"__node:={name}",
             "-p", f"cache_dir:={cache}", "-p", f"bag_dir:={bags}"],
            env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    proc = root_conftest(request.config).NodeProcess(popen, log_path, name)
    try:
        wait_for_new_node(proc, clients, name, known)
        pending = ask(clients, name, 0.59)
        wait_for_log(proc, "STALL ", timeout=300)
        temp = [p for p in cache.iterdir() if p.name.startswith(".gait_v0590mmps_")]
        assert len(temp) == 1 and temp[0].stat().st_size > 0  # written, not yet renamed
        sigkill(proc)
    finally:
        proc.stop()
    assert not pending.done()
    assert not list(cache.glob("gait_v0590mmps_*.json"))
    again = fault_node(name)
    assert leftovers(cache, bags) == []
    r = clients.get_gait(f"/{name}/get_gait", 0.59)
    assert r.success and not r.from_cache, r.message
    assert len(list(cache.glob("gait_v0590mmps_*.json"))) == 1
    assert again.popen.poll() is None


def test_sigkill_of_a_solver_worker(fault_node, clients, tmp_path):
    """Killed while IPOPT iterates (1.8 m/s: outside the seed table, a cold solve of
    minutes; the ComputeGait feedback reports its iterations; "solving" alone is sent when
    the task is queued, possibly before the worker is ready): the goal fails with the
    reason, a new solver process takes the next request."""
    from rclpy.action import ActionClient

    from bipgait_interfaces.action import ComputeGait

    empty = tmp_path / "empty_cache"
    proc = fault_node("bipgait_kill_worker", cache=empty)
    action = ActionClient(clients.node, ComputeGait, "/bipgait_kill_worker/compute_gait")
    try:
        assert action.wait_for_server(timeout_sec=30)
        iterations = []
        (handle,) = wait_all([action.send_goal_async(
            ComputeGait.Goal(speed=1.8), feedback_callback=lambda f: iterations.append(
                f.feedback.iteration) if f.feedback.stage == "solving" else None)], 30.0)
        deadline = time.monotonic() + 300
        while not any(i >= 1 for i in iterations):
            assert time.monotonic() < deadline, iterations
            time.sleep(0.02)
        (worker,) = solver_workers(proc.pid)
        os.kill(worker, signal.SIGKILL)
        (res,) = wait_all([handle.get_result_async()], 60.0)
    finally:
        action.destroy()
    r = res.result
    assert not r.success
    assert "solver failure" in r.message and "killed by signal 9" in r.message, r.message
    wait_for_log(proc, "restarting it")
    again = clients.get_gait("/bipgait_kill_worker/get_gait", 0.57)
    assert again.success and not again.from_cache, again.message  # a new worker solved it
    (new_worker,) = solver_workers(proc.pid)
    assert new_worker != worker
    assert proc.popen.poll() is None


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 96 kB tmpfs (a full disk for bags); needs root (CI runs as root)."""
    mnt = tmp_path / "small_disk"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs: {done.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_full_disk_for_bags(fault_node, fault_dirs, clients, small_tmpfs):
    from sensor_msgs.msg import JointState

    bags = small_tmpfs / "bags"
    bags.mkdir()
    proc = fault_node("bipgait_full_disk", bags=bags)
    r = clients.get_gait("/bipgait_full_disk/get_gait", 0.4)
    assert r.success and r.from_cache, r.message
    assert r.bag_path == "" and "not recorded" in r.message and "No space left" in r.message
    assert list(bags.iterdir()) == []  # nothing half-written
    assert "cannot record the bag" in proc.output()
    assert len(r.trajectory.points) > 100
    got = clients.collect(JointState, "/bipgait_full_disk/joint_states", 2.0)
    assert len(got) > 200  # still streamed
    assert clients.get_gait("/bipgait_full_disk/get_gait", 0.5).success
    assert proc.popen.poll() is None
