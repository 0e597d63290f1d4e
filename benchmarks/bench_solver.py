"""Cold and warm solve times of IPOPT and SLSQP on the same NLP (issue 6's benchmark).

Not a test. Every measurement runs in a fresh process (so no run benefits from another's
caches); the driver reports the median over the repeats, model set-up separately.
A warm run first solves (untimed, with IPOPT for both solvers, so that both start from
the same point) the speed 0.1 m/s away, then times the solve at the target speed started
from it. A run that exceeds --timeout is recorded as not finished within it.

    .venv/bin/python benchmarks/bench_solver.py --repeats 5 --out benchmarks/results/solver.json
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

WARM_FROM = {0.4: 0.5, 1.3: 1.2}


def one_run(solver_name: str, speed: float, mode: str) -> dict:
    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify
    from bipgait_ros.gait.slsqp import SlsqpSolver
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import load_robot
    from bipgait_ros.service.settings import packaged_robot_file

    robot = load_robot(packaged_robot_file())
    started = time.perf_counter()
    solver = (SlsqpSolver if solver_name == "slsqp" else GaitSolver)(robot, GaitOptions())
    setup = time.perf_counter() - started
    warm = None
    if mode == "warm":
        source = solver if solver_name == "ipopt" else GaitSolver(robot, GaitOptions())
        warm = solve_and_verify(source, WARM_FROM[speed]).solution
    try:  # a failed warm start is reported as such, not retried cold
        result = solve_and_verify(solver, speed, warm_start=warm, retry_cold=False)
        rep, verified, j = result.solution.report, True, result.cycle.figures["J"]
    except GaitFailure as exc:
        if exc.solution is None:
            return {"setup_s": setup, "failure": str(exc)}
        rep, verified, j = exc.solution.report, False, None
    return {"setup_s": setup, "solve_s": rep.solve_time_s, "iterations": rep.iterations,
            "status": rep.status, "verified": verified, "J": j}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--solvers", default="ipopt,slsqp")
    ap.add_argument("--speeds", default="0.4,1.3")
    ap.add_argument("--modes", default="cold,warm")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per run (default 1800)")
    ap.add_argument("--out", help="write the results as JSON here")
    ap.add_argument("--one", nargs=3, metavar=("SOLVER", "SPEED", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one_run(args.one[0], float(args.one[1]), args.one[2])))
        return 0
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    results = []
    for solver_name in args.solvers.split(","):
        for speed in (float(v) for v in args.speeds.split(",")):
            for mode in args.modes.split(","):
                runs = []
                for _ in range(args.repeats):
                    try:
                        proc = subprocess.run([sys.executable, __file__, "--one", solver_name, str(speed), mode],
                                              capture_output=True, text=True, env=env, timeout=args.timeout)
                    except subprocess.TimeoutExpired:
                        runs.append({"failure": f"not finished within {args.timeout:.0f} s"})
                        continue
                    runs.append(json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0
                                else {"failure": proc.stderr[-500:]})
                ok = [r for r in runs if "solve_s" in r]
                row = {"solver": solver_name, "speed": speed, "mode": mode, "runs": runs}
                if ok:
                    row.update({k: statistics.median(r[k] for r in ok) for k in ("setup_s", "solve_s", "iterations")})
                    row["verified"] = sum(r["verified"] for r in ok)
                results.append(row)
                print(f"{solver_name:6s} {speed:4.1f} m/s {mode:4s}: "
                      + (f"setup {row['setup_s']:6.2f} s  solve {row['solve_s']:7.2f} s  "
                         f"{row['iterations']:6.0f} it  verified {row['verified']}/{len(runs)}"
                         if ok else "no run succeeded"), flush=True)
    meta = {"date": datetime.date.today().isoformat(), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "python": platform.python_version(), "repeats": args.repeats}
    if args.out:
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        with open(args.out, "w") as f:
            json.dump({"meta": meta, "results": results}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
