"""The ``bipgait`` command line.

Each subcommand is two functions: ``add_<name>_parser(subparsers)`` declares its
arguments and sets ``handler``; the handler takes the parsed arguments and returns the
exit code. To add one, write both and list the ``add_`` function in ``SUBCOMMANDS``.
Subcommands that talk to ROS import rclpy inside their handler only, so that the others
run where ROS is not installed.

Exit codes: 0 done, 1 the request was answered but failed (e.g. an invalid speed),
2 bad command line, 3 no answer from ROS (service missing or timed out).
"""
from __future__ import annotations

import argparse
import sys

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_NO_ANSWER = 3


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
    p.add_argument("--timeout", type=float, default=30.0,
                   help="seconds to wait for the service and its answer (default 30)")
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


# --- registration ------------------------------------------------------------------
SUBCOMMANDS = [
    add_request_parser,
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


def main(argv: list[str] | None = None) -> int:
    ours, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
    args = build_parser().parse_args(ours)
    args.ros_args = ros_args
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
