"""The ``bipgait`` command line.

Each subcommand is two functions: ``add_<name>_parser(subparsers)`` declares its
arguments and sets ``handler``; the handler takes the parsed arguments and returns the
exit code. To add one, write both and list the ``add_`` function in ``SUBCOMMANDS``.
Subcommands that talk to ROS import rclpy inside their handler only, so that the others
run where ROS is not installed.

Exit codes: 0 done, 1 the request was answered but failed (e.g. an invalid speed),
2 bad command line or out-of-range input, 3 no answer from ROS (service missing or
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


# --- bipgait solve -----------------------------------------------------------------
def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """--knots-ds, --knots-ss, --robot: what defines the NLP, shared by solve and atlas."""
    from bipgait_ros.service.settings import ServiceSettings

    defaults = ServiceSettings()
    p.add_argument("--knots-ds", type=int, default=defaults.knots_ds,
                   help=f"spline knots in double support (default {defaults.knots_ds})")
    p.add_argument("--knots-ss", type=int, default=defaults.knots_ss,
                   help=f"spline knots in single support (default {defaults.knots_ss})")
    p.add_argument("--robot", help="robot file (default: the packaged config/bip.yaml)")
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
        "gait.json, samples.csv and solution.json into --out. Exit 0 on a verified "
        "optimum; otherwise a message naming the reason and a non-zero exit "
        "(2 out of range, 4 infeasible, 5 solver failure, 6 verification failed).")
    p.add_argument("--speed", type=float, required=True, help="walking speed V, m/s")
    p.add_argument("--out", required=True, help="output directory (created if needed)")
    add_model_arguments(p)
    p.add_argument("--warm-start", metavar="DIR0", help="an earlier output directory to start from")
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
    p.add_argument("--solver", choices=("ipopt", "slsqp"), default="ipopt",
                   help="IPOPT (default) or SciPy's SLSQP on the same NLP")
    p.add_argument("--multistart", action="store_true",
                   help="cold-solve from a grid of guesses (step length x DS share) in parallel "
                   "processes, keep the best verified optimum, report the spread in gait.json")
    p.set_defaults(handler=run_solve)
    return p


def run_solve(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bipgait_ros.export.files import (SolutionFileError, read_solution, write_gait_json,
                                          write_samples_csv, write_solution)
    from bipgait_ros.export.plots import write_plots
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify
    from bipgait_ros.gait.slsqp import SlsqpSolver
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import RobotConfigError, load_robot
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
    try:
        robot = load_robot(args.robot or packaged_robot_file())
    except (OSError, RobotConfigError) as exc:
        print(f"bipgait solve: cannot load the robot file: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        options = gait_options_from(args, max_iter=args.max_iter, closure=args.closure,
                                    force_split=args.force_split)
    except ValueError as exc:
        return fail("out_of_range", str(exc))
    warm = None
    if args.warm_start:
        try:
            warm = read_solution(Path(args.warm_start) / "solution.json", robot.source_sha256, options)
        except SolutionFileError as exc:
            print(f"bipgait solve: cannot warm-start: {exc}", file=sys.stderr)
            return EXIT_USAGE
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.multistart:
        from bipgait_ros.gait.multistart import guess_grid, multistart, spread

        robot_file = args.robot or packaged_robot_file()
        print(f"multi-start at {speed} m/s over {len(guess_grid())} cold guesses", file=sys.stderr)
        result, rows = multistart(robot_file, options, speed, guess_grid())
        if result is None:
            return fail("solver_failure", "no start of the multi-start gave a verified optimum: "
                        + "; ".join(r["failure"] for r in rows))
        result.solution.notes["multistart"] = {"spread": spread(rows), "starts": rows}
    else:
        solver = (SlsqpSolver if args.solver == "slsqp" else GaitSolver)(robot, options)
        print(f"model set-up {solver.setup_time_s:.2f} s; solving {speed} m/s "
              f"({'warm from ' + args.warm_start if warm else 'cold start'})", file=sys.stderr)
        try:
            result = solve_and_verify(solver, speed, warm_start=warm)
        except GaitFailure as exc:
            if exc.cycle is not None:  # solved but not verified: keep the evidence, apart
                write_gait_json(out / REJECTED_FILE, exc.cycle, exc.solution)
            return fail(exc.reason, str(exc))
    write_solution(out / "solution.json", result.solution, robot.source_sha256)
    write_gait_json(out / "gait.json", result.cycle, result.solution)
    write_samples_csv(out / "samples.csv", result.cycle)
    write_plots(result.cycle, out)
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
    p.add_argument("--speeds", required=True, help="START:STOP:STEP (inclusive) or a comma list, m/s")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--start-speed", type=float, default=0.8,
                   help="where the sweep starts cold (default 0.8 m/s, the nearest listed speed)")
    add_model_arguments(p)
    p.set_defaults(handler=run_atlas)
    return p


def run_atlas(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from bipgait_ros.export.plots import write_atlas_plot
    from bipgait_ros.gait.atlas import parse_speeds, sweep
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import load_robot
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
    atlas = sweep(solver, speeds, args.start_speed, log=lambda m: print(m, file=sys.stderr))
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
    from bipgait_ros.export.bag import bag_files

    try:
        bag_files(args.bag)
    except (OSError, ValueError) as exc:
        print(f"bipgait replay: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if not (args.rate > 0):
        print("bipgait replay: --rate must be positive", file=sys.stderr)
        return EXIT_USAGE
    from bipgait_ros.ros.replay import run

    return run(args.bag, rate=args.rate, loop=args.loop, delay_s=args.delay, args=args.ros_args)


# --- registration ------------------------------------------------------------------
SUBCOMMANDS = [
    add_solve_parser,
    add_atlas_parser,
    add_request_parser,
    add_replay_parser,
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
