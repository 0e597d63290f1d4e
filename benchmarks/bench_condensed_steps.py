"""Non-periodic steps solved by IPOPT and by the condensed interior-point method
(solve.CondensedSolver, issue 12), side by side in one process: every transition between
neighbouring atlas speeds (0.1 m/s apart, up and down) and start and stop steps, each from
its own guess (steps.py), verified on the 1 kHz grid with its junctions.

Not a test. The cycles come from the packaged seed table; the solvers share the cycle
solver and take turns at going first. ``--transition-start planner,before``: a transition
starts as the planner starts it (steps.transition_problem: gait A's step, its single
support towards B's, with A's cycle multipliers carried to its rows, multipliers.py), or
as before 2026-12-18's fifth session (gait A's step, then B's, under the cold settings);
starts and stops are the same either way. Per step: wall time of the
solve with its verification, IPOPT's or the method's iterations, J, and whether the
method handed over to IPOPT (its report's message).

    .venv/bin/python benchmarks/bench_condensed_steps.py --out benchmarks/results/condensed_steps.json
    .venv/bin/python benchmarks/bench_condensed_steps.py --speeds 0.4,0.5,0.6 --starts ""
    .venv/bin/python benchmarks/bench_condensed_steps.py --transition-start planner,before --starts ""
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import statistics
import sys
import time

from results_file import write_results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speeds", default=",".join(f"{0.2 + 0.1 * i:.1f}" for i in range(15)),
                    help="atlas speeds whose neighbours are joined by transitions (default 0.2..1.6)")
    ap.add_argument("--starts", default="0.4",
                    help="speeds of the start and stop steps (default 0.4: into and from 0.8 and 1.2 m/s neither "
                    "solver finds a verified one; walks start and stop through 0.4)")
    ap.add_argument("--solvers", default="ipopt,condensed", help="some of ipopt,condensed")
    ap.add_argument("--transition-start", default="planner", help="some of planner,before (see above)")
    ap.add_argument("--out", help="write the results as JSON here")
    args = ap.parse_args()

    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify
    from bipgait_ros.gait.seeds import find_seed_table
    from bipgait_ros.gait.solve import CondensedSolver, GaitSolver
    from bipgait_ros.gait.steps import StepSolvers, solve_problem, start_problem, stop_problem, transition_problem
    from bipgait_ros.model.robot import load_robot
    from bipgait_ros.service.settings import packaged_robot_file

    robot = load_robot(packaged_robot_file())
    cycle = GaitSolver(robot, GaitOptions())
    seeds, note = find_seed_table(robot.source_sha256, cycle.options, cycle.nlp)
    if seeds is None:
        print(f"no seed table: {note}", file=sys.stderr)
        return 1
    speeds = [float(v) for v in args.speeds.split(",")]
    starts = [float(v) for v in args.starts.split(",") if v]
    cycles = {v: solve_and_verify(cycle, v, seeds=seeds) for v in sorted(set(speeds + starts))}
    names = args.solvers.split(",")
    solvers = {name: StepSolvers(robot, cycle.options, cycle=cycle, step_solver=cls)
               for name, cls in (("ipopt", GaitSolver), ("condensed", CondensedSolver)) if name in names}
    variants = [(name, mode) for mode in args.transition_start.split(",") for name in names]
    labels = [name if mode == "planner" else f"{name}, as before" for name, mode in variants]
    problems = []
    for a, b in zip(speeds, speeds[1:]):
        problems += [("transition", a, b), ("transition", b, a)]
    problems += [(kind, v, v) for v in starts for kind in ("start", "stop")]
    make = {"transition": lambda s, a, b: transition_problem(s, cycles[a], cycles[b]),
            "start": lambda s, a, b: start_problem(s, cycles[b]), "stop": lambda s, a, b: stop_problem(s, cycles[a])}
    load_start = os.getloadavg()[0]
    rows = []
    for i, (kind, a, b) in enumerate(problems):
        row = {"kind": kind, "from": 0.0 if kind == "start" else a, "to": 0.0 if kind == "stop" else b}
        turn = i % len(variants)
        for (name, mode), label in list(zip(variants, labels))[turn:] + list(zip(variants, labels))[:turn]:
            if kind != "transition" and mode != "planner":
                continue  # starts and stops are the same either way
            problem = make[kind](solvers[name], a, b)
            if mode == "before":  # A's step, then B's step (the planner's fallbacks), cold settings
                problem = dataclasses.replace(problem, w0=problem.fallbacks[0][0], origin=problem.fallbacks[0][1],
                                              multipliers=None, fallbacks=problem.fallbacks[1:])
            problem.solver  # its set-up is not the solve's
            started = time.perf_counter()
            try:
                step = solve_problem(problem)
                solution, verified, j = step.solution, True, step.figures["J"]
            except GaitFailure as exc:
                solution, verified, j = exc.solution, False, None
            rep = solution.report if solution is not None else None
            row[label] = {"total_s": time.perf_counter() - started, "verified": verified, "J": j,
                          "iterations": rep.iterations if rep else None, "solve_s": rep.solve_time_s if rep else None,
                          "status": rep.status if rep else None, "message": rep.message if rep else None,
                          "start": solution.initial_guess if solution is not None else None}
        rows.append(row)
        ran = [label for label in labels if label in row]
        js = [row[label]["J"] for label in ran if row[label]["J"] is not None]
        same = len(js) == len(ran) and max(js) - min(js) <= 1e-6 * abs(js[0])
        print(f"{kind:10s} {row['from']:4.2f} -> {row['to']:4.2f}: " + "  ".join(
            f"{label} {row[label]['total_s']:6.2f} s {row[label]['iterations']} it"
            + (" (handed to IPOPT)" if "IPOPT from the same start" in (row[label]["message"] or "") else "")
            for label in ran) + f"  same J: {same}", flush=True)
    summary = {}
    for label in labels:
        done = [r for r in rows if label in r and r[label]["verified"] and r["kind"] == "transition"]
        if done:
            times = [r[label]["total_s"] for r in done]
            summary[label] = {"transitions_verified": len(done), "median_total_s": statistics.median(times),
                              "max_total_s": max(times), "sum_total_s": sum(times),
                              "median_iterations": statistics.median(r[label]["iterations"] for r in done),
                              "under_0.25_s": sum(t < 0.25 for t in times),
                              "handed_to_ipopt": sum("IPOPT from the same start" in (r[label]["message"] or "")
                                                     for r in done)}
    summary["transitions"] = sum(r["kind"] == "transition" for r in rows)
    print(json.dumps(summary, indent=1))
    meta = {"date": datetime.date.today().isoformat(), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "python": platform.python_version(),
            "load_average_1min": {"start": load_start, "end": os.getloadavg()[0]}}
    write_results(args.out, meta=meta, summary=summary, results=rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
