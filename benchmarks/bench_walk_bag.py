"""Benchmark (issue 10): writing a walk's bag while it streams (``export.walk_stream.WalkRecording``,
what the node's bag thread does). Not a test.

A walk of ``--seconds`` of 0.4 m/s cycles (the seed table's cycle, a start step from the
packaged steps first) is recorded at ``--rate`` Hz in chunks of one phase each (the
node writes at every step and phase switch), then closed. Reported: the write rate
(samples per second of CPU time of this thread), the longest chunk (the longest the bag
thread keeps the interpreter busy at a stretch, in pieces of the interpreter's switch
interval), the share of one core the recording takes while walking (stream rate over
write rate), the close (metadata, fsync, rename) and the bag's size.

    .venv/bin/python benchmarks/bench_walk_bag.py --seconds 120 --json benchmarks/results/walk_bag.json
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_node import report  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0, help="walk duration (s)")
    ap.add_argument("--rate", type=float, default=200.0, help="stream rate (Hz)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    from bipgait_ros.export.walk_stream import WalkRecording
    from bipgait_ros.gait.steps import Step, StepSolvers
    from bipgait_ros.gait.walk import Walk, WalkPlanner
    from bipgait_ros.model.robot import load_robot

    planner = WalkPlanner(StepSolvers(load_robot()))
    cycle = Step.from_cycle(planner.cycle(0.4))
    walk = Walk()
    walk.append(planner.start(0.4))
    while walk.duration < args.seconds:
        walk.append(cycle)
    steps, starts = list(walk.steps), [float(t) for t in walk.start_times]
    # the chunk ends: every phase switch (the events at which the node writes)
    switches = sorted({float(starts[k] + s.durations[0]) for k, s in enumerate(steps)} | set(starts[1:]))
    switches = [t for t in switches if t <= args.seconds] + [args.seconds]

    out = Path(tempfile.mkdtemp(prefix="bench_walk_bag_"))
    load = [os.getloadavg()[0]]
    recording = WalkRecording(out, "walk", robot=steps[0].robot, rate_hz=args.rate, stamp0_ns=10**18,
                              namespace="/bipgait")
    chunks = []
    for t in switches[:-1]:
        c0 = time.thread_time()
        recording.write(steps, starts, t)
        chunks.append(time.thread_time() - c0)
    c0, w0 = time.thread_time(), time.perf_counter()
    path = recording.close(steps, starts, switches[-1], "walk_done", {})
    close_cpu, close_wall = time.thread_time() - c0, time.perf_counter() - w0
    load.append(os.getloadavg()[0])
    samples = recording.k
    write_cpu = float(np.sum(chunks)) + close_cpu
    size = sum(f.stat().st_size for f in path.iterdir())
    report({"walk_s": args.seconds, "rate_hz": args.rate, "steps": len(steps), "samples": samples,
            "chunks": len(chunks), "write_cpu_s": write_cpu, "samples_per_cpu_s": samples / write_cpu,
            "core_share_while_walking": args.rate / (samples / write_cpu),
            "longest_chunk_cpu_s": float(np.max(chunks)), "median_chunk_cpu_s": float(np.median(chunks)),
            "close_wall_s": close_wall, "bag_bytes": size}, args.json, load)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
