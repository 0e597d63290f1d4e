"""Benchmark of the bipgait node over DDS (loopback only), node and client in separate
processes:

1. latency of a cached ``GetGait`` (p50 / p99 / max over ``--calls`` calls; the response
   carries the whole period as a JointTrajectory of ``trajectory_rate_hz`` points per
   second, ``--trajectory-rate-hz``), beside an empty Trigger call (the round trip's floor),
2. the stream at 200 Hz and 1 kHz for ``--seconds`` s each: achieved rate, dropped
   samples (gaps in the header stamps), inter-arrival jitter (|interval - 1/rate|,
   p50 / p99 / max) at the subscriber.

Run: ``.venv/bin/python benchmarks/bench_node.py [--cache-dir DIR] [--json out.json]
[--trajectory-rate-hz 1000] [--settle-s 45]``.
The node's first 0.4 m/s request solves (tens of seconds) unless ``--cache-dir`` already
holds that gait. Uses its own ROS_DOMAIN_ID (201..230) and loopback discovery.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = REPO / ".venv" / "bin"

for _v in ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER",
           "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
    os.environ.pop(_v, None)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(201 + os.getpid() % 30))


def percentiles(values, ps=(50, 99)):
    import numpy as np

    a = np.asarray(values, dtype=float)
    return {f"p{p}": float(np.percentile(a, p)) for p in ps} | {"max": float(a.max())}


def call(node, client, request, timeout=600.0):
    import rclpy

    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise RuntimeError("no answer")
    return future.result()


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@contextmanager
def walk_bench_node(prefix: str, clock, extra_args=()):
    """A ``bipgait_node`` of its own (fresh cache and bag directories under a new temporary
    folder, ``extra_args`` after them) and a client rclpy node spinning in a thread that
    records ``(clock(), header stamp ns)`` of each ``/bipgait/joint_states`` sample.
    Yields (client node, received list, its lock, the folder); stops both after."""
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    work = Path(tempfile.mkdtemp(prefix=prefix))
    log = open(work / "node.log", "wb")
    node_proc = subprocess.Popen(
        [str(VENV_BIN / "bipgait_node"), "--ros-args", "--params-file", str(REPO / "config" / "bipgait_node.yaml"),
         "-p", f"cache_dir:={work / 'cache'}", "-p", f"bag_dir:={work / 'bags'}", *extra_args],
        stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = Node(prefix.strip("_"))
    received: list[tuple[float, int]] = []
    lock = threading.Lock()

    def got(msg):
        with lock:
            received.append((clock(), stamp_ns(msg.header.stamp)))

    node.create_subscription(JointState, "/bipgait/joint_states", got,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:
        yield node, received, lock, work
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.try_shutdown()
        node_proc.send_signal(signal.SIGINT)
        node_proc.wait(timeout=60)


def report(result: dict, json_path: Path | None, load: list, hide=()) -> None:
    """Print ``result`` (but the keys in ``hide``) with date, machine and the load averages
    seen, and write it all to ``json_path`` if given."""
    import datetime
    import platform

    result = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
              "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared)", "load_average_1min": load,
              **result}
    print(json.dumps({k: v for k, v in result.items() if k not in hide}, indent=1))
    if json_path:
        json_path.write_text(json.dumps(result, indent=1) + "\n")


def call_spun(node, srv_type, name, request, timeout: float, poll_s: float = 0.005):
    """One service call on ``node`` while another thread spins it; fails on timeout."""
    client = node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=60.0), f"{name} did not appear"
    future = client.call_async(request)
    end = time.monotonic() + timeout
    while not future.done():
        assert time.monotonic() < end, f"{name}: no answer within {timeout} s"
        time.sleep(poll_s)
    node.destroy_client(client)
    return future.result()


def set_param(node, name, value):
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = node.create_client(SetParameters, "/bipgait/set_parameters")
    client.wait_for_service(timeout_sec=20)
    pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    fut = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=pv)]))
    rclpy.spin_until_future_complete(node, fut, timeout_sec=20)
    node.destroy_client(client)
    assert fut.result().results[0].successful, fut.result().results[0].reason


def measure_stream(node, rate, seconds):
    import numpy as np
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    set_param(node, "stream_rate_hz", rate)
    got = []
    sub = node.create_subscription(
        JointState, "/bipgait/joint_states",
        lambda m: got.append((time.perf_counter(), m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)),
        QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    start = node.create_client(Trigger, "/bipgait/start_stream")
    start.wait_for_service(timeout_sec=20)
    assert call(node, start, Trigger.Request()).success
    t_end = time.perf_counter() + 1.0 + seconds  # 1 s settling, then the window
    while time.perf_counter() < t_end:
        rclpy.spin_once(node, timeout_sec=0.01)
    node.destroy_subscription(sub)
    node.destroy_client(start)
    t0 = got[0][0] + 1.0
    win = [(t, s) for t, s in got if t >= t0]
    arrivals = np.array([t for t, _ in win])
    stamps = np.array([s for _, s in win])
    period_ns = 1e9 / rate
    steps = np.round(np.diff(stamps) / period_ns)
    dropped = int(np.sum(steps - 1))
    intervals = np.diff(arrivals)
    achieved = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    return {
        "rate_hz": rate, "seconds": float(arrivals[-1] - arrivals[0]), "messages": len(win),
        "achieved_hz": float(achieved), "rate_error_percent": float(100 * (achieved / rate - 1)),
        "dropped": dropped,
        "jitter_ms": {k: 1e3 * v for k, v in percentiles(np.abs(intervals - 1.0 / rate)).items()},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--cache-dir", help="node cache dir (default: a temporary one)")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--settle-s", type=float, default=0.0,
                    help="wait this long after the node is up before measuring (its solver "
                         "worker builds its solver, one core for 15-30 s, at start; default 0)")
    ap.add_argument("--trajectory-rate-hz", type=float,
                    help="the node's trajectory_rate_hz (points per second of the response's "
                         "JointTrajectory; default: config/bipgait_node.yaml's)")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bipgait-bench-"))
    cache = Path(args.cache_dir) if args.cache_dir else tmp / "cache"
    os.environ["ROS_LOG_DIR"] = str(tmp / "ros_log")
    log = open(tmp / "node.log", "wb")
    params = ["-p", f"cache_dir:={cache}", "-p", f"bag_dir:={tmp / 'bags'}",
              "-p", "stream_on_success:=false"]
    if args.trajectory_rate_hz is not None:
        params += ["-p", f"trajectory_rate_hz:={float(args.trajectory_rate_hz)!r}"]
    node_proc = subprocess.Popen(
        [str(VENV_BIN / "bipgait_node"), "--ros-args", "--params-file",
         str(REPO / "config" / "bipgait_node.yaml"), *params],
        env=dict(os.environ), stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    import rclpy
    from rclpy.node import Node

    from bipgait_interfaces.srv import GetGait

    rclpy.init()
    node = Node("bipgait_bench")
    out = {"machine": {"cpus": os.cpu_count(), "load_avg_start": os.getloadavg()}}
    try:
        client = node.create_client(GetGait, "/bipgait/get_gait")
        if not client.wait_for_service(timeout_sec=60):
            raise RuntimeError("node did not come up: " + (tmp / "node.log").read_text())
        time.sleep(args.settle_s)
        t0 = time.perf_counter()
        first = call(node, client, GetGait.Request(speed=0.4))
        out["first_request_s"] = time.perf_counter() - t0
        out["first_from_cache"] = first.from_cache
        assert first.success, first.message
        out["trajectory_points"] = len(first.trajectory.points)
        out["trajectory_rate_hz"] = args.trajectory_rate_hz or "config default"
        lat = []
        for _ in range(args.calls):
            t = time.perf_counter()
            r = call(node, client, GetGait.Request(speed=0.4))
            lat.append(time.perf_counter() - t)
            assert r.from_cache
        out["cached_get_gait_ms"] = {k: 1e3 * v for k, v in percentiles(lat).items()} | {
            "calls": args.calls}
        # the floor of a service round trip through this node and client: an empty
        # std_srvs/Trigger (~/stop_stream; nothing is streaming)
        from std_srvs.srv import Trigger

        stop = node.create_client(Trigger, "/bipgait/stop_stream")
        stop.wait_for_service(timeout_sec=20)
        trig = []
        for _ in range(args.calls):
            t = time.perf_counter()
            call(node, stop, Trigger.Request())
            trig.append(time.perf_counter() - t)
        node.destroy_client(stop)
        out["trigger_round_trip_ms"] = {k: 1e3 * v for k, v in percentiles(trig).items()}
        # the floor set by rclpy's message conversion alone (no DDS), in this process:
        # Python -> CDR as the node's send_response does, CDR -> Python as the client does
        from rclpy.serialization import deserialize_message, serialize_message

        ser, deser = [], []
        for _ in range(20):
            t = time.perf_counter()
            raw = serialize_message(r)
            ser.append(time.perf_counter() - t)
            t = time.perf_counter()
            deserialize_message(raw, GetGait.Response)
            deser.append(time.perf_counter() - t)
        out["response_conversion_ms"] = {
            "cdr_bytes": len(raw),
            "to_cdr": {k: 1e3 * v for k, v in percentiles(ser).items()},
            "from_cdr": {k: 1e3 * v for k, v in percentiles(deser).items()}}
        out["stream"] = [measure_stream(node, rate, args.seconds) for rate in (200.0, 1000.0)]
        out["machine"]["load_avg_end"] = os.getloadavg()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        node_proc.send_signal(signal.SIGINT)
        try:
            node_proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            node_proc.kill()
    print(json.dumps(out, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
