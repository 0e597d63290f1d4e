"""Many clients at once against one node process: nothing lost, each speed solved
once, one stream at its rate afterwards, a clear refusal when saturated.

The 50 clients are 50 rclpy clients in this process (one node, a 4-thread executor):
50 client processes would not start in reasonable time on the 2-core CI machine, and
what is under test is the node's side (its DDS queue, executor and service)."""
from __future__ import annotations

import math
import time

from faultlib import SEED_SPEEDS, assert_one_stream_at, wait_all, wait_done, wait_for_log

VALID = "valid speeds are 0.1 to 2.0 m/s"
INVALID = [math.nan, math.inf, -math.inf, -0.5, 0.0, 1e308, -1e308, 5e-324, 2.5, 0.05]


def send(client, speeds):
    from bipgait_interfaces.srv import GetGait

    return [client.call_async(GetGait.Request(speed=float(v))) for v in speeds]


def handshake(clients_, timeout: float = 60.0) -> None:
    """Wait until the node answers each client (a refused speed, resent every second).
    wait_for_service sees only the node's request reader; Fast DDS drops a response to a
    client whose response reader the node has not yet discovered (rmw_fastrtps waits 100
    ms for it), and 100 new endpoints in one burst took longer than that: without this,
    some of the 250 answers the node logged never arrived."""
    from bipgait_interfaces.srv import GetGait

    deadline = time.monotonic() + timeout
    for client in clients_:
        while not wait_done([client.call_async(GetGait.Request(speed=-1.0))], 1.0):
            assert time.monotonic() < deadline, "a client was never answered"


def test_a_burst_from_one_client_is_answered_in_full(fault_node, clients):
    """Defect 2 of issue 13: 12 requests at once from one client, 2 never answered (the
    default service queue of 10). Here 60 at once: cached and invalid speeds."""
    from bipgait_interfaces.srv import GetGait

    proc = fault_node("bipgait_burst")
    client = clients.client(GetGait, "/bipgait_burst/get_gait")
    speeds = [SEED_SPEEDS[i % 3] for i in range(20)] + INVALID * 4
    responses = wait_all(send(client, speeds), 120.0)
    for v, r in zip(speeds, responses):
        if v in SEED_SPEEDS:
            assert r.success and r.from_cache, (v, r.message)
        else:
            assert not r.success and VALID in r.message, (v, r.message)
    assert_one_stream_at(clients, "bipgait_burst", 200.0)
    assert proc.popen.poll() is None


def test_fifty_clients_five_requests_each(fault_node, clients):
    """50 clients x 5 requests in flight at once (250): cached, new and invalid speeds.
    All answered, each new speed solved exactly once, the stream at 200 Hz afterwards.
    The new speeds are seed-table speeds (0-1 IPOPT iterations from the table's optimum):
    what is under test is the node's concurrency, and warm starts 0.02-0.03 m/s away took
    from 19 to several hundred iterations with the gait-quality defaults (docs/SOLVER.md),
    which made this test wait on the solver, not on the node."""
    from bipgait_interfaces.srv import GetGait

    proc = fault_node("bipgait_fifty")
    new = [0.6, 0.7, 0.3]
    plan, futures = [], []
    cl = [clients.client(GetGait, "/bipgait_fifty/get_gait") for _ in range(50)]
    handshake(cl)
    for i, client in enumerate(cl):
        speeds = [SEED_SPEEDS[i % 3], new[i % 3], INVALID[i % len(INVALID)],
                  SEED_SPEEDS[(i + 1) % 3], new[(i + 1) % 3]]
        plan += speeds
        futures += send(client, speeds)
    responses = wait_all(futures, 300.0)
    by_speed = {}
    for v, r in zip(plan, responses):
        if v in SEED_SPEEDS:
            assert r.success and r.from_cache, (v, r.message)
        elif v in new:
            assert r.success, (v, r.message)
            by_speed.setdefault(v, set()).add((r.step_length, r.j, r.bag_path))
        else:
            assert not r.success and VALID in r.message, (v, r.message)
    log = proc.output()
    for v in new:
        assert log.count(f"solving {v:.3f} m/s") == 1, f"{v} solved {log.count(f'solving {v:.3f} m/s')} times"
        assert len(by_speed[v]) == 1  # every client of a speed got the same gait
    assert "busy" not in log
    for c in cl:
        clients.node.destroy_client(c)
    assert_one_stream_at(clients, "bipgait_fifty", 200.0)
    assert proc.popen.poll() is None


def test_saturated_node_refuses_new_speeds_and_serves_cached(fault_node, clients):
    from bipgait_interfaces.srv import GetGait

    proc = fault_node("bipgait_busy", "max_queued_solves:=1")
    client = clients.client(GetGait, "/bipgait_busy/get_gait")
    first = send(client, [0.61])
    wait_for_log(proc, "solving 0.610 m/s")
    later = wait_all(send(client, [0.62, 0.63, 0.4, 0.5]), 60.0)
    for r in later[:2]:
        assert not r.success
        assert "busy" in r.message and "max_queued_solves = 1" in r.message, r.message
    assert all(r.success and r.from_cache for r in later[2:])
    assert wait_all(first, 300.0)[0].success
    # the queue is free again (a seed-table speed: solved in 0-1 iterations)
    assert clients.get_gait("/bipgait_busy/get_gait", 0.7).success
    assert proc.popen.poll() is None
