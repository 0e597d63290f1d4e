"""Benchmark (issue 10): time from a ``~/set_speed`` call to the first streamed sample of the
new speed's first step, through a real node over loopback DDS. Not a test.

A node of its own (fresh cache and bag directories, ``--formulation``, default the
node's default options, "quality") streams ``--from`` m/s (GetGait, looped);
``~/set_speed --to`` is then called and timed to its answer and to the first
``~/joint_states`` sample stamped at or after the answer's ``start_stamp``. Repeated
``--repeats`` times (each later repetition first walks back to ``--from`` with
``~/set_speed``: a GetGait does not replace a walk): the first repetition gets the transition with nothing prewarmed
(the cycles from the node's GaitService; the walk worker, started with the node since
``walk_worker_at_start``, reads the transition from the packaged steps with the default
options and solves it with ``--formulation paper`` or ``--vary``); the later ones find it in the worker's cache, which is what a
transition prewarmed at start-up (``walk_prewarm_speeds``) gives.

    .venv/bin/python benchmarks/bench_walk_node.py --repeats 6 --json benchmarks/results/walk_node.json
    .venv/bin/python benchmarks/bench_walk_node.py --vary links.trunk.mass=72   # a changed robot file
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("ROS_DOMAIN_ID", "161")
from bench_node import call_spun, report, stamp_ns, walk_bench_node  # noqa: E402 - importing it confines DDS to loopback


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="v_from", type=float, default=0.4)
    ap.add_argument("--to", dest="v_to", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=6)
    ap.add_argument("--formulation", default="quality")
    ap.add_argument("--vary", action="append", default=[], metavar="FIELD=VALUE",
                    help="serve a changed robot file: the packaged one with this field (dotted path, as "
                    "`bipgait sweep --vary`) set to VALUE; repeatable. It has no packaged steps or seed table "
                    "of its own: its cycles start from the packaged robot's table, its steps are solved")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    from bipgait_interfaces.srv import GetGait, SetSpeed

    extra = ["-p", f"formulation:={args.formulation}"]
    if args.vary:
        from bipgait_ros.resources import packaged_robot_file
        from bipgait_ros.studies.variants import make_variants

        robot_file = Path(tempfile.mkdtemp(prefix="bench_walk_node_robot_")) / "robot.yaml"
        robot_file.write_text(make_variants(packaged_robot_file().read_text(), args.vary)[1][0].robot_text)
        extra += ["-p", f"robot_file:={robot_file}"]
    with walk_bench_node("bench_walk_node_", time.monotonic, extra) as (node, received, lock, _):
        runs, load = measure(args, node, received, lock, GetGait, SetSpeed)
    cached = [r["first_sample_s"] for r in runs[1:] if r["accepted"]]
    report({"from": args.v_from, "to": args.v_to, "formulation": args.formulation, "vary": args.vary,
            "runs": runs,
            "uncached_first_sample_s": runs[0].get("first_sample_s"),
            "cached_first_sample_median_s": statistics.median(cached) if cached else None},
           args.json, load, hide=("runs",))
    return 0


def measure(args, node, received, lock, GetGait, SetSpeed):
    """The repetitions: (runs, load averages seen)."""
    def call(srv_type, name, request, timeout=1800.0):
        return call_spun(node, srv_type, name, request, timeout, 0.005)

    def first_sample_from(stamp):
        while True:
            with lock:
                first = next((t for t, st in received if st >= stamp), None)
            if first is not None:
                return first
            time.sleep(0.005)

    runs = []
    load = [os.getloadavg()[0]]
    r = call(GetGait, "/bipgait/get_gait", GetGait.Request(speed=args.v_from))
    assert r.success, r.message
    for rep in range(args.repeats):
        if rep > 0:  # back to --from by the walk's own steps (a GetGait does not replace a walk)
            back = call(SetSpeed, "/bipgait/set_speed", SetSpeed.Request(speed=args.v_from))
            assert back.accepted, back.reason
            first_sample_from(stamp_ns(back.start_stamp))
        time.sleep(1.5)
        t0 = time.monotonic()
        s = call(SetSpeed, "/bipgait/set_speed", SetSpeed.Request(speed=args.v_to))
        t_answer = time.monotonic() - t0
        if not s.accepted:
            runs.append({"repeat": rep, "accepted": False, "reason": s.reason, "answer_s": t_answer})
            print(runs[-1], flush=True)
            continue
        first = first_sample_from(stamp_ns(s.start_stamp))
        runs.append({"repeat": rep, "accepted": True, "answer_s": t_answer, "first_sample_s": first - t0,
                     "start_step": s.start_step, "start_time": s.start_time,
                     "kinds": [p.kind for p in s.planned_steps if p.index >= s.start_step]})
        print(runs[-1], flush=True)
        load.append(os.getloadavg()[0])
    return runs, load


if __name__ == "__main__":
    raise SystemExit(main())
