"""Transition steps: solve times (issue 10's benchmark) and the feasibility table.

Not a test. ``--bench``: cycles at V, V + 0.1 and V + 0.2 m/s, the transition
V + 0.1 -> V + 0.2 (untimed, the warm source), then the transition V -> V + 0.1 solved
cold (from the mean of the two cycles) once and warm (from the neighbouring transition's
optimum and multipliers) --repeats times; median reported. ``--feasibility``: for each
speed of --speeds, the transitions to the speeds --deltas above and below, each solved
cold in this process, and whether it gave a verified step (largest change up and down).

    .venv/bin/python benchmarks/bench_walk.py --bench 0.8 --repeats 5 --out benchmarks/results/walk_bench.json
    .venv/bin/python benchmarks/bench_walk.py --feasibility --speeds 0.4,0.8,1.3 --deltas 0.1,0.2,0.4
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _planner():
    from bipgait_ros.gait.steps import StepSolvers
    from bipgait_ros.gait.walk import WalkPlanner
    from bipgait_ros.model.robot import load_robot

    return WalkPlanner(StepSolvers(load_robot()), log=lambda m: print(m, flush=True))


def bench(speed: float, repeats: int) -> dict:
    from bipgait_ros.gait.nlp import BOUNDED_STEP
    from bipgait_ros.gait.steps import solve_transition

    planner = _planner()
    a, b, c = (round(speed + d, 6) for d in (0.0, 0.1, 0.2))
    for v in (a, b, c):
        planner.cycle(v)
    source = solve_transition(planner.solvers, planner.cycle(b), planner.cycle(c))
    cold = solve_transition(planner.solvers, planner.cycle(a), planner.cycle(b))
    warm = [solve_transition(planner.solvers, planner.cycle(a), planner.cycle(b), warm=source) for _ in range(repeats)]
    times = [s.solution.report.solve_time_s for s in warm]
    return {
        "transition": [a, b], "warm_from": [b, c],
        "cold": {"solve_s": cold.solution.report.solve_time_s, "iterations": cold.solution.report.iterations,
                 "J": cold.figures["J"]},
        "warm": {"median_solve_s": statistics.median(times), "solve_s": times,
                 "iterations": [s.solution.report.iterations for s in warm], "J": warm[0].figures["J"]},
        "setup_s": planner.solvers.get(BOUNDED_STEP).setup_time_s,
    }


def feasibility(speeds, deltas) -> list[dict]:
    from bipgait_ros.gait.pipeline import GaitFailure

    planner = _planner()
    rows = []
    for v in speeds:
        row = {"speed": v}
        for sign, name in ((1, "up"), (-1, "down")):
            results = {}
            for d in deltas:
                to = round(v + sign * d, 6)
                if not planner.min_speed <= to <= planner.max_speed:
                    continue
                started = time.perf_counter()
                try:
                    step = planner.transition(v, to)
                    results[d] = {"verified": True, "iterations": step.solution.report.iterations,
                                  "solve_s": step.solution.report.solve_time_s}
                except GaitFailure as exc:
                    results[d] = {"verified": False, "failure": str(exc)[:200],
                                  "elapsed_s": time.perf_counter() - started}
            row[name] = results
            ok = [d for d, r in results.items() if r["verified"]]
            row[f"largest_{name}"] = max(ok) if ok else 0.0
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bench", type=float, metavar="V", help="time the transition V -> V + 0.1 m/s")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--feasibility", action="store_true")
    p.add_argument("--speeds", default="0.4,0.8,1.3")
    p.add_argument("--deltas", default="0.1,0.2,0.4")
    p.add_argument("--out", help="JSON file for the results")
    args = p.parse_args()
    out = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "machine": platform.platform(), "load_before": os.getloadavg()}
    if args.bench is not None:
        out["bench"] = bench(args.bench, args.repeats)
    if args.feasibility:
        out["feasibility"] = feasibility([float(v) for v in args.speeds.split(",")],
                                         [float(d) for d in args.deltas.split(",")])
    out["load_after"] = os.getloadavg()
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
