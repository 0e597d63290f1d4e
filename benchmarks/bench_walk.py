"""Transition, start and stop steps: solve times (issue 10's benchmark), the feasibility
table, and the packaged steps.

Not a test. Cycles come from the packaged seed table (0-1 iterations each).

``--bench V``: the transition V -> V + 0.1 m/s solved cold (from gait A's step), warm
from the neighbouring transition V + 0.1 -> V + 0.2 (its optimum and IPOPT multipliers,
warm-start settings), from that optimum as a plain guess, and served from a step store
(read and re-verified, no solve); each --repeats times (once if it fails), medians
reported.

``--feasibility``: for each speed of --speeds, the transitions up and down by
--deltas, nearest first; in each direction the larger changes are tried only while the
smaller ones pass (the first failure ends that direction). Every transition is solved
from its cycles' steps (WalkPlanner's guesses), stopped after --max-iterations. ``--store DIR`` keeps the verified steps (a later walk reuses them).

``--stop-routes 1.6,1.3``: from each speed to rest, the route ``stop_from`` takes (the
fewest transitions at hand) against the 0.1 m/s chain it took before, then the stop:
steps, time and step lengths after the last cycle step, the sum of J, the peak torque,
the walk's verification with its junctions (no solve where the steps are packaged).

``--steps start:0.4,stop:0.4 --store DIR``: solve and store start and stop steps
(``--store bipgait_ros/data/steps`` makes the packaged ones); ``start:0.2:1.6:0.1`` or
``stop:0.2/0.4`` for several speeds (failures are recorded, not raised). Each starts from
the optimum of the same step in ``--guesses DIR...`` (default: the packaged steps) when
the cycles have changed: the start into the polished table's 0.4 m/s cycle was found only
that way (from the previous start's optimum; its own guess was infeasible).

    .venv/bin/python benchmarks/bench_walk.py --bench 0.4 --repeats 5 --out benchmarks/results/walk_bench.json
    .venv/bin/python benchmarks/bench_walk.py --feasibility --speeds 0.2:1.6:0.1 --deltas 0.1,0.2,0.3,0.4,0.6
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import tempfile
import threading
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _planner(store_dir=None, guesses=()):
    """A planner whose store writes ``store_dir`` and also reads ``guesses`` (directories
    of steps whose optima start the solves of the same kind of step between other cycles)."""
    from bipgait_ros.gait.step_cache import StepStore
    from bipgait_ros.gait.steps import StepSolvers
    from bipgait_ros.gait.walk import WalkPlanner
    from bipgait_ros.model.robot import load_robot

    return WalkPlanner(StepSolvers(load_robot()), store=StepStore(store_dir, packaged=tuple(guesses)),
                       log=lambda m: print(m, flush=True))


def _figures(step) -> dict:
    r = step.solution.report
    return {"iterations": r.iterations, "solve_s": r.solve_time_s, "J": step.figures["J"],
            "durations": list(step.durations), "step_length": step.step_length, "mean_speed": step.figures["speed"],
            "worst": [step.verification["worst_family"], step.verification["worst_fraction"]]}


def bench(speed: float, repeats: int) -> dict:
    import dataclasses

    from bipgait_ros.gait.nlp import BOUNDED_STEP
    from bipgait_ros.gait.pipeline import GaitFailure
    from bipgait_ros.gait.steps import solve_problem, transition_problem

    a, b, c = (round(speed + d, 6) for d in (0.0, 0.1, 0.2))

    def timed(solve) -> list[dict]:
        """--repeats runs of ``solve`` (one if it fails: the solves are deterministic)."""
        runs = []
        for _ in range(repeats):
            try:
                step = solve()
                r = step.solution.report
                runs.append({"verified": True, "iterations": r.iterations, "solve_s": r.solve_time_s,
                             "J": step.figures["J"]})
            except GaitFailure as exc:
                r = exc.solution.report if exc.solution is not None else None
                runs.append({"verified": False, "failure": str(exc)[:300],
                             "iterations": r.iterations if r else None, "solve_s": r.solve_time_s if r else None})
                break
        times = [x["solve_s"] for x in runs if x["verified"]]
        return {"median_solve_s": statistics.median(times) if times else None, "runs": runs}

    with tempfile.TemporaryDirectory() as store:
        planner = _planner(store)
        problem = transition_problem(planner.solvers, planner.cycle(a), planner.cycle(b))
        source = solve_problem(transition_problem(planner.solvers, planner.cycle(b), planner.cycle(c)))
        neighbour = dataclasses.replace(problem, w0=source.solution.z[: problem.nlp.n_w], fallbacks=[], multipliers=None,
                                        origin=f"the {b} -> {c} m/s transition's optimum (no multipliers)")
        out = {"transition": [a, b], "warm_from": [b, c],
               "the planner's start (A's step, its single support towards B's, A's multipliers)":
                   timed(lambda: solve_problem(problem)),
               "gait A's step alone (cold settings)":
                   timed(lambda: solve_problem(dataclasses.replace(problem, w0=problem.fallbacks[0][0], multipliers=None,
                                                                   fallbacks=[]))),
               "warm (neighbour's optimum and multipliers, IPOPT warm-start settings)":
                   timed(lambda: solve_problem(problem, source.solution)),
               "neighbour's optimum as the guess (cold settings)": timed(lambda: solve_problem(neighbour))}
        planner.store.save(planner.store_key("transition", a, b), solve_problem(problem).solution)
        served = []
        for _ in range(repeats):
            started = time.perf_counter()
            step, _ = planner._stored("transition", problem, a, b)
            served.append(time.perf_counter() - started)
        assert step is not None and step.verification["passed"]
    out["stored (read and re-verified)"] = {"median_s": statistics.median(served), "s": served}
    out["setup_s"] = planner.solvers.get(BOUNDED_STEP).setup_time_s
    return out


def _transition(planner, a: float, b: float, max_iterations: int):
    """The planner's transition a -> b (stored or solved and stored), each solve stopped
    after ``max_iterations`` IPOPT iterations (SolveCancelled)."""
    from bipgait_ros.gait.steps import solve_problem, transition_problem

    step, _ = planner._stored("transition", transition_problem(planner.solvers, planner.cycle(a), planner.cycle(b)),
                              a, b)
    if step is None:
        cancel = threading.Event()

        def cap(progress):
            if progress.iteration >= max_iterations:
                cancel.set()

        step = solve_problem(transition_problem(planner.solvers, planner.cycle(a), planner.cycle(b)),
                             on_progress=cap, cancel=cancel)
        planner.store.save(planner.store_key("transition", a, b), step.solution)
    return step


def feasibility(speeds, deltas, store_dir=None, max_iterations: int = 600) -> list[dict]:
    from bipgait_ros.gait.pipeline import GaitFailure
    from bipgait_ros.gait.solve import SolveCancelled

    planner = _planner(store_dir)
    rows = []
    for v in speeds:
        row = {"speed": v}
        for sign, name in ((1, "up"), (-1, "down")):
            results = {}
            for d in deltas:
                to = round(v + sign * d, 6)
                if not planner.min_speed - 1e-9 <= to <= planner.max_speed + 1e-9:
                    break
                started = time.perf_counter()
                try:
                    results[d] = {"verified": True, **_figures(_transition(planner, v, to, max_iterations))}
                except (GaitFailure, SolveCancelled) as exc:
                    results[d] = {"verified": False, "failure": str(exc)[:300],
                                  "elapsed_s": time.perf_counter() - started}
                    break
            row[name] = results
            ok = [d for d, r in results.items() if r["verified"]]
            row[f"largest_{name}"] = max(ok) if ok else 0.0
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def stop_routes(speeds) -> list[dict]:
    from bipgait_ros.gait.step_cache import packaged_step_dir
    from bipgait_ros.gait.steps import Step
    from bipgait_ros.gait.walk import Walk

    planner = _planner(guesses=[packaged_step_dir()])
    rows = []
    for v in speeds:
        stop = planner.stop(0.4)
        chain = planner.grid_speeds(v, 0.4)
        for label, down in (("the 0.1 m/s chain (stop_from before 2026-12-18's sixth session)",
                             [planner.transition(x, y) for x, y in zip(chain, chain[1:])]),
                            ("fewest at hand (stop_from)", planner.fewest_down(v, 0.4))):
            steps = [Step.from_cycle(planner.cycle(v))] + down + [stop]
            walk = Walk()
            walk.extend(steps)
            after = steps[1:]
            rows.append({"from": v, "route": label, "steps": [[s.kind, s.from_speed, s.to_speed] for s in after],
                         "time_s": walk.duration - steps[0].step_time,
                         "step_lengths_m": sum(s.step_length for s in after),
                         "J_sum": sum(s.figures["J"] for s in after),
                         "peak_torque": max(max(s.figures["peak_torque"].values()) for s in after),
                         "verified": walk.verify()["passed"]})
            print(json.dumps(rows[-1]), flush=True)
    return rows


def store_steps(spec: str, store_dir, guesses) -> list[dict]:
    """Solve start:V and stop:V steps (V a list or a range) into the store, each from the
    optimum of the same step in ``guesses`` if there is one (a step already there for the
    same cycles is served, not solved); failures are recorded."""
    from bipgait_ros.gait.pipeline import GaitFailure

    planner = _planner(store_dir, guesses)
    out = []
    for item in spec.split(","):
        kind, speeds = item.split(":", 1)
        for v in _speeds(speeds.replace("/", ",")):
            started = time.perf_counter()
            try:
                out.append({"kind": kind, "speed": v, "verified": True, **_figures(getattr(planner, kind)(v))})
            except GaitFailure as exc:
                out.append({"kind": kind, "speed": v, "verified": False, "failure": str(exc)[:300],
                            "elapsed_s": time.perf_counter() - started})
            print(json.dumps(out[-1]), flush=True)
    return out


def _speeds(text: str) -> list[float]:
    if ":" in text:
        lo, hi, step = (float(x) for x in text.split(":"))
        return [round(lo + k * step, 6) for k in range(int(round((hi - lo) / step)) + 1)]
    return [float(v) for v in text.split(",")]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bench", type=float, metavar="V", help="time the transition V -> V + 0.1 m/s")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--feasibility", action="store_true")
    p.add_argument("--speeds", default="0.2:1.6:0.1", help="list (0.4,0.8) or range (0.2:1.6:0.1)")
    p.add_argument("--deltas", default="0.1,0.2,0.3,0.4,0.6")
    p.add_argument("--max-iterations", type=int, default=600,
                   help="feasibility: a solve still running after this many iterations counts as failed")
    p.add_argument("--stop-routes", help="speeds whose routes to rest to compare, e.g. 1.6,1.3,1.0,0.8")
    p.add_argument("--steps", help="start and stop steps to solve and store, e.g. start:0.4,stop:0.4")
    p.add_argument("--store", help="step store directory (written)")
    p.add_argument("--guesses", nargs="*", metavar="DIR",
                   help="--steps: step directories whose optima start the solves (default: the packaged steps)")
    p.add_argument("--out", help="JSON file for the results")
    args = p.parse_args()
    out = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "machine": platform.platform(), "cpus": os.cpu_count(), "load_before": os.getloadavg()}
    if args.bench is not None:
        out["bench"] = bench(args.bench, args.repeats)
    if args.feasibility:
        out["feasibility"] = feasibility(_speeds(args.speeds), [float(d) for d in args.deltas.split(",")], args.store,
                                         args.max_iterations)
    if args.stop_routes:
        out["stop_routes"] = stop_routes(_speeds(args.stop_routes))
    if args.steps:
        from bipgait_ros.gait.step_cache import packaged_step_dir

        guesses = [packaged_step_dir()] if args.guesses is None else args.guesses
        out["steps"] = store_steps(args.steps, args.store, guesses)
    out["load_after"] = os.getloadavg()
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
