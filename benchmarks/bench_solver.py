"""Solve times of IPOPT, the condensed interior-point method (solve.CondensedSolver) and
SLSQP on the same NLP: cold, warm, from the seed table, and the transition step (issues 6
and 12).

Not a test. Every measurement runs in a fresh process (so no run benefits from another's
caches); the driver reports the median over the repeats, model set-up separately, with
the iterations and the time per iteration split into evaluation (f, g and their
derivatives, as IPOPT's statistics count them) and the rest (the linear algebra).
Modes:
  cold        from the cold guess of guess.py (today's start for an unknown robot file);
  warm        first solves (untimed, with IPOPT for both solvers, so that both start from
              the same point; from the seed table, which holds it) the speed 0.1 m/s away,
              then times the solve started from it;
  seed        the first gait of a process for the packaged robot: warm from the packaged
              seed table (gait/seeds.py; at a table speed its own entry, between two the
              neighbour on the generating sweep's side);
  transition  the transition step from the gait 0.1 m/s away to this speed's (both cycles
              from the seed table by IPOPT, untimed), from the bounded step's own guess
              (steps.py: gait A's step with its cycle's multipliers), by the solver
              named (SLSQP: IPOPT's);
  first       a first gait as the node and `bipgait solve` find it: the whole chain of
              pipeline.solve_and_verify (the seed table's starts with their budgets, then
              the cold guess); iterations and solve time summed over its attempts.
--vary FIELD=VALUE (the sweep's dotted paths, e.g. links.trunk.mass=72) changes the robot
file: a robot file changed by its users, which has no seed table of its own (the "first"
and "seed" modes then start from the packaged robot's table, seeds.find_seed_table).
0.1 m/s away is the faster neighbour below 0.8 m/s (0.5 -> 0.4) and the slower above
(1.2 -> 1.3). A run that exceeds --timeout is recorded as not finished within it.
With --screening off,on the warm and seed modes run twice, on the whole NLP and with
constraint screening (solve.Screening, the library's default for warm starts); cold
solves and transitions are never screened.

    .venv/bin/python benchmarks/bench_solver.py --repeats 5 --out benchmarks/results/solver.json
    .venv/bin/python benchmarks/bench_solver.py --solvers ipopt --speeds 0.45,1.25 --modes cold,seed
    .venv/bin/python benchmarks/bench_solver.py --solvers ipopt,condensed --modes warm,transition --screening off,on
    .venv/bin/python benchmarks/bench_solver.py --solvers ipopt --speeds 0.4,0.45,1.25,1.3 --modes warm,seed \
        --screening off,on --out benchmarks/results/solver_screening.json
    .venv/bin/python benchmarks/bench_solver.py --solvers ipopt --modes cold,first --vary links.trunk.mass=72
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time

from results_file import write_results

MODES = ("cold", "warm", "seed", "transition", "first")


def neighbour(speed: float) -> float:
    """The speed 0.1 m/s away that warm starts and transitions come from."""
    return round(speed + 0.1 if speed < 0.8 else speed - 0.1, 6)


def one_run(solver_name: str, speed: float, mode: str, screened: bool, vary: list[str]) -> dict:
    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify
    from bipgait_ros.gait.seeds import find_seed_table
    from bipgait_ros.gait.slsqp import SlsqpSolver
    from bipgait_ros.gait.solve import SCREENING, CondensedSolver, GaitSolver
    from bipgait_ros.model.robot import load_robot
    from bipgait_ros.service.settings import packaged_robot_file
    from bipgait_ros.studies.variants import make_variants

    robot = (make_variants(packaged_robot_file().read_text(), vary)[1][0].robot if vary
             else load_robot(packaged_robot_file()))
    started = time.perf_counter()
    solver = {"ipopt": GaitSolver, "slsqp": SlsqpSolver, "condensed": CondensedSolver}[solver_name](robot, GaitOptions())
    setup = time.perf_counter() - started
    screening = SCREENING if screened else None
    # the untimed starts (the neighbour, the cycles a transition joins) are IPOPT's for every solver
    ipopt = solver if type(solver) is GaitSolver else GaitSolver(robot, GaitOptions())
    seeds = None
    if mode in ("seed", "warm", "transition", "first"):
        seeds, note = find_seed_table(robot.source_sha256, ipopt.options, ipopt.nlp)
        if seeds is None:
            return {"setup_s": setup, "failure": note}
    if mode == "transition":
        from bipgait_ros.gait.nlp import BOUNDED_STEP
        from bipgait_ros.gait.steps import StepSolvers, solve_transition

        solvers = StepSolvers(robot, ipopt.options, cycle=ipopt,
                              step_solver=CondensedSolver if solver_name == "condensed" else GaitSolver)
        a, b = (solve_and_verify(ipopt, v, seeds=seeds) for v in (neighbour(speed), speed))
        solvers.get(BOUNDED_STEP)  # its set-up is not the solve's
        started = time.perf_counter()
        try:
            step = solve_transition(solvers, a, b)
            rep, verified, j = step.solution.report, True, step.figures.get("J")
        except GaitFailure as exc:
            if exc.solution is None:
                return {"setup_s": setup, "failure": str(exc)}
            rep, verified, j = exc.solution.report, False, None
        return _row(setup, rep, verified, j, time.perf_counter() - started)
    if mode == "first":
        started = time.perf_counter()
        try:
            result = solve_and_verify(solver, speed, seeds=seeds)
            rep, verified, j = result.solution.report, True, result.cycle.figures["J"]
            attempts = result.solution.notes["attempts"]
        except GaitFailure as exc:
            return {"setup_s": setup, "failure": str(exc)}
        row = _row(setup, rep, verified, j, time.perf_counter() - started)
        row.update(solve_s=sum(a["solve_s"] for a in attempts), iterations=sum(a["iterations"] for a in attempts),
                   evaluation_s=None, attempts=[(a["start"], a["outcome"], a["iterations"]) for a in attempts])
        return row
    warm = solve_and_verify(ipopt, neighbour(speed), seeds=seeds, screening=screening).solution \
        if mode == "warm" else None
    started = time.perf_counter()
    try:  # a failed warm start is reported as such, not retried cold
        result = solve_and_verify(solver, speed, warm_start=warm, retry_cold=False,
                                  seeds=seeds if mode == "seed" else None, screening=screening)
        rep, verified, j = result.solution.report, True, result.cycle.figures["J"]
    except GaitFailure as exc:
        if exc.solution is None:
            return {"setup_s": setup, "failure": str(exc)}
        rep, verified, j = exc.solution.report, False, None
    return _row(setup, rep, verified, j, time.perf_counter() - started)


def _row(setup: float, rep, verified: bool, j, total: float) -> dict:
    """``total``: the solve with its start (seed look-up, lifting) and the 1 kHz verification."""
    return {"setup_s": setup, "solve_s": rep.solve_time_s, "total_s": total, "iterations": rep.iterations,
            "evaluation_s": rep.evaluation_time_s, "status": rep.status, "verified": verified, "J": j}


def _per_iteration_ms(run: dict) -> tuple[float | None, float | None]:
    """(evaluation, linear algebra and the rest) per iteration of one run, ms."""
    if run.get("evaluation_s") is None or not run["iterations"]:
        return None, None
    n = run["iterations"]
    return 1e3 * run["evaluation_s"] / n, 1e3 * (run["solve_s"] - run["evaluation_s"]) / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--solvers", default="ipopt,slsqp")
    ap.add_argument("--speeds", default="0.4,1.3")
    ap.add_argument("--modes", default="cold,warm,seed,transition", help=f"some of {','.join(MODES)}")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per run (default 1800)")
    ap.add_argument("--screening", default="off", help="off, on or off,on: warm and seed modes with and "
                    "without constraint screening")
    ap.add_argument("--vary", action="append", default=[], metavar="FIELD=VALUE",
                    help="change the robot file's field (dotted path) to VALUE; repeatable")
    ap.add_argument("--out", help="write the results as JSON here")
    ap.add_argument("--one", nargs=4, metavar=("SOLVER", "SPEED", "MODE", "SCREENED"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one_run(args.one[0], float(args.one[1]), args.one[2], args.one[3] == "on", args.vary)))
        return 0
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    load_start = os.getloadavg()[0]
    results = []
    for solver_name in args.solvers.split(","):
        for speed in (float(v) for v in args.speeds.split(",")):
            for mode, screening in ((m, sc) for m in args.modes.split(",") for sc in args.screening.split(",")
                                    if sc == "off" or (m in ("warm", "seed") and solver_name != "slsqp")):
                runs = []
                for _ in range(args.repeats):
                    try:
                        proc = subprocess.run([sys.executable, __file__, "--one", solver_name, str(speed), mode,
                                               screening, *(f"--vary={v}" for v in args.vary)],
                                              capture_output=True, text=True, env=env, timeout=args.timeout)
                    except subprocess.TimeoutExpired:
                        runs.append({"failure": f"not finished within {args.timeout:.0f} s"})
                        continue
                    runs.append(json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0
                                else {"failure": proc.stderr[-500:]})
                ok = [r for r in runs if "solve_s" in r]
                row = {"solver": solver_name, "speed": speed, "mode": mode, "screening": screening,
                       "vary": args.vary, "runs": runs}
                if ok:
                    row.update({k: statistics.median(r[k] for r in ok)
                                for k in ("setup_s", "solve_s", "total_s", "iterations")})
                    row["solve_range_s"] = [min(r["solve_s"] for r in ok), max(r["solve_s"] for r in ok)]
                    split = [_per_iteration_ms(r) for r in ok if _per_iteration_ms(r)[0] is not None]
                    if split:
                        row["evaluation_ms_per_iteration"] = statistics.median(e for e, _ in split)
                        row["rest_ms_per_iteration"] = statistics.median(r for _, r in split)
                    row["verified"] = sum(r["verified"] for r in ok)
                    row["J"] = sorted({r["J"] for r in ok if r["J"] is not None})
                results.append(row)
                per_it = (f"  eval {row['evaluation_ms_per_iteration']:5.1f} + rest "
                          f"{row['rest_ms_per_iteration']:5.1f} ms/it" if "evaluation_ms_per_iteration" in row else "")
                nlp = "chain" if mode == "first" else "screened" if screening == "on" else "whole"
                print(f"{solver_name:6s} {speed:4.2f} m/s {mode:10s} {nlp:8s}: "
                      + (f"setup {row['setup_s']:6.2f} s  solve {row['solve_s']:7.3f} s "
                         f"(with verification {row['total_s']:6.3f})  "
                         f"{row['iterations']:6.0f} it{per_it}  verified {row['verified']}/{len(runs)}"
                         f"  J {row['J']}" if ok else "no run succeeded: "
                         + str(runs[0].get("failure", ""))[-300:]), flush=True)
    meta = {"date": datetime.date.today().isoformat(), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "python": platform.python_version(), "repeats": args.repeats, "vary": args.vary,
            "load_average_1min": {"start": load_start, "end": os.getloadavg()[0]}}
    write_results(args.out, meta=meta, results=results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
