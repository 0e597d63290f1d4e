"""Closed-loop tables of docs/SIMULATION.md: does each served gait walk in MuJoCo?

One command writes both tables (JSON rows and a Markdown table each) into --out:

* ``atlas``: every speed of --speeds (default the atlas's 0.2-1.6 m/s), solved cold
  with the default options as ``bipgait simulate`` does, tracked for --periods periods
  with the default controller and model: walks or falls (when), speed, tracking errors,
  slip, mid-swing scuffs, saturation, and the mj_inverse agreement of the gait.
* ``robustness``: at --robustness-speeds (default 0.4 and 1.3 m/s), one setting varied
  at a time around the defaults: Kp scaled x0.25 .. x4 (Kd scaled by the square root,
  keeping the damping ratio), the time step, the contact time constant (solref), the
  friction cone.

    .venv/bin/python benchmarks/bench_sim.py --out docs/results/sim            # both
    .venv/bin/python benchmarks/bench_sim.py --only robustness --trunk-kp 2000 ...

Figures depend on the gait formulation (GaitOptions defaults) at the time of the run;
each file records the options, the date and the machine load.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bipgait_ros.gait.atlas import parse_speeds  # noqa: E402
from bipgait_ros.gait.nlp import GaitOptions  # noqa: E402
from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify  # noqa: E402
from bipgait_ros.gait.solve import GaitSolver  # noqa: E402
from bipgait_ros.model.robot import load_robot  # noqa: E402
from bipgait_ros.sim.check import check_gait  # noqa: E402
from bipgait_ros.sim.controller import DEFAULT_TRUNK, TrackingGains  # noqa: E402
from bipgait_ros.sim.simulate import SimSettings  # noqa: E402

KP_SCALES = (0.25, 0.5, 1.0, 2.0, 4.0)
TIMESTEPS = (0.00025, 0.0005, 0.001)
TIMECONSTS = (0.005, 0.01, 0.02, 0.04)
CONES = ("pyramidal", "elliptic")


def row_of(metrics: dict, extra: dict, settings: SimSettings) -> dict:
    tr, c = metrics["tracking"], metrics["contact"]
    return {
        "walked": not metrics["fell"],
        "fall_time_s": metrics["fall_time_s"],
        "fall_period": metrics["fall_period"],
        "fall_reason": metrics["fall_reason"],
        "periods_walked": metrics["periods_walked"],
        "speed_achieved_m_s": metrics["speed"]["achieved_m_s"],
        "speed_ratio": metrics["speed"]["ratio"],
        "max_tracking_error_rad": tr["max_abs_rad"],
        "rms_tracking_error_rad": tr["rms_rad"],
        "trunk_pitch_error_rad": tr["trunk_pitch_max_abs_rad"],
        "slip_m": metrics["slip"]["total_m"],
        "scuffs": c["scuffs"]["count"],
        "first_scuff_s": c["scuffs"]["first_s"],
        "max_scuff_impulse_Ns": c["scuffs"]["max_impulse_Ns"],
        "saturated_steps": metrics["torque"]["saturated_steps"],
        "ds_share_sim": c["double_support_share"]["simulated"],
        "ds_share_ref": c["double_support_share"]["reference"],
        "inverse_max_abs_error_Nm": extra["inverse_dynamics"]["max_abs_torque_error_Nm"],
        "gait": extra["gait"],
        "settings": settings.as_dict(),
        "wall_time_s": metrics["wall_time_s"],
    }


def fate(row: dict, periods: int) -> str:
    if row["walked"]:
        return f"walks {periods}"
    return f"falls at {row['fall_time_s']:.2f} s (period {row['fall_period']:.1f})"


def solve_cold(solver: GaitSolver, speed: float):
    try:
        return solve_and_verify(solver, speed).cycle, ""
    except GaitFailure as exc:
        return None, f"{exc.reason}: {exc}"


def base_settings(args) -> SimSettings:
    return SimSettings(periods=args.periods, gains=TrackingGains(
        trunk_kp=args.trunk_kp, trunk_kd=args.trunk_kd))


def variants(base: SimSettings):
    """(group, label, settings): one setting changed at a time."""
    g, m = base.gains, base.model
    for s in KP_SCALES:
        gains = replace(g, kp=tuple(k * s for k in g.kp), kd=tuple(k * math.sqrt(s) for k in g.kd))
        yield "Kp", f"x{s:g} (hip/knee {gains.kp[0]:g}, ankle {gains.kp[2]:g})", replace(base, gains=gains)
    for dt in TIMESTEPS:
        yield "timestep", f"{dt * 1e3:g} ms", replace(base, model=replace(m, timestep=dt))
    for tc in TIMECONSTS:
        yield "contact", f"solref {tc:g} s", replace(base, model=replace(m, solref=(tc, m.solref[1])))
    for cone in CONES:
        yield "cone", cone, replace(base, model=replace(m, cone=cone))


def md_table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def stamp() -> dict:
    return {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
            "load_1min": os.getloadavg()[0], "cpus": os.cpu_count()}


def gaits(solver: GaitSolver, speeds: str, table: str, rows: list, lines: list, columns: int):
    """(speed, cycle) of each speed that solves; a failure becomes a row (and a line of
    the table) of its own."""
    for v in parse_speeds(speeds):
        cycle, failure = solve_cold(solver, v)
        if cycle is None:
            print(f"{table} {v}: {failure}", file=sys.stderr)
            rows.append({"speed": v, "failure": failure})
            lines.append([f"{v:.1f}", "no verified gait: " + failure.split(":")[0]]
                         + [""] * (columns - 2))
        else:
            yield v, cycle


def write_table(out: Path, name: str, doc: dict, header: list[str], lines: list[list[str]]) -> None:
    (out / f"{name}.json").write_text(json.dumps({**stamp(), **doc}, indent=2) + "\n")
    (out / f"{name}.md").write_text(md_table(header, lines))


def run_atlas(args, solver, out: Path) -> None:
    rows, lines = [], []
    settings = base_settings(args)
    for v, cycle in gaits(solver, args.speeds, "atlas", rows, lines, 9):
        _, metrics, extra = check_gait(cycle, settings, gait_options=solver.options.as_dict())
        r = {"speed": v, **row_of(metrics, extra, settings)}
        rows.append(r)
        lines.append([f"{v:.1f}", fate(r, args.periods), f"{r['speed_achieved_m_s']:.3f}",
                      f"{r['max_tracking_error_rad']:.3f}", f"{r['rms_tracking_error_rad']:.4f}",
                      f"{r['slip_m']:.3f}", f"{r['scuffs']} ({r['max_scuff_impulse_Ns']:.1f})",
                      f"{100 * r['ds_share_ref']:.1f} / {100 * r['ds_share_sim']:.1f}",
                      f"{r['inverse_max_abs_error_Nm']:.1e}"])
        print(f"atlas {v}: {lines[-1]}", file=sys.stderr, flush=True)
    write_table(out, "atlas_sim", {"periods": args.periods, "gait_options": solver.options.as_dict(),
                                   "settings": settings.as_dict(), "rows": rows},
                ["V (m/s)", f"N = {args.periods} periods", "speed (m/s)", "max err (rad)",
                 "RMS err (rad)", "slip (m)", "mid-swing scuffs (max N s)", "DS % ref / sim",
                 "mj_inverse (N m)"], lines)


def run_robustness(args, solver, out: Path) -> None:
    rows, lines = [], []
    base = base_settings(args)
    for v, cycle in gaits(solver, args.robustness_speeds, "robustness", rows, lines, 8):
        for group, label, settings in variants(base):
            _, metrics, extra = check_gait(cycle, settings, gait_options=solver.options.as_dict())
            r = {"speed": v, "group": group, "variant": label, **row_of(metrics, extra, settings)}
            rows.append(r)
            lines.append([f"{v:.1f}", group, label, fate(r, args.periods),
                          f"{r['max_tracking_error_rad']:.3f}", f"{r['slip_m']:.3f}",
                          f"{r['scuffs']} ({r['max_scuff_impulse_Ns']:.1f})",
                          f"{r['saturated_steps']}"])
            print(f"robustness {v}: {lines[-1]}", file=sys.stderr, flush=True)
    write_table(out, "robustness_sim", {"periods": args.periods,
                                        "gait_options": solver.options.as_dict(),
                                        "base_settings": base.as_dict(), "rows": rows},
                ["V (m/s)", "varied", "value", f"N = {args.periods} periods", "max err (rad)",
                 "slip (m)", "mid-swing scuffs (max N s)", "saturated steps"], lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="docs/results/sim", help="output folder")
    p.add_argument("--only", choices=("atlas", "robustness"), help="one table only")
    p.add_argument("--speeds", default="0.2:1.6:0.1", help="atlas speeds (START:STOP:STEP or list)")
    p.add_argument("--robustness-speeds", default="0.4,1.3")
    p.add_argument("--periods", type=int, default=10)
    p.add_argument("--trunk-kp", type=float, default=DEFAULT_TRUNK[0],
                   help=f"trunk correction (default {DEFAULT_TRUNK[0]:g}, the controller's)")
    p.add_argument("--trunk-kd", type=float, default=DEFAULT_TRUNK[1])
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    solver = GaitSolver(load_robot(), GaitOptions())
    t0 = time.perf_counter()
    if args.only in (None, "robustness"):
        run_robustness(args, solver, out)
    if args.only in (None, "atlas"):
        run_atlas(args, solver, out)
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
