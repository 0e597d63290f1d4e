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
    from bipgait_ros.gait.nlp import GaitOptions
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
    options = GaitOptions(knots_ds=args.knots_ds, knots_ss=args.knots_ss, max_iter=args.max_iter,
                          closure=args.closure, force_split=args.force_split)
    warm = None
    if args.warm_start:
        try:
            warm = read_solution(Path(args.warm_start) / "solution.json", robot.source_sha256, options)
        except SolutionFileError as exc:
            print(f"bipgait solve: cannot warm-start: {exc}", file=sys.stderr)
            return EXIT_USAGE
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
    try:
        write_solution(out / "solution.json", result.solution, robot.source_sha256)
        write_gait_json(out / "gait.json", result.cycle, result.solution)
        write_samples_csv(out / "samples.csv", result.cycle)
        write_plots(result.cycle, out)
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
    from bipgait_ros.gait.nlp import GaitOptions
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
    solver = GaitSolver(robot, GaitOptions(knots_ds=args.knots_ds, knots_ss=args.knots_ss))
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
        help="track the optimal gait at a speed in MuJoCo for N periods (closed loop)",
        description="Solve and verify the gait at --speed, check it with MuJoCo's inverse "
        "dynamics, then track it from its initial state with feedforward torques + joint PD "
        "(saturated at the torque limits; every contact live) for --periods periods. Writes "
        "sim.json (fell or not and when, speed, tracking errors, slip, contact timing, "
        "torques, energy, the inverse-dynamics agreement), joints.png, ground_forces.png and "
        "animation.gif into --out. Exit 0 if it walked all periods, 1 if it fell, 2 bad "
        "input, 4-6 no verified gait (as solve). See docs/SIMULATION.md.")
    p.add_argument("--speed", type=float, required=True, help="walking speed V, m/s")
    p.add_argument("--periods", type=int, default=10, help="gait periods (two steps each; default 10)")
    p.add_argument("--out", required=True, help="output directory (created if needed)")
    add_model_arguments(p)
    p.add_argument("--kp", type=_floats((1, 3)), default=DEFAULT_KP, metavar="KP[,KP,KP]",
                   help="joint stiffness N m/rad, one value or hip,knee,ankle (default "
                   + ",".join(f"{v:g}" for v in DEFAULT_KP) + ")")
    p.add_argument("--kd", type=_floats((1, 3)), default=DEFAULT_KD, metavar="KD[,KD,KD]",
                   help="joint damping N m s/rad, one value or hip,knee,ankle (default "
                   + ",".join(f"{v:g}" for v in DEFAULT_KD) + ")")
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

    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify
    from bipgait_ros.gait.solve import GaitSolver
    from bipgait_ros.model.robot import RobotConfigError, load_robot
    from bipgait_ros.service.settings import packaged_robot_file

    try:
        from bipgait_ros.sim import report
        from bipgait_ros.sim.controller import TrackingGains
        from bipgait_ros.sim.model import ModelSettings, SimSettingsError, build
        from bipgait_ros.sim.check import check_gait
        from bipgait_ros.sim.simulate import SimSettings
        settings = SimSettings(
            periods=args.periods,
            model=ModelSettings(timestep=args.timestep, solref=tuple(args.solref), cone=args.cone),
            gains=TrackingGains(kp=args.kp if len(args.kp) == 3 else args.kp[0],
                                kd=args.kd if len(args.kd) == 3 else args.kd[0],
                                trunk_kp=args.trunk_kp, trunk_kd=args.trunk_kd))
    except ImportError as exc:
        print(f"bipgait simulate: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except SimSettingsError as exc:
        print(f"bipgait simulate: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if not (args.speed > 0):
        print(f"bipgait simulate: --speed must be a positive number, got {args.speed}",
              file=sys.stderr)
        return EXIT_USAGE
    try:
        robot = load_robot(args.robot or packaged_robot_file())
    except (OSError, RobotConfigError) as exc:
        print(f"bipgait simulate: cannot load the robot file: {exc}", file=sys.stderr)
        return EXIT_USAGE
    solver = GaitSolver(robot, GaitOptions(knots_ds=args.knots_ds, knots_ss=args.knots_ss))
    try:
        cycle = solve_and_verify(solver, args.speed).cycle
    except GaitFailure as exc:
        print(f"bipgait simulate: no verified gait: {exc}", file=sys.stderr)
        return EXIT_FOR_FAILURE.get(exc.reason, EXIT_FAILED)
    run, metrics, extra = check_gait(cycle, settings, build(robot, settings.model),
                                     solver.options.as_dict())
    report.write_outputs(run, metrics, Path(args.out), extra, animation=not args.no_animation)
    tr, inv = metrics["tracking"], extra["inverse_dynamics"]
    fate = (f"FELL at {metrics['fall_time_s']:.2f} s (period {metrics['fall_period']:.2f}: "
            f"{metrics['fall_reason']})" if metrics["fell"] else f"walked {args.periods} periods")
    print(f"{args.speed} m/s: {fate}; speed {metrics['speed']['achieved_m_s']:.3f} m/s, max "
          f"tracking error {tr['max_abs_rad']:.3f} rad, slip {metrics['slip']['total_m']:.3f} m, "
          f"mid-swing scuffs {metrics['contact']['scuffs']['count']}; mj_inverse agrees to "
          f"{inv['max_abs_torque_error_Nm']:.1e} N m; wrote {args.out}")
    return EXIT_FAILED if metrics["fell"] else EXIT_OK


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


# --- registration ------------------------------------------------------------------
SUBCOMMANDS = [
    add_solve_parser,
    add_atlas_parser,
    add_request_parser,
    add_replay_parser,
    add_simulate_parser,
    add_bag_parser,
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
