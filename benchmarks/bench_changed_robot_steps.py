"""Start and stop steps of a robot file changed by its users (issue 10): from the packaged
robot's step of the same speeds with its multipliers, as the walk planner starts them
(StepStore.of_another_robot), against the steps' own guesses. Not a test.

The cycles come from the packaged robot's seed table (seeds.find_seed_table's fallback);
each step is solved twice, by a planner over the packaged steps (the changed robot has
none of its own, so it finds the packaged robot's) and by one over no stored steps at
all, with the 1 kHz verification. One process, one run per step (the solves are
deterministic; the machine's load is recorded).

    .venv/bin/python benchmarks/bench_changed_robot_steps.py --vary links.trunk.mass=72 --steps start:0.4,stop:0.4
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import tempfile
import time

from results_file import write_results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vary", action="append", default=[], metavar="FIELD=VALUE", required=True,
                    help="the packaged robot file with this field changed (the sweep's dotted paths)")
    ap.add_argument("--steps", default="start:0.4,stop:0.4", help="kind:speed, comma separated (start, stop)")
    ap.add_argument("--out", help="write the results as JSON here")
    args = ap.parse_args()

    from bipgait_ros.gait.nlp import BOUNDED_STEP, STOP_STEP, GaitOptions
    from bipgait_ros.gait.pipeline import GaitFailure
    from bipgait_ros.gait.step_cache import StepStore
    from bipgait_ros.gait.steps import StepSolvers
    from bipgait_ros.gait.walk import WalkPlanner
    from bipgait_ros.service.settings import packaged_robot_file
    from bipgait_ros.studies.variants import make_variants

    robot = make_variants(packaged_robot_file().read_text(), args.vary)[1][0].robot
    solvers = StepSolvers(robot, GaitOptions())
    steps = [(kind, float(v)) for kind, v in (item.split(":") for item in args.steps.split(","))]
    load_start = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory() as empty:
        planners = {"from the packaged robot's step": WalkPlanner(solvers, store=StepStore(None)),
                    "from its own guesses": WalkPlanner(solvers, store=StepStore(None, packaged=(empty,)))}
        for kind, speed in steps:
            for label, planner in planners.items():
                planner.cycle(speed)  # untimed: the cycle, and the step's solver set-up below
                solvers.get(STOP_STEP if kind == "stop" else BOUNDED_STEP)
                started = time.perf_counter()
                try:
                    step = planner.start(speed) if kind == "start" else planner.stop(speed)
                    sol, verified, j = step.solution, True, step.figures["J"]
                except GaitFailure as exc:
                    sol, verified, j = exc.solution, False, None
                rep = sol.report if sol is not None else None
                row = {"kind": kind, "speed": speed, "start": label, "verified": verified, "J": j,
                       "total_s": time.perf_counter() - started, "iterations": rep.iterations if rep else None,
                       "origin": sol.initial_guess if sol is not None else None,
                       "message": rep.message if rep else None}
                rows.append(row)
                print(f"{kind} {speed:.2f} m/s {label}: {row['total_s']:.2f} s, {row['iterations']} iterations, "
                      f"verified {verified}, J {j}", flush=True)
    meta = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores", "vary": args.vary,
            "load_average_1min": {"start": load_start, "end": os.getloadavg()[0]}}
    write_results(args.out, meta=meta, results=rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
