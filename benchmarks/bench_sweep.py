"""bipgait sweep on a LocalCluster: wall time with 1 and 2 workers, and Dask's per-task
overhead (issue 15's benchmark). Not a test.

* Scheduling overhead: a LocalCluster of the same shape runs ``--noop-tasks`` tasks that
  do nothing; (wall time / tasks) is the per-task cost of submitting, scheduling, running
  and gathering one task, and a single task's round trip is timed ``--round-trips`` times
  (median). Compare with a variant task's seconds to minutes.
* Sweep wall time: the same study (default 2 x 2 variants of the knee torque limit and
  the friction, which share one set of compiled derivative blocks, x 3 speeds, the
  node's default knots) into a fresh directory per worker count, cluster start-up
  excluded and reported apart. The compiled blocks are built once before the timed runs
  (a study of masses or lengths compiles per variant on its first run: 15-50 s each).

    .venv/bin/python benchmarks/bench_sweep.py --out benchmarks/results/sweep.json
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path


def _noop(x):
    return x


def scheduling_overhead(workers: int, n_tasks: int, round_trips: int) -> dict:
    from bipgait_ros.studies.sweep import dask_client

    with dask_client(workers=workers, dashboard_address="127.0.0.1:0") as client:
        client.submit(_noop, 0, pure=False).result()  # connections up
        started = time.perf_counter()
        futures = [client.submit(_noop, k, pure=False) for k in range(n_tasks)]
        client.gather(futures)
        batch = time.perf_counter() - started
        trips = []
        for k in range(round_trips):
            t = time.perf_counter()
            client.submit(_noop, k, pure=False).result()
            trips.append(time.perf_counter() - t)
    return {"workers": workers, "noop_tasks": n_tasks, "batch_wall_s": batch,
            "per_task_ms": 1000.0 * batch / n_tasks, "round_trip_median_ms": 1000.0 * statistics.median(trips)}


def timed_sweep(workers: int, vary: list[str], speeds: str, options, root: Path) -> dict:
    from bipgait_ros.resources import packaged_robot_file
    from bipgait_ros.studies.sweep import dask_client, plan_study, run_study

    study = plan_study(packaged_robot_file(), vary, speeds, root / f"w{workers}", options, gait_plots=False)
    t = time.perf_counter()
    with dask_client(workers=workers, dashboard_address="127.0.0.1:0") as client:
        cluster_up = time.perf_counter() - t
        outcome = run_study(study, client)
    rows = outcome.rows
    return {"workers": workers, "cluster_start_s": cluster_up, "sweep_wall_s": outcome.wall_time_s,
            "rows": len(rows), "verified": outcome.verified, "task_failures": outcome.task_failures,
            "sum_of_speed_times_s": sum(r["solve_time_s"] or 0.0 for r in rows),
            "setup_times_s": sorted({r["model_setup_time_s"] for r in rows if r.get("model_setup_time_s")})}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vary", action="append", default=None)
    p.add_argument("--speeds", default="0.9,1.0,1.1")
    p.add_argument("--knots-ds", type=int, default=5)
    p.add_argument("--knots-ss", type=int, default=9)
    p.add_argument("--noop-tasks", type=int, default=200)
    p.add_argument("--round-trips", type=int, default=20)
    p.add_argument("--out", help="write the figures to this JSON file too")
    p.add_argument("--keep", help="write the sweeps under this directory (default: a temporary one)")
    args = p.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    vary = args.vary or ["limits.torque.knee=150,400", "ground.friction=0.5,0.7"]

    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import load_robot

    options = GaitOptions(knots_ds=args.knots_ds, knots_ss=args.knots_ss)
    t = time.perf_counter()
    GaitSolver(load_robot(), options)  # compiles the shared derivative blocks once, untimed below
    warm_setup = time.perf_counter() - t
    result = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores",
        "load_average_before": os.getloadavg(),
        "study": {"vary": vary, "speeds": args.speeds, "options": options.as_dict()},
        "first_solver_setup_s": warm_setup,
        "overhead": scheduling_overhead(2, args.noop_tasks, args.round_trips),
    }
    print(json.dumps(result["overhead"]), flush=True)
    with (contextlib.nullcontext(args.keep) if args.keep else tempfile.TemporaryDirectory(prefix="bench_sweep_")) as tmp:
        result["sweeps"] = []
        for workers in (1, 2):
            run = timed_sweep(workers, vary, args.speeds, options, Path(tmp))
            print(json.dumps(run), flush=True)
            result["sweeps"].append(run)
    one, two = (r["sweep_wall_s"] for r in result["sweeps"])
    result["speed_up_2_over_1"] = one / two
    result["load_average_after"] = os.getloadavg()
    print(f"sweep wall time: 1 worker {one:.1f} s, 2 workers {two:.1f} s (x{one / two:.2f}); "
          f"per-task overhead {result['overhead']['per_task_ms']:.2f} ms, round trip "
          f"{result['overhead']['round_trip_median_ms']:.1f} ms")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
