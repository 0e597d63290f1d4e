"""Soak benchmark of the bipgait node (not a test): the node streams at 1 kHz for
``--minutes`` (default 10) while ``--clients`` (default 10) clients request random
speeds of the atlas range (0.2-1.6 m/s, on the atlas's grid of ``--speed-step``, default
0.1 m/s), each one request after the other with 0-0.5 s between.

Reported (JSON on stdout, ``--json`` to keep it): the stream as a separate subscriber
process received it (achieved rate, dropped samples = gaps in the header stamps' 1 ms
grid, stamps going back, inter-arrival jitter |interval - 1 ms| p50/p99/max), the
answers by kind (solved, cached, busy, failed, timed_out: no answer within the client's
600 s, unfinished: in flight at the end) and the cached GetGait latency
p50/p99, and the resident memory (VmRSS) of the node and of its solver workers at the
start (after a minute of warm-up), every 30 s, and at the end.

Run: ``.venv/bin/python benchmarks/bench_soak.py [--minutes 10] [--clients 10]
[--json out.json]``. Node, subscriber and clients are three processes on loopback DDS in
a domain of their own (ROS_DOMAIN_ID 101..130; the tests take 1..100, bench_node 201..230). Speeds the node's cache already holds
are served from it: give ``--cache-dir`` to reuse one, else a new one fills up.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = REPO / ".venv" / "bin"
RATE_HZ = 1000.0

os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 30))  # before bench_node's
from bench_node import percentiles as _percentiles  # noqa: E402 - and its DDS confinement


def percentiles(values) -> dict:
    """p50 / p99 / max of ``values`` ({} for none)."""
    return _percentiles(values) if len(values) else {}


def rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def children(pid: int) -> list[int]:
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as f:
            out += [int(c) for c in f.read().split()]
    return out


def memory(node_pid: int) -> dict:
    """VmRSS (MB) of the node and of each of its solver workers."""
    workers = {}
    for c in children(node_pid):
        try:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            if "resource_tracker" not in cmd:
                workers[c] = rss_kb(c) / 1024
        except OSError:
            pass
    return {"t": time.time(), "node_mb": rss_kb(node_pid) / 1024, "workers_mb": workers}


# ----------------------------------------------------------------------- subscriber role
def run_subscriber(seconds: float, out: str) -> int:
    """Record (arrival, stamp) of every ~/joint_states message for ``seconds``."""
    import numpy as np
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = Node("bipgait_soak_subscriber")
    n_max = int(seconds * RATE_HZ * 1.2) + 10000
    arrivals = np.zeros(n_max)
    stamps = np.zeros(n_max, dtype=np.int64)
    n = [0]
    perf = time.perf_counter

    def on_msg(m):
        i = n[0]
        if i < n_max:
            arrivals[i] = perf()
            stamps[i] = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            n[0] = i + 1

    node.create_subscription(JointState, "/bipgait/joint_states", on_msg,
                             QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    end = perf() + seconds
    while perf() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    np.savez(out, arrivals=arrivals[:n[0]], stamps=stamps[:n[0]])
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def stream_figures(path: Path, skip_s: float) -> dict:
    import numpy as np

    data = np.load(path)
    arrivals, stamps = data["arrivals"], data["stamps"]
    keep = arrivals >= arrivals[0] + skip_s
    arrivals, stamps = arrivals[keep], stamps[keep]
    steps = np.diff(stamps)
    ticks = np.round(steps / 1e6)
    intervals = np.diff(arrivals)
    return {
        "messages": int(len(stamps)), "seconds": float(arrivals[-1] - arrivals[0]),
        "achieved_hz": float((len(arrivals) - 1) / (arrivals[-1] - arrivals[0])),
        "dropped": int(np.sum(np.clip(ticks - 1, 0, None))),
        "stamps_back": int(np.sum(steps <= 0)),
        "off_grid_steps": int(np.sum(np.abs(steps - ticks * 1e6) > 1000)),
        "jitter_ms": {k: 1e3 * v for k, v in percentiles(np.abs(intervals - 1.0 / RATE_HZ)).items()},
    }


# ----------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--warmup-s", type=float, default=60.0,
                    help="streaming and requests before the window starts (default 60)")
    ap.add_argument("--speed-step", type=float, default=0.1,
                    help="grid of the random speeds in 0.2-1.6 m/s (default 0.1, the atlas's)")
    ap.add_argument("--cache-dir", help="node cache dir (default: a new one)")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--role", choices=("main", "subscriber"), default="main", help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == "subscriber":
        return run_subscriber(args.seconds, args.out)

    tmp = Path(tempfile.mkdtemp(prefix="bipgait-soak-"))
    cache = Path(args.cache_dir) if args.cache_dir else tmp / "cache"
    os.environ["ROS_LOG_DIR"] = str(tmp / "ros_log")
    window_s = 60.0 * args.minutes
    node_proc = subprocess.Popen(
        [str(VENV_BIN / "bipgait_node"), "--ros-args", "--params-file",
         str(REPO / "config" / "bipgait_node.yaml"), "-p", f"cache_dir:={cache}",
         "-p", f"bag_dir:={tmp / 'bags'}", "-p", f"stream_rate_hz:={RATE_HZ}"],
        env=dict(os.environ), stdin=subprocess.DEVNULL, stdout=open(tmp / "node.log", "wb"),
        stderr=subprocess.STDOUT)
    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node

    from bipgait_interfaces.srv import GetGait
    from bipgait_ros.ros.client import SERVICE_QOS

    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: KeyboardInterrupt
    node = Node("bipgait_soak_clients")
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(node)
    spinning = [True]

    def spin():
        while spinning[0]:
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    out = {"machine": {"cpus": os.cpu_count(), "load_avg_start": os.getloadavg()},
           "minutes": args.minutes, "clients": args.clients, "stream_rate_hz": RATE_HZ,
           "speed_step": args.speed_step}
    answers: list[tuple] = []  # (t, speed, kind, seconds, message)
    memory_log = []
    stop = threading.Event()

    step = args.speed_step
    n_steps = int(round(1.4 / step))

    def client_loop(i: int):
        rng = random.Random(i)
        client = node.create_client(GetGait, "/bipgait/get_gait", qos_profile=SERVICE_QOS)
        client.wait_for_service(timeout_sec=60)
        while not stop.is_set():
            v = round(0.2 + step * rng.randint(0, n_steps), 3)
            t = time.perf_counter()
            future = client.call_async(GetGait.Request(speed=v))
            while not future.done() and time.perf_counter() - t < 600 and not stop.is_set():
                time.sleep(0.001)
            dt = time.perf_counter() - t
            if not future.done():
                kind, msg = ("unfinished" if stop.is_set() else "timed_out"), ""
                client.remove_pending_request(future)
            else:
                r = future.result()
                kind = ("cached" if r.from_cache else "solved") if r.success else (
                    "busy" if r.message.startswith("busy") else "failed")
                msg = r.message
            answers.append((time.time(), v, kind, dt, msg[:200]))
            stop.wait(rng.uniform(0.0, 0.5))

    try:
        probe = node.create_client(GetGait, "/bipgait/get_gait", qos_profile=SERVICE_QOS)
        if not probe.wait_for_service(timeout_sec=120):
            raise RuntimeError("node did not come up: " + (tmp / "node.log").read_text())
        first = probe.call_async(GetGait.Request(speed=0.8))  # something to stream
        while not first.done():
            time.sleep(0.05)
        assert first.result().success, first.result().message
        sub_out = tmp / "stream.npz"
        sub = subprocess.Popen([sys.executable, __file__, "--role", "subscriber", "--seconds",
                                str(args.warmup_s + window_s + 5), "--out", str(sub_out)],
                               env=dict(os.environ))
        threads = [threading.Thread(target=client_loop, args=(i,), daemon=True)
                   for i in range(args.clients)]
        for t in threads:
            t.start()
        time.sleep(args.warmup_s)
        out["memory_start"] = memory(node_proc.pid)
        t_start = time.time()
        next_mem = time.monotonic() + 30
        t_end = time.monotonic() + window_s
        while time.monotonic() < t_end:
            time.sleep(1.0)
            if node_proc.poll() is not None:
                raise RuntimeError("the node died: " + (tmp / "node.log").read_text()[-3000:])
            if time.monotonic() >= next_mem:
                memory_log.append(memory(node_proc.pid))
                next_mem += 30
        out["memory_end"] = memory(node_proc.pid)
        out["memory_every_30s"] = memory_log
        stop.set()
        for t in threads:
            t.join(timeout=30)
        sub.wait(timeout=120)
        out["stream"] = stream_figures(sub_out, args.warmup_s)
        window = [a for a in answers if a[0] >= t_start]
        kinds = {}
        for a in window:
            kinds[a[2]] = kinds.get(a[2], 0) + 1
        out["answers_in_window"] = kinds
        out["cached_get_gait_ms"] = {k: 1e3 * v for k, v in percentiles(
            [a[3] for a in window if a[2] == "cached"]).items()}
        out["solved_s"] = percentiles([a[3] for a in window if a[2] == "solved"])
        out["failed_examples"] = sorted({a[4] for a in window if a[2] == "failed"})[:5]
        out["machine"]["load_avg_end"] = os.getloadavg()
        out["node_log"] = str(tmp / "node.log")
    finally:
        stop.set()
        spinning[0] = False
        node_proc.send_signal(signal.SIGINT)
        try:
            node_proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            node_proc.kill()
        spinner.join(timeout=5)
        executor.shutdown(timeout_sec=2)
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps(out, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
