"""Helpers of the fault suite (test/faults): in-process clients, bounded waits."""
from __future__ import annotations

import threading
import time
from pathlib import Path

SEED_SPEEDS = (0.4, 0.5, 0.45)
SOLVE_TIMEOUT = 300.0
_LIVE: list["Clients"] = []
"""The Clients of this process, whose state a wait that timed out reports."""


class Clients:
    """An rclpy node of clients spun by a MultiThreadedExecutor in a thread of its own,
    so any number of calls can be in flight at once (the node's QoS on both ends)."""

    def __init__(self, name: str):
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.node import Node

        self.node = Node(name)
        self.executor = MultiThreadedExecutor(num_threads=4)
        self.executor.add_node(self.node)
        self._running = True
        self.errors: list[str] = []
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        _LIVE.append(self)

    def _spin(self):
        # An exception out of spin_once (a callback's, or an entity destroyed while the
        # executor waits on it) would end this thread, and with it every later answer.
        while self._running:
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as exc:  # noqa: BLE001 - recorded, reported by wait_all
                self.errors.append(repr(exc))

    def state(self) -> str:
        """The spinning thread's state, for failure messages."""
        return (f"client executor thread {'alive' if self._thread.is_alive() else 'DEAD'}, "
                f"{len(self.errors)} exceptions in it" + (f" (last: {self.errors[-1]})" if self.errors else ""))

    def client(self, srv_type, name: str, timeout: float = 30.0):
        from bipgait_ros.ros.client import SERVICE_QOS

        client = self.node.create_client(srv_type, name, qos_profile=SERVICE_QOS)
        assert client.wait_for_service(timeout_sec=timeout), f"{name} did not appear"
        return client

    def call(self, srv_type, name: str, request, timeout: float = 30.0):
        """One call, waited for; fails the test on timeout."""
        client = self.client(srv_type, name)
        try:
            return wait_all([client.call_async(request)], timeout)[0]
        finally:
            self.node.destroy_client(client)

    def get_gait(self, service: str, speed: float, timeout: float = SOLVE_TIMEOUT, **kw):
        from bipgait_interfaces.srv import GetGait

        return self.call(GetGait, service, GetGait.Request(speed=float(speed), **kw), timeout)

    def collect(self, msg_type, topic: str, seconds: float, match_timeout: float = 30.0):
        """[(arrival time, message)] received on ``topic`` over ``seconds``, counted from
        when the subscription is matched with a publisher (discovery of a new reader
        took seconds on a loaded machine with 100 other endpoints in the process)."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        got = []
        sub = self.node.create_subscription(
            msg_type, topic, lambda m: got.append((time.monotonic(), m)),
            QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        try:
            deadline = time.monotonic() + match_timeout
            while sub.get_publisher_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
            got.clear()
            time.sleep(seconds)
        finally:
            self.node.destroy_subscription(sub)
        return list(got)

    def close(self):
        _LIVE.remove(self)
        self._running = False
        self._thread.join(timeout=5)
        self.executor.shutdown(timeout_sec=2)
        self.node.destroy_node()


def wait_done(futures, timeout: float) -> bool:
    """Whether rclpy futures completed by another thread are all done within ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not all(f.done() for f in futures):
        time.sleep(0.02)
    return all(f.done() for f in futures)


def wait_all(futures, timeout: float):
    """The results of rclpy futures completed by another thread; fail on timeout with
    how many are missing."""
    wait_done(futures, timeout)
    missing = sum(not f.done() for f in futures)
    assert missing == 0, (f"{missing} of {len(futures)} requests not answered within {timeout:g} s; "
                          + "; ".join(c.state() for c in _LIVE))
    return [f.result() for f in futures]


def wait_for_service(proc, clients, service: str, timeout: float = 60.0) -> None:
    from bipgait_interfaces.srv import GetGait

    client = clients.node.create_client(GetGait, service)
    try:
        deadline = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=0.5):
            assert proc.popen.poll() is None, f"node exited:\n{proc.output()}"
            assert time.monotonic() < deadline, f"{service} did not appear:\n{proc.output()}"
    finally:
        clients.node.destroy_client(client)


def wait_for_log(proc, text: str, timeout: float = 60.0, count: int = 1) -> None:
    deadline = time.monotonic() + timeout
    while proc.output().count(text) < count:
        assert proc.popen.poll() is None, f"node exited before {text!r}:\n{proc.output()}"
        assert time.monotonic() < deadline, f"no {text!r} within {timeout:g} s:\n{proc.output()}"
        time.sleep(0.05)


def publisher_gids(clients, topic: str) -> set:
    """The DDS endpoint ids of the publishers of ``topic`` the clients' node knows of
    (a SIGKILLed node's stay until its discovery lease runs out)."""
    return {bytes(i.endpoint_gid) for i in clients.node.get_publishers_info_by_topic(topic)}


def wait_for_new_node(proc, clients, name: str, known: set, timeout: float = 60.0) -> None:
    """Wait until node ``name`` of ``proc`` is up AND discovered: a service found by
    name could still be a killed predecessor's ghost, and a request sent to it alone
    is lost; so wait for a ~/joint_states publisher not in ``known``."""
    wait_for_log(proc, f"serving /{name}/get_gait", timeout)
    deadline = time.monotonic() + timeout
    while not publisher_gids(clients, f"/{name}/joint_states") - known:
        assert proc.popen.poll() is None, f"node exited:\n{proc.output()}"
        assert time.monotonic() < deadline, f"/{name} not discovered:\n{proc.output()}"
        time.sleep(0.05)
    time.sleep(0.5)  # its other endpoints (the service's) are announced with it


def root_conftest(config):
    """test/conftest.py as loaded by pytest (``import conftest`` would be ambiguous)."""
    return config.pluginmanager.get_plugin(str(Path(__file__).resolve().parents[1] / "conftest.py"))


def assert_one_stream_at(clients, name: str, rate_hz: float, seconds: float = 3.0):
    """~/joint_states of node ``name`` is one stream at ``rate_hz``: its stamps strictly
    increase (a second, interleaved stream breaks that) on a grid of 1 / rate, mostly one
    period apart (a sample more than 0.1 s late is skipped and leaves a gap). The stamps
    are the publication deadlines (a sample is published at most 0.1 s after its own), so
    they give the node's rate; the arrival times in this process do not: a test process
    busy with 100 client endpoints took 38 messages a second from a 200 Hz stream whose
    stamps were consecutive. Returns the stamps, ns."""
    import numpy as np
    import pytest
    from sensor_msgs.msg import JointState

    got = clients.collect(JointState, f"/{name}/joint_states", seconds)
    assert len(got) > 20, f"nothing streamed on /{name}/joint_states"
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in got],
                      dtype=np.int64)
    assert np.all(np.diff(stamps) > 0), "stamps went back: more than one stream"
    ticks = np.diff(stamps) * 1e-9 * rate_hz  # in stream periods: 1, or k after k-1 skipped
    assert np.all(np.abs(ticks - np.round(ticks)) < 0.01), "stamps off the 1 / rate grid"
    assert np.median(ticks) == pytest.approx(1.0, abs=0.01), f"stamps {np.median(ticks):.2f} periods apart"
    return stamps
