"""Benchmark (issue 10): does writing a walk's bag while walking disturb the stream? Not a test.

A node of its own (default options, fresh cache and bag directories) streams 0.4 m/s:
first the looped GetGait gait (no bag written meanwhile) for ``--seconds``, then
``~/set_speed 0.4`` takes the stream over as a walk of the same cycle, whose bag the
node's bag thread writes at every step and phase switch, for ``--seconds`` more. A
client records each ``~/joint_states`` sample's arrival (system clock) against its
header stamp (the node stamps with the system clock as well). Reported per part: the
arrival lateness (arrival - stamp: the stream thread's lateness plus DDS and this
client) median, p99 and max, and the largest gap between arrivals. The first
``--settle`` seconds of each part are left out (the takeover's first bag chunk writes
the whole looped stream before it, reported apart).

    ROS_DOMAIN_ID=123 .venv/bin/python benchmarks/bench_walk_stream_timing.py --json benchmarks/results/walk_stream_timing.json
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("ROS_DOMAIN_ID", "123")
from bench_node import call_spun, report, walk_bench_node  # noqa: E402 - importing it confines DDS to loopback


def figures(rows) -> dict:
    arrival = np.array([a for a, _ in rows])
    late = np.array([a - s * 1e-9 for a, s in rows]) * 1e3
    return {"samples": len(rows), "lateness_ms_median": float(np.median(late)),
            "lateness_ms_p99": float(np.percentile(late, 99)), "lateness_ms_max": float(late.max()),
            "largest_gap_ms": float(np.diff(arrival).max() * 1e3)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--settle", type=float, default=5.0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    from bipgait_interfaces.srv import GetGait, SetSpeed

    with walk_bench_node("bench_walk_stream_timing_", time.time) as (node, received, lock, work):
        load = [os.getloadavg()[0]]
        assert call_spun(node, GetGait, "/bipgait/get_gait", GetGait.Request(speed=0.4), 600.0).success
        t_loop = time.time()
        time.sleep(args.seconds)
        t_walk = time.time()
        answer = call_spun(node, SetSpeed, "/bipgait/set_speed", SetSpeed.Request(speed=0.4), 120.0)
        assert answer.accepted, answer.reason
        time.sleep(args.seconds)
        t_end = time.time()
        load.append(os.getloadavg()[0])
    with lock:
        rows = list(received)

    def part(t0, t1):
        return [(a, s) for a, s in rows if t0 <= a < t1]

    report({"seconds": args.seconds, "settle_s": args.settle,
            "looped_gait_no_bag": figures(part(t_loop + args.settle, t_walk)),
            "walk_takeover_first_s": figures(part(t_walk, t_walk + args.settle)),
            "walk_bag_written": figures(part(t_walk + args.settle, t_end)),
            "bags": sorted(p.name for p in (work / "bags").glob("walk_*"))}, args.json, load)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
