"""The ``bipgait`` command line.

Each subcommand is two functions: ``add_<name>_parser(subparsers)`` declares its
arguments and sets ``handler``; the handler takes the parsed arguments and returns the
exit code. To add one, write both and list the ``add_`` function in ``SUBCOMMANDS``.
Subcommands that talk to ROS import rclpy inside their handler only, so that the others
run where ROS is not installed.

Exit codes: 0 done, 1 the request was answered but failed (e.g. an invalid speed; for
``bag check``, a damaged bag), 2 bad command line, out-of-range input or a file that
cannot be used (one line naming it), 3 no answer from ROS (service missing or
timed out), 4 infeasible, 5 solver failure, 6 verification failed (``solve``).
"""
from __future__ import annotations

import argparse
import os
import sys

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_NO_ANSWER = 3
REJECTED_FILE = "rejected_gait.json"
"""Figures and violations of a solve that failed verification; never gait.json."""
EXIT_FOR_FAILURE = {"out_of_range": 2, "infeasible": 4, "solver_failure": 5, "verification_failed": 6}


def add_robot_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", help="robot file (default: the packaged config/bip.yaml)")


def load_robot_arg(args: argparse.Namespace, command: str):
    """The robot of ``--robot`` (default the packaged config/bip.yaml), or None after
    saying on stderr why it cannot be loaded."""
    from bipgait_ros.model.robot import RobotConfigError, load_robot
    from bipgait_ros.service.settings import packaged_robot_file

    try:
        return load_robot(args.robot or packaged_robot_file())
    except (OSError, RobotConfigError) as exc:
        print(f"bipgait {command}: cannot load the robot file: {exc}", file=sys.stderr)
        return None


# --- bipgait request ---------------------------------------------------------------
def add_request_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "request",
        help="ask a running bipgait node for the gait at a speed",
        description="Call the node's GetGait service once and print its answer. "
        "Arguments after --ros-args go to ROS (e.g. remappings).")
    p.add_argument("--speed", type=float, required=True, help="walking speed, m/s")
    p.add_argument("--recompute", action="store_true",
                   help="solve again even if the node has the gait cached")
    p.add_argument("--timeout", type=float, default=600.0,
                   help="seconds to wait for the service and its answer (default 600: a "
                   "cold solve takes tens of seconds, a cached gait milliseconds)")
    p.add_argument("--service", default="/bipgait/get_gait",
                   help="service name (default /bipgait/get_gait)")
    p.set_defaults(handler=run_request)
    return p


def run_request(args: argparse.Namespace) -> int:
    from bipgait_ros.ros.client import NoAnswer, format_response, request_gait

    try:
        response = request_gait(args.speed, recompute=args.recompute, timeout=args.timeout,
                                service=args.service, args=args.ros_args)
    except NoAnswer as exc:
        print(f"bipgait request: {exc}", file=sys.stderr)
        return EXIT_NO_ANSWER
    print(format_response(response))
    return EXIT_OK if response.success else EXIT_FAILED


# --- bipgait speed -----------------------------------------------------------------
def add_speed_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "speed",
        help="command a running bipgait node to walk at a speed (0 = stop)",
        description="Call the node's SetSpeed service once and print its answer: accepted or "
        "not with the reason, the step and stream time at which the new speed starts, the "
        "planned steps. It answers when the change is committed to the walk (its steps "
        "solved or cached). Arguments after --ros-args go to ROS.")
    p.add_argument("--speed", type=float, required=True, help="walking speed, m/s (0: stop)")
    p.add_argument("--timeout", type=float, default=600.0,
                   help="seconds to wait for the service and its answer (default 600)")
    p.add_argument("--service", default="/bipgait/set_speed",
                   help="service name (default /bipgait/set_speed)")
    p.set_defaults(handler=run_speed)
    return p


def run_speed(args: argparse.Namespace) -> int:
    from bipgait_ros.ros.client import NoAnswer, format_set_speed, set_speed

    try:
        response = set_speed(args.speed, timeout=args.timeout, service=args.service, args=args.ros_args)
    except NoAnswer as exc:
        print(f"bipgait speed: {exc}", file=sys.stderr)
        return EXIT_NO_ANSWER
    print(format_set_speed(response))
    return EXIT_OK if response.accepted else EXIT_FAILED


# --- bipgait solve -----------------------------------------------------------------
def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """--knots-ds, --knots-ss, --robot: what defines the NLP, shared by solve and atlas."""
    from bipgait_ros.service.settings import ServiceSettings

    defaults = ServiceSettings()
    p.add_argument("--knots-ds", type=int, default=defaults.knots_ds,
                   help=f"spline knots in double support (default {defaults.knots_ds})")
    p.add_argument("--knots-ss", type=int, default=defaults.knots_ss,
                   help=f"spline knots in single support (default {defaults.knots_ss})")
    add_robot_argument(p)
    add_quality_arguments(p)


QUALITY_FLAGS = (
    # (GaitOptions field, type, help)
    ("swing_clearance", str, "swing-foot constraint: 'profile' (heel and toe above --clearance-height "
     "outside the lift-off/touch-down windows) or 'obstacle' (the paper's arc, eq. 35)"),
    ("clearance_height", float, "m, the swing heel's and toe's clearance ('profile')"),
    ("clearance_window", float, "share of T_SS at lift-off and at touch-down where the clearance "
     "ramps from and to 0 ('profile')"),
    ("clearance_backoff", float, "m the NLP adds to the clearance so that the 1 kHz check shows "
     "none below it ('profile'; 0: none, checked within 0.5 mm)"),
    ("contact_backoff", float, "N spared in unilaterality, friction and the normal-force bound, "
     "so that the 1 kHz check shows no violation (0: none, checked within 2 N)"),
    ("min_double_support", float, "s, the shortest double support"),
    ("max_normal_force", float, "bound on the total normal ground force, in weights (0: none)"),
)


def add_quality_arguments(p: argparse.ArgumentParser) -> None:
    """--formulation and one flag per gait-quality field of GaitOptions (docs/MODEL.md)."""
    from bipgait_ros.gait.nlp import CLEARANCES, PAPER_FORMULATION, GaitOptions

    defaults = GaitOptions()
    p.add_argument("--formulation", choices=("quality", "paper"), default="quality",
                   help="quality (default): the gait-quality constraints below at their defaults; "
                   "paper: the paper's section 4 (" + ", ".join(f"{k}={v}" for k, v in PAPER_FORMULATION.items())
                   + "); the flags below override either")
    for name, kind, text in QUALITY_FLAGS:
        extra = {"choices": CLEARANCES} if name == "swing_clearance" else {}
        p.add_argument("--" + name.replace("_", "-"), type=kind, default=None, **extra,
                       help=f"{text} (default {getattr(defaults, name)}, paper {PAPER_FORMULATION.get(name, '-')})")


def gait_options_from(args: argparse.Namespace, **fields):
    """The GaitOptions the command line names; ValueError says what is out of range."""
    from bipgait_ros.gait.nlp import PAPER_FORMULATION, GaitOptions

    chosen = dict(PAPER_FORMULATION) if args.formulation == "paper" else {}
    chosen.update({name: getattr(args, name) for name, _, _ in QUALITY_FLAGS if getattr(args, name) is not None})
    return GaitOptions(knots_ds=args.knots_ds, knots_ss=args.knots_ss, **chosen, **fields)


def add_solve_parser(subparsers) -> argparse.ArgumentParser:
    from bipgait_ros.service.settings import ServiceSettings

    defaults = ServiceSettings()
    p = subparsers.add_parser(
        "solve",
        help="compute the optimal periodic step at a speed and write it to a directory",
        description="Solve the paper's parametric optimisation at one speed (cold start, "
        "or warm from an earlier output directory), verify it on a 1 kHz grid and write "
        "gait.json, samples.csv, solution.json, the plots and animation.gif into --out. Exit 0 on a verified "
        "optimum; otherwise a message naming the reason and a non-zero exit "
        "(2 out of range, 4 infeasible, 5 solver failure, 6 verification failed).")
    p.add_argument("--speed", type=float, required=True, help="walking speed V, m/s")
    p.add_argument("--out", required=True, help="output directory (created if needed)")
    add_model_arguments(p)
    p.add_argument("--warm-start", metavar="DIR0", help="an earlier output directory to start from")
    p.add_argument("--seeds", metavar="DIR", help="where to look for a seed table of this robot file and "
                   "these options (default: the package's data/seeds); one that spans the speed gives "
                   "the start when there is no --warm-start")
    p.add_argument("--no-seeds", action="store_true", help="start from the cold guess, not the seed table")
    p.add_argument("--max-iter", type=int, default=3000, help="IPOPT iteration limit (default 3000)")
    p.add_argument("--min-speed", type=float, default=defaults.min_speed,
                   help=f"lowest accepted speed (default {defaults.min_speed})")
    p.add_argument("--max-speed", type=float, default=defaults.max_speed,
                   help=f"highest accepted speed (default {defaults.max_speed})")
    p.add_argument("--closure", choices=("exact", "penalty"), default="exact",
                   help="DS closure: exact (default, independent coordinates) or the paper's "
                   "penalty (eqs. 17-18)")
    p.add_argument("--force-split", choices=("pinv", "torque_optimal"), default="pinv",
                   help="DS torques/forces: the paper's pseudo-inverse (eq. 16, default) or the "
                   "torque-optimal point of the solution line")
    p.add_argument("--solver", choices=("ipopt", "condensed", "slsqp"), default="ipopt",
                   help="IPOPT (default), the interior-point method on the condensed system with IPOPT "
                   "where it stops short (docs/SOLVER.md), or SciPy's SLSQP on the same NLP")
    p.add_argument("--multistart", action="store_true",
                   help="cold-solve from a grid of guesses (step length x DS share) in parallel "
                   "processes, keep the best verified optimum, report the spread in gait.json")
    p.set_defaults(handler=run_solve)
    return p


def run_solve(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bipgait_ros.export.animation import write_gait_animation
    from bipgait_ros.export.files import (SolutionFileError, read_solution, write_gait_json,
                                          write_samples_csv, write_solution)
    from bipgait_ros.export.plots import write_plots
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify
    from bipgait_ros.gait.seeds import find_seed_table
    from bipgait_ros.gait.slsqp import SlsqpSolver
    from bipgait_ros.gait.solve import CondensedSolver, GaitSolver
    from bipgait_ros.model.robot import RobotConfigError, load_robot
    from bipgait_ros.progress import TerminalProgress
    from bipgait_ros.service.requests import InvalidRequest, check_speed
    from bipgait_ros.service.settings import packaged_robot_file

    def fail(reason: str, message: str) -> int:
        print(f"bipgait solve: {reason.replace('_', ' ')}: {message}", file=sys.stderr)
        return EXIT_FOR_FAILURE[reason]

    try:
        speed = check_speed(args.speed, args.min_speed, args.max_speed)
    except InvalidRequest as exc:
        return fail("out_of_range", str(exc))
    for name in ("knots_ds", "knots_ss"):
        if getattr(args, name) < 3:
            return fail("out_of_range", f"--{name.replace('_', '-')} {getattr(args, name)}: "
                        "each phase needs at least 3 knots")
    try:  # before the output directory: bad options leave nothing behind
        options = gait_options_from(args, max_iter=args.max_iter, closure=args.closure,
                                    force_split=args.force_split)
    except ValueError as exc:
        return fail("out_of_range", str(exc))
    try:
        robot = load_robot(args.robot or packaged_robot_file())
    except (OSError, RobotConfigError) as exc:
        print(f"bipgait solve: cannot load the robot file: {exc}", file=sys.stderr)
        return EXIT_USAGE
    warm = None
    if args.warm_start:
        try:
            warm = read_solution(Path(args.warm_start) / "solution.json", robot.source_sha256, options)
        except SolutionFileError as exc:
            print(f"bipgait solve: cannot warm-start: {exc}", file=sys.stderr)
            return EXIT_USAGE
    # created only once every argument is known good: a refusal leaves nothing behind
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not os.access(out, os.W_OK | os.X_OK):
            raise PermissionError(f"[Errno 13] Permission denied: '{out}'")
    except OSError as exc:
        print(f"bipgait solve: cannot use the output directory {out}: "
              f"{exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.multistart:
        from bipgait_ros.gait.multistart import guess_grid, multistart, spread

        robot_file = args.robot or packaged_robot_file()
        grid = guess_grid()
        print(f"multi-start at {speed} m/s over {len(grid)} cold guesses", file=sys.stderr)
        with TerminalProgress() as progress:
            progress.set_task(f"multi-start at {speed} m/s", done=0, total=len(grid), unit="starts")
            result, rows = multistart(
                robot_file, options, speed, grid,
                on_row=lambda row: progress.finished_one(f"start {row['guess']}: " + (
                    f"J = {row['J']:.4g}" if row["verified"] else "no verified optimum")),
                on_progress=lambda k, p: progress.solver(p, task=f"start {k + 1}"))
        if result is None:
            return fail("solver_failure", "no start of the multi-start gave a verified optimum: "
                        + "; ".join(r["failure"] for r in rows))
        result.solution.notes["multistart"] = {"spread": spread(rows), "starts": rows}
    else:
        solver = {"ipopt": GaitSolver, "condensed": CondensedSolver, "slsqp": SlsqpSolver}[args.solver](robot, options)
        seeds, start = None, "warm from " + args.warm_start if warm else "cold start"
        if warm is None and not args.no_seeds:
            seeds, note = find_seed_table(robot.source_sha256, options, solver.nlp, args.seeds)
            start = (f"cold start; {note}" if seeds is None else f"warm from the {note}" if seeds.covers(speed)
                     else f"cold start; the speed is outside the {note}")
        print(f"model set-up {solver.setup_time_s:.2f} s; solving {speed} m/s ({start})", file=sys.stderr)
        try:
            with TerminalProgress() as progress:
                progress.set_task(f"{args.solver.upper()} at {speed} m/s")
                result = solve_and_verify(solver, speed, warm_start=warm, seeds=seeds,
                                          on_progress=progress.solver)
        except GaitFailure as exc:
            if exc.cycle is not None:  # solved but not verified: keep the evidence, apart
                write_gait_json(out / REJECTED_FILE, exc.cycle, exc.solution)
            return fail(exc.reason, str(exc))
    try:
        write_solution(out / "solution.json", result.solution, robot.source_sha256)
        write_gait_json(out / "gait.json", result.cycle, result.solution)
        write_samples_csv(out / "samples.csv", result.cycle)
        write_plots(result.cycle, out)
        write_gait_animation(result.cycle, out)
    except OSError as exc:
        print(f"bipgait solve: cannot write into {out}: {exc.strerror or exc}"
              f"{' (' + exc.filename + ')' if exc.filename else ''}", file=sys.stderr)
        return EXIT_USAGE
    f, rep = result.cycle.figures, result.solution.report
    print(f"verified optimum at {speed} m/s: step {f['step_length']:.3f} m in {f['step_time']:.3f} s "
          f"(DS {100 * f['ds_share']:.1f} %), J = {f['J']:.1f}, {f['energy_per_meter']:.0f} J/m; "
          f"{rep.name} {rep.iterations} iterations, {rep.solve_time_s:.2f} s; wrote {out}")
    return EXIT_OK


# --- bipgait atlas -----------------------------------------------------------------
def add_atlas_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "atlas",
        help="solve a sweep of speeds, each warm-started from its neighbour",
        description="Solve every speed of the sweep (cold at --start-speed, then outward with "
        "warm starts from the neighbour), write atlas.json (one row per speed) and atlas.png "
        "(step length, step time, DS share, energy per metre, peak torques against speed).")
    add_sweep_arguments(p)
    p.set_defaults(handler=run_atlas)
    return p


def add_sweep_arguments(p: argparse.ArgumentParser, speeds: str | None = None) -> None:
    """--speeds (required unless a default is given), --out, --start-speed and the model's."""
    p.add_argument("--speeds", required=speeds is None, default=speeds,
                   help="START:STOP:STEP (inclusive) or a comma list, m/s"
                   + (f" (default {speeds})" if speeds else ""))
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--start-speed", type=float, default=0.8,
                   help="where the sweep starts cold (default 0.8 m/s, the nearest listed speed)")
    add_model_arguments(p)


def run_atlas(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from bipgait_ros.export.plots import write_atlas_plot
    from bipgait_ros.gait.atlas import parse_speeds, sweep
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import load_robot
    from bipgait_ros.progress import TerminalProgress
    from bipgait_ros.service.settings import packaged_robot_file

    try:
        speeds = parse_speeds(args.speeds)
    except ValueError as exc:
        print(f"bipgait atlas: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if not speeds or min(speeds) <= 0:
        print("bipgait atlas: speeds must be positive", file=sys.stderr)
        return EXIT_USAGE
    robot = load_robot(args.robot or packaged_robot_file())
    try:
        options = gait_options_from(args)
    except ValueError as exc:
        print(f"bipgait atlas: {exc}", file=sys.stderr)
        return EXIT_USAGE
    solver = GaitSolver(robot, options)
    with TerminalProgress() as progress:
        progress.set_task("atlas", done=0, total=len(speeds), unit="speeds")
        atlas = sweep(solver, speeds, args.start_speed, log=progress.finished_one,
                      on_progress=lambda v, p: progress.solver(p, task=f"{v:.3f} m/s"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = atlas.rows()
    feasible = atlas.feasible_range()
    (out / "atlas.json").write_text(json.dumps({
        "speeds": speeds, "feasible_range": feasible, "model_sha256": robot.source_sha256,
        "options": solver.options.as_dict(), "model_setup_time_s": solver.setup_time_s, "rows": rows,
    }, indent=2) + "\n")
    write_atlas_plot(rows, out)
    print(f"atlas of {len(speeds)} speeds: verified {sum(r['verified'] for r in rows)}, "
          f"feasible range {feasible}; wrote {out}")
    return EXIT_OK if feasible else EXIT_FAILED


# --- bipgait seeds -----------------------------------------------------------------
def add_seeds_parser(subparsers) -> argparse.ArgumentParser:
    from bipgait_ros.gait.seeds import SEED_SPEEDS

    p = subparsers.add_parser(
        "seeds",
        help="solve the seed table (first gaits start warm from it) and write it into a directory",
        description="Solve the sweep of speeds as `bipgait atlas` does, polish it (every speed also "
        "cold and warm from its neighbours; the lowest verified J is kept), measure for each interval "
        "between two speeds which of them starts a solve inside it in fewer iterations, and write the "
        "verified optima with their multipliers as seeds_<robot and options digest>.npz into --out. The "
        "package's table lives in bipgait_ros/data/seeds: regenerate it with `bipgait seeds "
        "--out bipgait_ros/data/seeds` after changing config/bip.yaml or the default options. Where the "
        "package holds a table of another robot file with these options (the robot file before your change), "
        "the sweep starts from its optimum at --start-speed instead of the cold guess.")
    add_sweep_arguments(p, SEED_SPEEDS)
    p.add_argument("--no-polish", action="store_true",
                   help="keep the sweep's optima as they are (default: also solve every speed cold and "
                   "warm from its neighbours, keeping the lowest verified J)")
    p.add_argument("--cold-speeds", help="polish with cold solves only at these speeds (START:STOP:STEP or "
                   "a comma list; default: every speed)")
    p.add_argument("--passes", type=int, default=2, help="polish passes of neighbour warm starts (default 2)")
    p.add_argument("--from-table", metavar="FILE", help="instead of a sweep, keep this seed table's optima "
                   "(verified again, not re-solved) and solve the speeds it lacks from it (then polish, unless "
                   "--no-polish); a table of another robot file with these options keeps none: the sweep "
                   "starts from it")
    p.set_defaults(handler=run_seeds)
    return p


def run_seeds(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bipgait_ros.gait.atlas import parse_speeds
    from bipgait_ros.gait.seeds import (SeedTable, build_seed_table, find_seed_table, options_sha256,
                                        table_file_name)
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import RobotConfigError, load_robot
    from bipgait_ros.service.settings import packaged_robot_file

    try:
        speeds = parse_speeds(args.speeds)
        if len(speeds) < 2 or min(speeds) <= 0:
            raise ValueError("give two or more positive speeds")
        cold = parse_speeds(args.cold_speeds) if args.cold_speeds else None
        robot = load_robot(args.robot or packaged_robot_file())
        options = gait_options_from(args)
        start_from = SeedTable.load(Path(args.from_table)) if args.from_table else None
    except (ValueError, OSError, RobotConfigError) as exc:
        print(f"bipgait seeds: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if start_from is not None and start_from.options_sha256 != options_sha256(options):
        print(f"bipgait seeds: {args.from_table} was made for other options", file=sys.stderr)
        return EXIT_USAGE
    solver = GaitSolver(robot, options)
    if start_from is not None:
        start_from.another_robot = start_from.model_sha256 != robot.source_sha256
    else:
        packaged, note = find_seed_table(robot.source_sha256, options, solver.nlp)
        if packaged is not None and packaged.another_robot:
            print(f"bipgait seeds: the sweep starts at {args.start_speed:g} m/s from the {note}", file=sys.stderr)
            start_from = packaged
    try:
        table, failures = build_seed_table(solver, speeds, args.start_speed,
                                           log=lambda m: print(m, file=sys.stderr), polish=not args.no_polish,
                                           cold_speeds=cold, start_from=start_from, passes=args.passes)
    except RuntimeError as exc:
        print(f"bipgait seeds: {exc}", file=sys.stderr)
        return EXIT_FAILED
    path = table.save(Path(args.out) / table_file_name(robot.source_sha256, solver.options))
    print(f"seed table of {len(table.speeds)} speeds ({table.speeds[0]:.2f}-{table.speeds[-1]:.2f} m/s)"
          + (f"; left out: {'; '.join(failures)}" if failures else "") + f"; wrote {path}")
    return EXIT_OK


# --- bipgait sweep -----------------------------------------------------------------
EXIT_INTERRUPTED = 130


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sweep",
        help="design study: every robot variant (--vary) x every speed, on Dask, resumable",
        description="Solve every combination of the varied robot fields x the speeds: per variant "
        "an atlas chain (cold at the middle speed, outward warm starts, cold retry, multi-start) "
        "as one Dask task, on a LocalCluster of this machine's cores or on --scheduler. Writes "
        "sweep.parquet (one row per variant and speed), per-gait directories as `bipgait solve`, "
        "each variant's robot.yaml and the plots. Run again with the same arguments to solve only "
        "what is missing. Exit 0 when every row is settled, 1 if a task failed twice, 2 bad input, "
        f"{EXIT_INTERRUPTED} interrupted. See docs/SWEEP.md.")
    p.add_argument("--vary", action="append", required=True, metavar="PATH=START:STOP:STEP",
                   help="a numeric field of the robot file by dotted path and its values "
                   "(inclusive range or comma list), e.g. links.trunk.mass=56:86:10; repeat it")
    p.add_argument("--speeds", required=True, help="START:STOP:STEP (inclusive) or a comma list, m/s")
    p.add_argument("--out", required=True, help="output directory (the same one resumes a sweep)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler (tcp://host:8786); default: a LocalCluster here")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (default: the cores)")
    p.add_argument("--start-speed", type=float,
                   help="where each variant's chain starts cold (default: the middle speed)")
    p.add_argument("--heatmap-speed", type=float,
                   help="speed of the energy-per-metre heat map (default: the start speed)")
    p.add_argument("--retry-failed", action="store_true",
                   help="solve again the speeds recorded as failed (infeasible, no convergence)")
    p.add_argument("--no-multistart", action="store_true",
                   help="no multi-start where the warm and the cold start both fail")
    p.add_argument("--no-gait-plots", action="store_true",
                   help="skip the three PNGs of every gait directory (the sweep's plots remain)")
    add_model_arguments(p)
    p.set_defaults(handler=run_sweep)
    return p


def run_sweep(args: argparse.Namespace) -> int:
    from bipgait_ros.service.settings import packaged_robot_file
    from bipgait_ros.studies.store import SweepMismatch, gait_dir_name

    try:
        from bipgait_ros.studies.sweep import dashboard_link, dask_client, plan_study, prepare, run_study
        from bipgait_ros.studies.variants import StudyError
    except ImportError as exc:
        print(f"bipgait sweep: needs the sweep extra (dask, distributed, pandas, pyarrow): {exc}; "
              "run scripts/setup.sh or pip install '.[sweep]'", file=sys.stderr)
        return EXIT_USAGE

    def usage(message: str) -> int:
        print(f"bipgait sweep: {message}", file=sys.stderr)
        return EXIT_USAGE

    if args.workers is not None and args.workers < 1:
        return usage(f"--workers {args.workers}: give at least 1")
    if args.workers is not None and args.scheduler:
        return usage("--workers sizes the LocalCluster; an external --scheduler has its own workers")
    for name in ("knots_ds", "knots_ss"):
        if getattr(args, name) < 3:
            return usage(f"--{name.replace('_', '-')} {getattr(args, name)}: each phase needs at least 3 knots")
    try:
        options = gait_options_from(args)
    except ValueError as exc:
        return usage(str(exc))
    try:
        study = plan_study(args.robot or packaged_robot_file(), args.vary, args.speeds, args.out,
                           options, args.start_speed,
                           retry_failed=args.retry_failed, gait_plots=not args.no_gait_plots,
                           multistart=not args.no_multistart)
    except StudyError as exc:
        return usage(str(exc))
    if args.heatmap_speed is not None and len(study.varies) < 2:
        return usage("--heatmap-speed: the heat map is drawn over two varied fields; give two --vary")
    listed = {gait_dir_name(v) for v in study.speeds}
    for name in ("start_speed", "heatmap_speed"):
        value = getattr(args, name)
        if value is not None and gait_dir_name(value) not in listed:
            return usage(f"--{name.replace('_', '-')} {value}: must be one of the --speeds "
                         f"({', '.join(f'{v:g}' for v in study.speeds)})")
    try:
        if not prepare(study):  # all settled: no cluster to start
            outcome = run_study(study, None, heatmap_speed=args.heatmap_speed)
        else:
            with dask_client(args.scheduler, args.workers) as client:
                link = dashboard_link(client)
                print(f"bipgait sweep: Dask dashboard at {link}" if link else
                      "bipgait sweep: no Dask dashboard (bokeh missing on the scheduler)", file=sys.stderr)
                outcome = run_study(study, client, heatmap_speed=args.heatmap_speed)
    except (StudyError, SweepMismatch) as exc:
        return usage(str(exc))
    except KeyboardInterrupt:
        print(f"bipgait sweep: interrupted; every settled speed is kept in {study.out}: run the same "
              "command again to solve the rest", file=sys.stderr)
        return EXIT_INTERRUPTED
    reasons = {}
    for r in outcome.rows:
        if not r["verified"]:
            reasons[r["failure_reason"]] = reasons.get(r["failure_reason"], 0) + 1
    print(f"sweep of {len(study.variants)} variants x {len(study.speeds)} speeds: {outcome.verified} of "
          f"{len(outcome.rows)} verified" + "".join(f", {n} {k}" for k, n in sorted(reasons.items()))
          + f"; solved {outcome.solved} this run in {outcome.wall_time_s:.1f} s; wrote {study.out}")
    return EXIT_FAILED if outcome.task_failures else EXIT_OK


# --- bipgait walk ------------------------------------------------------------------
WALK_MAX_SPEED_CHANGE = 0.2
"""m/s: the largest speed change one transition step is asked to make (measured feasible
at 0.4 m/s, docs/WALKING.md); larger changes are chained."""

def add_walk_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "walk",
        help="plan a walk from rest through speed commands to rest and write its steps",
        description="Build a walk from a plan of speed commands (STEP:SPEED, at step index k "
        "command v m/s; 0 stops; starting from rest): a start step, cycles, transition steps "
        "(chained through intermediate speeds where needed) and a stop step, each an optimal "
        "verified step. Writes steps/step_NNN/ (gait.json, samples.csv as bipgait solve), "
        "walk.json, walk.png and one rosbag2 MCAP bag of the whole walk. Exit 0 when every "
        "step and junction is verified.")
    p.add_argument("--plan", required=True, help='e.g. "0:0.4,3:0.8,6:1.3,9:0.4,12:0"')
    p.add_argument("--out", required=True, help="output directory (created if needed)")
    add_model_arguments(p)
    p.add_argument("--max-speed-change", type=float, default=WALK_MAX_SPEED_CHANGE,
                   help="largest speed change one transition step is asked to make; larger "
                   "changes are chained (default 0.2 m/s, measured feasible at 0.4 m/s)")
    p.add_argument("--rate", type=float, default=200.0, help="bag stream rate, Hz (default 200)")
    p.add_argument("--steps-dir", help="step store: solved start, transition and stop steps are read from "
                   "and written to it (default: <cache dir>/steps, ~/.cache/bipgait_ros/steps; the "
                   "packaged steps are read too)")
    p.set_defaults(handler=run_walk)
    return p


def plan_walk_or_exit(plan, robot, options, max_speed_change: float, log, steps_dir=None):
    """(the walk ``plan`` commands, its StepSolvers), or the exit code after ``log``
    said why there is none (shared by ``walk`` and ``simulate --walk``); solved steps
    are read from and written to the step store ``steps_dir`` (default: the node's
    cache directory's ``steps``) and the packaged steps."""
    from bipgait_ros.gait.pipeline import GaitFailure
    from bipgait_ros.gait.step_cache import StepStore
    from bipgait_ros.gait.steps import StepSolvers
    from bipgait_ros.gait.walk import WalkError, WalkPlanner, plan_walk
    from bipgait_ros.service.settings import ServiceSettings

    defaults = ServiceSettings()
    solvers = StepSolvers(robot, options)
    store = StepStore(steps_dir or defaults.resolved_cache_dir() / "steps")
    planner = WalkPlanner(solvers, defaults.min_speed, defaults.max_speed,
                          max_speed_change=max_speed_change, log=log, store=store)
    try:
        return plan_walk(planner, plan), solvers
    except ValueError as exc:  # a command out of range, or a step that does not continue the walk
        log(str(exc))
        return EXIT_FAILED if isinstance(exc, WalkError) else EXIT_USAGE
    except GaitFailure as exc:
        log(f"{exc.reason.replace('_', ' ')}: {exc}")
        return EXIT_FOR_FAILURE.get(exc.reason, EXIT_FAILED)


def run_walk(args: argparse.Namespace) -> int:
    from bipgait_ros.export.walk import write_walk
    from bipgait_ros.gait.walk import parse_plan
    from bipgait_ros.model.robot import load_robot
    from bipgait_ros.service.settings import packaged_robot_file

    def log(message: str) -> None:
        print(f"bipgait walk: {message}", file=sys.stderr)

    try:
        plan = parse_plan(args.plan)
        if not args.max_speed_change > 0:
            raise ValueError("--max-speed-change must be positive")
        options = gait_options_from(args)
    except ValueError as exc:
        log(str(exc))
        return EXIT_USAGE
    robot = load_robot(args.robot or packaged_robot_file())
    planned = plan_walk_or_exit(plan, robot, options, args.max_speed_change, log, args.steps_dir)
    if isinstance(planned, int):
        return planned
    walk, solvers = planned
    content = write_walk(walk, args.out, rate_hz=args.rate,
                         extra={"plan": [{"step": k, "speed": v} for k, v in plan],
                                "options": solvers.options.as_dict()})
    check = content["verification"]
    kinds = " ".join(s.kind[0].upper() for s in walk.steps)
    log(f"{len(walk.steps)} steps ({kinds}), {walk.duration:.2f} s; "
        f"{'verified' if check['passed'] else 'NOT verified: ' + '; '.join(check['failures'])}; wrote {args.out}")
    return EXIT_OK if check["passed"] else EXIT_FOR_FAILURE["verification_failed"]


# --- bipgait replay ----------------------------------------------------------------
def add_replay_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "replay",
        help="republish a recorded gait bag onto its topics at recorded timing",
        description="Publish every message of a rosbag2 bag (directory or .mcap) as "
        "recorded (same topics, types, QoS and header stamps) with the recorded spacing. "
        "Arguments after --ros-args go to ROS (e.g. remappings).")
    p.add_argument("bag", help="bag directory (metadata.yaml + .mcap) or a bare .mcap file")
    p.add_argument("--loop", action="store_true", help="play again and again (stop with Ctrl-C)")
    p.add_argument("--rate", type=float, default=1.0,
                   help="time scale: 2 plays twice as fast (default 1)")
    p.add_argument("--delay", type=float, default=1.0,
                   help="seconds to wait for subscribers before the first message (default 1)")
    p.set_defaults(handler=run_replay)
    return p


def run_replay(args: argparse.Namespace) -> int:
    import math

    from bipgait_ros.export.bag import BagError, check_bag

    for name in ("rate", "delay"):
        value = getattr(args, name)
        if not math.isfinite(value) or value < 0 or (name == "rate" and value == 0):
            print(f"bipgait replay: --{name} {value:g} must be a finite number "
                  f"{'> 0' if name == 'rate' else '>= 0'}", file=sys.stderr)
            return EXIT_USAGE
    try:
        check_bag(args.bag)  # a damaged bag is never replayed in part as if whole
    except (BagError, OSError) as exc:
        print(f"bipgait replay: {exc}", file=sys.stderr)
        return EXIT_USAGE
    from bipgait_ros.ros.replay import run

    return run(args.bag, rate=args.rate, loop=args.loop, delay_s=args.delay, args=args.ros_args)


# --- bipgait bag -------------------------------------------------------------------
def add_bag_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "bag", help="check a recorded bag, or recover what is readable of a damaged one",
        description="check: read the whole bag, exit 0 if it is whole, else name the file "
        "and the damage (exit 1). recover: write what is readable of a damaged bag (a copy "
        "cut short, a crash), up to the damage, as a new re-indexed bag, like `mcap "
        "recover` and `ros2 bag reindex`.")
    sub = p.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="read the whole bag; report damage")
    check.add_argument("bag", help="bag directory or .mcap file")
    recover = sub.add_parser("recover", help="write the readable part of a damaged bag")
    recover.add_argument("bag", help="bag directory or .mcap file")
    recover.add_argument("--out", help="the new bag directory (default <bag>_recovered)")
    p.set_defaults(handler=run_bag)
    return p


def run_bag(args: argparse.Namespace) -> int:
    from bipgait_ros.export.bag import BagError, check_bag, recover_bag

    try:
        if args.bag_command == "check":
            print(f"{args.bag}: whole, {check_bag(args.bag)} messages")
            return EXIT_OK
        out, kept, damage = recover_bag(args.bag, args.out)
    except BagError as exc:
        print(f"bipgait bag: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (OSError, ValueError) as exc:
        print(f"bipgait bag: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"recovered {kept} messages into {out}"
          + (f" (damage: {damage})" if damage else " (the bag was whole)"))
    return EXIT_OK


# --- bipgait urdf ------------------------------------------------------------------
def add_urdf_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "urdf",
        help="print the robot's URDF, generated from the robot file",
        description="Print the URDF of the robot (generated from config/bip.yaml or --robot; "
        "the same as the node's ~/robot_description and share/bipgait_ros/urdf/bip.urdf).")
    add_robot_argument(p)
    p.add_argument("--no-root", action="store_true",
                   help="leave out the odom link and its planar joint (base_link is the root, "
                   "as robot_state_publisher expects)")
    p.add_argument("--out", help="write to this file instead of printing")
    p.set_defaults(handler=run_urdf)
    return p


def run_urdf(args: argparse.Namespace) -> int:
    from bipgait_ros.export.urdf import urdf_xml, write_urdf

    robot = load_robot_arg(args, "urdf")
    if robot is None:
        return EXIT_USAGE
    if args.out:
        write_urdf(args.out, robot, include_root=not args.no_root)
    else:
        sys.stdout.write(urdf_xml(robot, include_root=not args.no_root))
    return EXIT_OK


# --- bipgait animate ---------------------------------------------------------------
def add_animate_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "animate",
        help="make animation.gif from a `bipgait solve` directory or a gait bag",
        description="Draw the robot walking in real time (stick figure, ground forces at heels "
        "and toes, the ground and virtual obstacles, time and phase) into a GIF: one gait "
        "period of a solve directory (default DIR/animation.gif), or every stream sample of a "
        "rosbag2 gait bag (default <bag>.gif beside the bag).")
    p.add_argument("source", help="a `bipgait solve` output directory, a bag directory or a .mcap")
    p.add_argument("--out", help="GIF file to write")
    p.add_argument("--fps", type=int, default=25, help="frames per second: 10, 20, 25 (default) or 50")
    add_robot_argument(p)
    p.add_argument("--dpi", type=int, default=80, help="pixels per inch of the 8-inch-wide picture (default 80)")
    p.set_defaults(handler=run_animate)
    return p


def run_animate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bipgait_ros.export.animation import bag_walker, write_animation, write_gait_animation
    from bipgait_ros.export.files import SolutionFileError, read_result_dir

    robot = load_robot_arg(args, "animate")
    if robot is None:
        return EXIT_USAGE
    source = Path(args.source)
    try:
        if (source / "gait.json").is_file():
            info = write_gait_animation(read_result_dir(source, robot), source, fps=args.fps,
                                        dpi=args.dpi, path=args.out)
        else:
            walker, obstacles, title, duration = bag_walker(source, robot)
            out = Path(args.out) if args.out else source.parent / (source.stem + ".gif")
            info = write_animation(out, robot, [walker], fps=args.fps, duration=duration,
                                   obstacles=obstacles, title=title, dpi=args.dpi)
    except (OSError, ValueError, SolutionFileError) as exc:
        print(f"bipgait animate: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {info.path}: {info.n_frames} frames, {info.duration_s:.2f} s in real time")
    return EXIT_OK


# --- bipgait simulate --------------------------------------------------------------
def _floats(count: tuple[int, ...]):
    """argparse type: comma-separated floats, as many as one of ``count``."""
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers")
        if len(vals) not in count:
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected {' or '.join(map(str, count))} comma-separated numbers")
        return vals
    return parse


def add_simulate_parser(subparsers) -> argparse.ArgumentParser:
    from bipgait_ros.sim.controller import DEFAULT_KD, DEFAULT_KP, DEFAULT_TRUNK
    from bipgait_ros.sim.model import CONES, ModelSettings

    m = ModelSettings()
    p = subparsers.add_parser(
        "simulate",
        help="track the optimal gait at a speed, or a whole walk, in MuJoCo (closed loop)",
        description="Solve and verify the gait at --speed (or plan the walk of --walk, as "
        "`bipgait walk --plan`), check it with MuJoCo's inverse dynamics, then track it from "
        "its initial state with feedforward torques + joint PD (saturated at the torque "
        "limits; every contact live) for --periods periods (a walk: once, to its end). Writes "
        "sim.json (fell or not and when, speed, tracking errors, slip, contact timing, "
        "torques, energy, the inverse-dynamics agreement; a walk's also per step), "
        "joints.png, ground_forces.png and animation.gif into --out. Exit 0 if it walked "
        "all periods (the whole walk), 1 if it fell, 2 bad input, 4-6 no verified gait or "
        "step (as solve). See docs/SIMULATION.md.")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--speed", type=float, help="walking speed V, m/s")
    what.add_argument("--walk", metavar="PLAN", help='a walk plan as `bipgait walk --plan`, e.g. '
                      '"0:0.4,3:0.8,6:0" (from rest; its start and stop steps take minutes to solve)')
    p.add_argument("--periods", type=int, help="gait periods (two steps each; default 10; not with --walk)")
    p.add_argument("--out", required=True, help="output directory (created if needed)")
    add_model_arguments(p)
    p.add_argument("--kp", type=_floats((1, 3)), default=DEFAULT_KP, metavar="KP[,KP,KP]",
                   help="joint stiffness N m/rad, one value or hip,knee,ankle (default "
                   + ",".join(f"{v:g}" for v in DEFAULT_KP) + ")")
    p.add_argument("--kd", type=_floats((1, 3)), default=DEFAULT_KD, metavar="KD[,KD,KD]",
                   help="joint damping N m s/rad, one value or hip,knee,ankle (default "
                   + ",".join(f"{v:g}" for v in DEFAULT_KD) + ")")
    p.add_argument("--gain-scale", type=_floats((1, 3)), default=(1.0,), metavar="S[,S,S]",
                   help="multiply Kp by S (one value or hip,knee,ankle) and Kd by sqrt(S), which "
                   "keeps each joint's damping ratio (default 1; docs/SIMULATION.md)")
    p.add_argument("--trunk-kp", type=float, default=DEFAULT_TRUNK[0],
                   help="trunk pitch correction on the stance hips, N m/rad (default "
                   f"{DEFAULT_TRUNK[0]:g}; 0 = joint PD alone)")
    p.add_argument("--trunk-kd", type=float, default=DEFAULT_TRUNK[1],
                   help=f"its damping, N m s/rad (default {DEFAULT_TRUNK[1]:g})")
    p.add_argument("--timestep", type=float, default=m.timestep,
                   help=f"MuJoCo time step, s (default {m.timestep})")
    p.add_argument("--solref", type=_floats((2,)), default=m.solref, metavar="TIMECONST,DAMPRATIO",
                   help="contact stiffness as MuJoCo's solref (default "
                   f"{m.solref[0]:g},{m.solref[1]:g}; a smaller time constant is a stiffer ground)")
    p.add_argument("--cone", choices=CONES, default=m.cone,
                   help=f"friction cone model (default {m.cone})")
    p.add_argument("--no-animation", action="store_true", help="skip animation.gif (faster)")
    p.set_defaults(handler=run_simulate)
    return p


def run_simulate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify
    from bipgait_ros.gait.seeds import find_seed_table
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import RobotConfigError, load_robot
    from bipgait_ros.service.settings import packaged_robot_file

    def fail(message: str, code: int = EXIT_USAGE) -> int:
        print(f"bipgait simulate: {message}", file=sys.stderr)
        return code

    if args.walk is not None and args.periods is not None:
        return fail("--periods is for a gait: a walk is simulated once, from its first step to its last")
    periods = 1 if args.walk is not None else 10 if args.periods is None else args.periods
    try:
        from bipgait_ros.sim import report
        from bipgait_ros.sim.check import check_gait, check_walk
        from bipgait_ros.sim.controller import TrackingGains
        from bipgait_ros.sim.model import ModelSettings, SimSettingsError, build
        from bipgait_ros.sim.simulate import SimSettings
        settings = SimSettings(
            periods=periods,
            model=ModelSettings(timestep=args.timestep, solref=tuple(args.solref), cone=args.cone),
            gains=TrackingGains(kp=args.kp if len(args.kp) == 3 else args.kp[0],
                                kd=args.kd if len(args.kd) == 3 else args.kd[0],
                                trunk_kp=args.trunk_kp, trunk_kd=args.trunk_kd
                                ).scaled(args.gain_scale if len(args.gain_scale) == 3 else args.gain_scale[0]))
    except (ImportError, SimSettingsError) as exc:
        return fail(str(exc))
    if args.speed is not None and not args.speed > 0:
        return fail(f"--speed must be a positive number, got {args.speed}")
    try:
        robot = load_robot(args.robot or packaged_robot_file())
        options = gait_options_from(args)
        if args.walk is not None:
            from bipgait_ros.gait.walk import parse_plan
            plan = parse_plan(args.walk)
    except (OSError, RobotConfigError, ValueError) as exc:
        return fail(str(exc))
    biped = build(robot, settings.model)
    if args.walk is not None:
        planned = plan_walk_or_exit(plan, robot, options, WALK_MAX_SPEED_CHANGE,
                                    lambda message: print(f"bipgait simulate: {message}", file=sys.stderr))
        if isinstance(planned, int):
            return planned
        walk, solvers = planned
        run, metrics, extra = check_walk(walk, settings, biped, solvers.options.as_dict())
        extra["plan"] = [{"step": k, "speed": v} for k, v in plan]
        what = f"walk {args.walk} ({len(walk.steps)} steps, {walk.duration:.2f} s)"
    else:
        solver = GaitSolver(robot, options)
        seeds, _ = find_seed_table(robot.source_sha256, options, solver.nlp)  # as `bipgait solve`
        try:
            cycle = solve_and_verify(solver, args.speed, seeds=seeds).cycle
        except GaitFailure as exc:
            return fail(f"no verified gait: {exc}", EXIT_FOR_FAILURE.get(exc.reason, EXIT_FAILED))
        run, metrics, extra = check_gait(cycle, settings, biped, solver.options.as_dict())
        what = f"{args.speed} m/s"
    report.write_outputs(run, metrics, Path(args.out), extra, animation=not args.no_animation)
    tr, inv = metrics["tracking"], extra["inverse_dynamics"]
    if metrics["fell"]:
        fate = f"FELL at {metrics['fall_time_s']:.2f} s ({metrics['fall_reason']})"
    else:
        fate = f"walked {periods} periods" if args.walk is None else "walked it to the end"
    print(f"{what}: {fate}; speed {metrics['speed']['achieved_m_s']:.3f} m/s, max "
          f"tracking error {tr['max_abs_rad']:.3f} rad, slip {metrics['slip']['total_m']:.3f} m, "
          f"mid-swing scuffs {metrics['contact']['scuffs']['count']}; mj_inverse agrees to "
          f"{inv['max_abs_torque_error_Nm']:.1e} N m; wrote {args.out}")
    return EXIT_FAILED if metrics["fell"] else EXIT_OK


# --- registration ------------------------------------------------------------------
SUBCOMMANDS = [
    add_solve_parser,
    add_atlas_parser,
    add_seeds_parser,
    add_sweep_parser,
    add_walk_parser,
    add_request_parser,
    add_speed_parser,
    add_replay_parser,
    add_bag_parser,
    add_urdf_parser,
    add_animate_parser,
    add_simulate_parser,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bipgait",
        description="Optimal walking gaits of the BIP biped (Saidouni & Bessonnet 2003).")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add_parser in SUBCOMMANDS:
        add_parser(subparsers)
    return parser


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str] | None]:
    """``[..., '--ros-args', ...]`` -> (ours, rclpy's args incl. a program name)."""
    if "--ros-args" not in argv:
        return argv, None
    i = argv.index("--ros-args")
    return argv[:i], ["bipgait", *argv[i:]]


def single_threaded_linear_algebra() -> None:
    """One BLAS/OpenMP thread unless the user chose otherwise.

    IPOPT's sparse factorisations are small; on a shared 2-core machine extra threads
    only compete (measured: 95 -> 67 ms of IPOPT time per iteration). Must run before
    numpy or CasADi load their BLAS, hence here and not at import of the maths.
    """
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(name, "1")


def main(argv: list[str] | None = None) -> int:
    single_threaded_linear_algebra()
    ours, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
    args = build_parser().parse_args(ours)
    args.ros_args = ros_args
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
