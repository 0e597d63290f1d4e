"""Issue 10's scenario through a real node, as far as the library solves it: a node
streaming ``--start`` m/s (GetGait) commanded through ``~/set_speed`` to each speed of
``--speeds`` in turn. Not a test: every new transition is a bounded-step solve (tens of
seconds to minutes here); run with ``nice``.

Per command: the answer (accepted or not, why, the steps planned), seconds to the answer
and to the first streamed sample of its first step. Over the whole stream: stamps
strictly increasing, the largest joint position / velocity jump between consecutive
samples over what the streamed velocities and the steps' accelerations allow, base x
continuity; then ``~/stop_stream`` and the walk's bag compared with what was streamed.

    nice -n 10 .venv/bin/python benchmarks/walk_scenario.py --speeds 0.8,1.3,0.4 \\
        --json benchmarks/results/walk_scenario.json
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("ROS_DOMAIN_ID", "162")
from bench_node import REPO, VENV_BIN, call_spun, stamp_ns  # noqa: E402 - importing it confines DDS to loopback


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", type=float, default=0.4)
    ap.add_argument("--speeds", default="0.8,1.3,0.4")
    ap.add_argument("--formulation", default="paper")
    ap.add_argument("--steps-after", type=int, default=3, help="steps streamed after each change")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    speeds = [float(v) for v in args.speeds.split(",")]

    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from bipgait_interfaces.srv import GetGait, SetSpeed

    work = Path(tempfile.mkdtemp(prefix="walk_scenario_"))
    log = open(work / "node.log", "wb")
    node_proc = subprocess.Popen(
        [str(VENV_BIN / "bipgait_node"), "--ros-args", "--params-file", str(REPO / "config" / "bipgait_node.yaml"),
         "-p", f"cache_dir:={work / 'cache'}", "-p", f"bag_dir:={work / 'bags'}",
         "-p", f"formulation:={args.formulation}", "-p", "walk_solve_timeout_s:=3600.0"],
        stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = Node("walk_scenario")
    js, lock = [], threading.Lock()

    def got(msg):
        with lock:
            js.append((time.monotonic(), msg))

    node.create_subscription(JointState, "/bipgait/joint_states", got,
                             QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()

    def call(srv_type, name, request, timeout=3600.0):
        return call_spun(node, srv_type, name, request, timeout, 0.01)

    commands, started = [], time.monotonic()
    try:
        r = call(GetGait, "/bipgait/get_gait", GetGait.Request(speed=args.start))
        assert r.success, r.message
        time.sleep(2.0)
        for v in speeds:
            t0 = time.monotonic()
            s = call(SetSpeed, "/bipgait/set_speed", SetSpeed.Request(speed=v))
            row = {"speed": v, "accepted": s.accepted, "reason": s.reason, "answer_s": time.monotonic() - t0,
                   "load": os.getloadavg()[0],
                   "planned": [(p.index, p.kind, p.from_speed, p.to_speed, round(p.duration, 4))
                               for p in s.planned_steps]}
            if s.accepted:
                start = stamp_ns(s.start_stamp)
                later = [p for p in s.planned_steps if p.index >= s.start_step]
                wait_s = sum(p.duration for p in later) + args.steps_after * later[-1].duration
                end = start + int(wait_s * 1e9)
                while True:
                    with lock:
                        first = next((t for t, m in js if stamp_ns(m.header.stamp) >= start), None)
                        last = stamp_ns(js[-1][1].header.stamp)
                    if first is not None and last >= end:
                        break
                    time.sleep(0.02)
                row["first_sample_s"] = first - t0
                row["start_step"] = s.start_step
            commands.append(row)
            print(json.dumps(row), flush=True)
        call(Trigger, "/bipgait/stop_stream", Trigger.Request())
        # the node writes the whole walk as one bag: for a 50-minute walk (6496 steps)
        # that took more than 4 minutes and 1 GB here
        deadline = time.monotonic() + 1800
        while not list((work / "bags").glob("walk_*")) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.try_shutdown()
        node_proc.send_signal(signal.SIGINT)
        node_proc.wait(timeout=1800)  # it finishes writing the walk's bag first

    msgs = [m for _, m in js]
    stamps = np.array([stamp_ns(m.header.stamp) for m in msgs])
    pos, vel = (np.array([getattr(m, f) for m in msgs]) for f in ("position", "velocity"))
    h = np.diff(stamps)[:, None] * 1e-9
    # the worst position jump in units of what the neighbouring velocities allow (|v| h),
    # and the largest velocity change per sample (rad/s), over the whole stream
    dpos = np.abs(np.diff(pos, axis=0)) / np.maximum(h * np.maximum(np.abs(vel[1:]), np.abs(vel[:-1])), 1e-9)
    bags = sorted((work / "bags").glob("walk_*"))
    equal = None
    if bags:
        with AnyReader([bags[-1]]) as reader:
            conns = [c for c in reader.connections if c.topic == "/bipgait/joint_states"]
            recorded = {ts: np.array(reader.deserialize(raw, c.msgtype).position)
                        for c, ts, raw in reader.messages(connections=conns)}
        common = [k for k, s in enumerate(stamps) if int(s) in recorded]
        equal = {"streamed": len(stamps), "in_bag": len(common),
                 "max_abs_diff": float(max(np.abs(recorded[int(stamps[k])] - pos[k]).max() for k in common))}
    result = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared)", "formulation": args.formulation,
        "start": args.start, "commands": commands, "duration_s": time.monotonic() - started,
        "stream": {"samples": len(stamps), "stamps_strictly_increasing": bool(np.all(np.diff(stamps) > 0)),
                   "max_gap_ms": float(np.diff(stamps).max() * 1e-6),
                   "max_position_jump_over_velocity_allowance": float(dpos.max()),
                   "max_velocity_jump_rad_s": float(np.abs(np.diff(vel, axis=0)).max())},
        "bag": str(bags[-1]) if bags else None, "bag_vs_stream": equal, "work_dir": str(work),
    }
    print(json.dumps({k: v for k, v in result.items() if k != "commands"}, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
