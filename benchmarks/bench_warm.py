"""Warm starts with the default (gait-quality) options under variants of IPOPT's
warm-start settings (issue 12: a robust warm start; docs/SOLVER.md, "Robust warm starts").

Not a test. For each target speed, IPOPT starts from
  table       the nearest entry of the packaged seed table (a tie: the entry the table
              itself picks, gait/seeds.py);
  table_side  the entry the table picks (the side its generating sweep came from), where
              that is not the nearest;
  neighbour   an optimum 0.02 m/s below the target (above, where below is a table speed),
              itself solved from the table by the library's chain (pipeline.solve_and_verify,
              as the node's cache would hold it),
under each variant of solve.WarmSettings (variants() below), each run stopped after --cap
iterations. Every IPOPT success is verified on the 1 kHz grid; its J is compared with the
best verified J found at that speed in the run. One process, one solver, one BLAS thread
(run it with nice); iterations are deterministic for a given start, times depend on load.

With --policy, instead: the library's fallback chain (pipeline.solve_and_verify) at each
target speed, from the seed table alone (a first gait) and with the neighbour as the
cached warm start (the node's case): its attempts, iterations, time and J. The figures of
docs/SOLVER.md were taken with PYTHONPATH=. (the work tree's package; scripts/setup.sh
installs a copy into .venv).

    nice -n 10 .venv/bin/python benchmarks/bench_warm.py --out benchmarks/results/warm_2026-12-18.json
    nice -n 10 .venv/bin/python benchmarks/bench_warm.py --policy --out benchmarks/results/warm_policy_2026-12-18.json
    .venv/bin/python benchmarks/bench_warm.py --speeds 0.42 --variants current,push1e-4 --starts table
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time

from results_file import write_results

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

SPEEDS = "0.25,0.33,0.42,0.47,0.55,0.63,0.78,0.95,1.05,1.25"
"""0.02-0.03 m/s from a table entry (0.33, 0.42, 0.47, 0.63, 0.78) and 0.05 (the rest)."""
NEIGHBOUR_OFFSET = -0.02
STARTS = ("table", "table_side", "neighbour")


def variants():
    from bipgait_ros.gait.solve import WARM_PRIMAL_DUAL, WarmSettings

    return {
        "current": WARM_PRIMAL_DUAL,
        "push1e-6": WarmSettings("pushes 1e-6", push=1e-6),
        "push1e-4": WarmSettings("pushes 1e-4", push=1e-4),
        "mu1e-4": WarmSettings("pushes 1e-4, mu_init 1e-4", push=1e-4, mu_init=1e-4),
        "mono1e-4": WarmSettings("monotone mu from 1e-4, pushes 1e-4", push=1e-4, mu_init=1e-4,
                                 mu_strategy="monotone"),
        "mono1e-3": WarmSettings("monotone mu from 1e-3, pushes 1e-3", push=1e-3, mu_init=1e-3,
                                 mu_strategy="monotone"),
        "push1e-3": WarmSettings("pushes 1e-3 (IPOPT's warm-start defaults)", push=1e-3),
        "plain": WarmSettings("plain guess, cold settings", multipliers=False),
    }


def run_one(solver, speed, start, settings, budget) -> dict:
    from bipgait_ros.gait.verify import sample_and_verify

    started = time.perf_counter()
    sol = solver.solve(speed, warm_start=start, settings=settings, budget=budget)
    rep = sol.report
    row = {"iterations": rep.iterations, "status": rep.status, "success": rep.success,
           "solve_s": rep.solve_time_s, "verified": False, "J": None}
    if rep.success:
        cycle = sample_and_verify(solver.nlp, sol)
        row.update(verified=bool(cycle.verification["passed"]), J=float(cycle.figures["J"]))
    row["total_s"] = time.perf_counter() - started
    return row


def starts_at(solver, table, speed, log, neighbour=True) -> dict:
    """{start kind: GaitSolution} for one target speed."""
    import numpy as np

    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify

    side = table.warm_start(solver.options, speed)
    gaps = np.abs(table.speeds - speed)
    k = int(np.argmin(gaps))
    out = {}
    if abs(gaps[k] - abs(side.speed - speed)) < 1e-9:
        out["table"] = side
    else:
        out["table"] = table.warm_start(solver.options, float(table.speeds[k]))
        out["table_side"] = side
    if not neighbour:
        return out
    v_n = round(speed + NEIGHBOUR_OFFSET, 6)
    if np.min(np.abs(table.speeds - v_n)) < 1e-6:  # a table speed is no neighbour: the other side
        v_n = round(speed - NEIGHBOUR_OFFSET, 6)
    try:  # the library's chain: a single warm start from 0.9 to 0.93 m/s ran for minutes
        res = solve_and_verify(solver, v_n, seeds=table)
        out["neighbour"] = res.solution
        log(f"  neighbour {v_n:.3f} m/s from {res.solution.initial_guess}: "
            f"{res.solution.report.iterations} it, J {res.cycle.figures['J']:.6f}")
    except GaitFailure as exc:
        log(f"  neighbour {v_n:.3f} m/s not solved from the table: {exc}")
    return out


def run_policy(solver, table, speed, neighbour) -> dict:
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify

    started = time.perf_counter()
    try:
        result = solve_and_verify(solver, speed, warm_start=neighbour, seeds=table)
    except GaitFailure as exc:
        return {"verified": False, "failure": str(exc), "total_s": time.perf_counter() - started}
    attempts = result.solution.notes["attempts"]
    return {"verified": True, "J": float(result.cycle.figures["J"]), "total_s": time.perf_counter() - started,
            "iterations": sum(a["iterations"] for a in attempts), "attempts": attempts,
            "initial_guess": result.solution.initial_guess}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speeds", default=SPEEDS)
    ap.add_argument("--variants", default=",".join(variants()))
    ap.add_argument("--starts", default=",".join(STARTS))
    ap.add_argument("--cap", type=int, default=150, help="iterations per run (default 150)")
    ap.add_argument("--cap-s", type=float, default=None, help="seconds per run (default: no limit)")
    ap.add_argument("--policy", action="store_true", help="time the library's fallback chain instead")
    ap.add_argument("--out", help="write the results as JSON here (rewritten after every speed)")
    args = ap.parse_args()

    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.seeds import find_seed_table
    from bipgait_ros.gait.solve import Budget, GaitSolver
    from bipgait_ros.model.robot import load_robot
    from bipgait_ros.service.settings import packaged_robot_file

    budget = Budget(args.cap, args.cap_s)
    solver = GaitSolver(load_robot(packaged_robot_file()), GaitOptions())
    table, note = find_seed_table(solver.robot.source_sha256, solver.options, solver.nlp)
    if table is None:
        sys.exit(note)
    chosen = {k: v for k, v in variants().items() if k in args.variants.split(",")}
    kinds = args.starts.split(",")
    meta = {"started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores", "cap": str(Budget(args.cap, args.cap_s)),
            "load_average_1min": {"start": os.getloadavg()[0]},
            "variants": {k: repr(v) for k, v in chosen.items()}}
    rows = []
    for speed in (float(v) for v in args.speeds.split(",")):
        print(f"{speed:.2f} m/s", flush=True)
        starts = starts_at(solver, table, speed, lambda m: print(m, flush=True),
                           neighbour=args.policy or "neighbour" in kinds)
        for kind, nb in (("policy, table", None), ("policy, neighbour + table", starts.get("neighbour"))) \
                if args.policy else ():
            row = {"speed": speed, "start": kind, "from_speed": nb.speed if nb else None,
                   **run_policy(solver, table, speed, nb)}
            rows.append(row)
            print(f"  {kind:26s}: {row.get('iterations', '-')} it  {row['total_s']:7.2f} s  verified "
                  f"{row['verified']}  J {row.get('J')}  [{row.get('initial_guess', row.get('failure'))}]",
                  flush=True)
        for kind in kinds if not args.policy else ():
            if kind not in starts:
                continue
            start = starts[kind]
            for name, settings in chosen.items():
                row = {"speed": speed, "start": kind, "from_speed": start.speed, "variant": name,
                       **run_one(solver, speed, start, settings, budget)}
                rows.append(row)
                print(f"  {kind:10s} {start.speed:5.3f} {name:10s}: {row['iterations']:4d} it "
                      f"{row['status']:24s} {row['solve_s']:7.2f} s  verified {row['verified']!s:5s} "
                      f"J {row['J']}", flush=True)
        best = min((r["J"] for r in rows if r["speed"] == speed and r["verified"]), default=None)
        for r in rows:
            if r["speed"] == speed and r["J"] is not None and best is not None:
                r["J_rel_best"] = (r["J"] - best) / best
        meta["load_average_1min"]["end"] = os.getloadavg()[0]
        meta["ended"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        write_results(args.out, indent=1, meta=meta, results=rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
