"""Closed-loop tables of docs/SIMULATION.md: does each served gait walk in MuJoCo?

One command writes both tables (JSON rows and a Markdown table each) into --out:

* ``atlas``: every speed of --speeds (default the atlas's 0.2-1.6 m/s) in two
  formulations, measured in one run: the gait-quality defaults (GaitOptions()), whose
  gaits are the packaged seed table's optima, each re-solved from its table entry (0-1
  IPOPT iterations) and re-verified on the 1 kHz grid as any served gait; and the
  paper's formulation (GaitOptions.paper()), solved as ``bipgait atlas`` does (cold at
  --start-speed, then warm starts outward, cold retries). Each gait is tracked for
  --periods periods with the default controller and model: walks or falls (when),
  speed, tracking errors, slip, mid-swing scuffs, double support, peak normal force,
  saturation, and the mj_inverse agreement of the gait.
* ``robustness``: at --robustness-speeds (default 0.4 and 1.3 m/s), defaults only, one
  setting varied at a time around the defaults: Kp scaled for all joints on a grid
  fine enough to show where the walking range ends (Kd scaled by the square root,
  keeping each joint's damping ratio), the ankle's gain alone, hip and knee alone, the time step, the
  contact time constant (solref), the friction cone, and the two ends of the gain
  window with each of those settings.

    .venv/bin/python benchmarks/bench_sim.py --out docs/results/sim            # both
    .venv/bin/python benchmarks/bench_sim.py --only robustness --trunk-kp 2000 ...

Each file records the options, the date and the machine load.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bipgait_ros.gait.atlas import parse_speeds, sweep  # noqa: E402
from bipgait_ros.gait.nlp import GaitOptions  # noqa: E402
from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify  # noqa: E402
from bipgait_ros.gait.seeds import find_seed_table  # noqa: E402
from bipgait_ros.gait.solve import GaitSolver  # noqa: E402
from bipgait_ros.model.robot import load_robot  # noqa: E402
from bipgait_ros.sim.check import check_gait  # noqa: E402
from bipgait_ros.sim.controller import DEFAULT_TRUNK, TrackingGains  # noqa: E402
from bipgait_ros.sim.simulate import SimSettings  # noqa: E402

KP_SCALES = (0.5, 0.6, 0.7, 0.8, 1.0, 1.4, 2.0, 2.8, 3.2, 3.4, 4.0, 5.6)
ANKLE_SCALES = (0.5, 2.0, 4.0)
HIP_KNEE_SCALES = (0.5, 4.0, 5.6)
EDGE_SCALES = (0.7, 0.8, 2.8)
"""The lowest and highest Kp scales that walk at both 0.4 and 1.3 m/s at the default
settings (x0.7, x2.8; measured 2026-12-17), and x0.8, tried with every other setting."""
TIMESTEPS = (0.00025, 0.0005, 0.001)
TIMECONSTS = (0.005, 0.01, 0.02, 0.04)
CONES = ("pyramidal", "elliptic")
FORMULATIONS = ("defaults", "paper")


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
        "saturated_share": metrics["torque"]["saturated_share"],
        "ds_share_sim": c["double_support_share"]["simulated"],
        "ds_share_ref": c["double_support_share"]["reference"],
        "peak_normal_ratio_sim": c["peak_normal_force_ratio"]["simulated"],
        "peak_normal_ratio_ref": c["peak_normal_force_ratio"]["reference"],
        "inverse_max_abs_error_Nm": extra["inverse_dynamics"]["max_abs_torque_error_Nm"],
        "gait": extra["gait"],
        "settings": settings.as_dict(),
        "wall_time_s": metrics["wall_time_s"],
    }


def fate(row: dict, periods: int) -> str:
    if row["walked"]:
        return f"walks {periods}"
    return f"falls at {row['fall_time_s']:.2f} s (period {row['fall_period']:.1f})"


def base_settings(args) -> SimSettings:
    return SimSettings(periods=args.periods, gains=TrackingGains(
        trunk_kp=args.trunk_kp, trunk_kd=args.trunk_kd))


def variants(base: SimSettings):
    """(group, label, settings): one setting changed at a time."""
    g, m = base.gains, base.model
    for s in KP_SCALES:
        gains = g.scaled(s)
        yield "Kp", f"x{s:g} (hip/knee {gains.kp[0]:g}, ankle {gains.kp[2]:g})", replace(base, gains=gains)
    for s in ANKLE_SCALES:
        gains = g.scaled((1.0, 1.0, s))
        yield "ankle Kp", f"x{s:g} (ankle {gains.kp[2]:g})", replace(base, gains=gains)
    for s in HIP_KNEE_SCALES:
        gains = g.scaled((s, s, 1.0))
        yield "hip/knee Kp", f"x{s:g} (hip/knee {gains.kp[0]:g})", replace(base, gains=gains)
    for dt in TIMESTEPS:
        yield "timestep", f"{dt * 1e3:g} ms", replace(base, model=replace(m, timestep=dt))
    for tc in TIMECONSTS:
        yield "contact", f"solref {tc:g} s", replace(base, model=replace(m, solref=(tc, m.solref[1])))
    for cone in CONES:
        yield "cone", cone, replace(base, model=replace(m, cone=cone))
    # the ends of the gain window shared by 0.4 and 1.3 m/s, with each other setting
    others = [(f"{dt * 1e3:g} ms", replace(m, timestep=dt)) for dt in TIMESTEPS if dt != m.timestep]
    others += [(f"solref {tc:g} s", replace(m, solref=(tc, m.solref[1]))) for tc in TIMECONSTS if tc != m.solref[0]]
    others += [(cone, replace(m, cone=cone)) for cone in CONES if cone != m.cone]
    for s in EDGE_SCALES:
        for label, model in others:
            yield "Kp and setting", f"x{s:g}, {label}", replace(base, gains=g.scaled(s), model=model)


def md_table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def stamp() -> dict:
    return {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
            "load_1min": os.getloadavg()[0], "cpus": os.cpu_count()}


def seeded_gaits(solver: GaitSolver, speeds: list[float], log) -> dict:
    """speed -> (GaitResult or None, failure): the seed table's optimum at each speed,
    re-solved from its entry and re-verified (solve_and_verify); a speed the table does
    not span, or whose entry does not re-verify, is solved cold."""
    table, note = find_seed_table(solver.robot.source_sha256, solver.options, solver.nlp)
    log(f"defaults: {note}")
    out = {}
    for v in speeds:
        try:
            out[v] = solve_and_verify(solver, v, seeds=table), ""
        except GaitFailure as exc:
            out[v] = None, f"{exc.reason}: {exc}"
        r = out[v][0]
        log(f"defaults {v}: " + (f"verified, {r.solution.report.iterations} iterations from the "
                                 f"{r.solution.initial_guess}" if r else out[v][1]))
    return out


def swept_gaits(solver: GaitSolver, speeds: list[float], start_speed: float, log) -> dict:
    """speed -> (GaitResult or None, failure), as ``bipgait atlas`` solves them."""
    atlas = sweep(solver, speeds, start_speed, log=lambda m: log(f"paper {m}"))
    return {e.speed: (e.result, e.failure) for e in atlas.entries}


def gait_row(result, failure: str) -> dict:
    if result is None:
        return {"failure": failure}
    s = result.solution
    return {"initial_guess": s.initial_guess, "iterations": s.report.iterations,
            "solve_time_s": s.report.solve_time_s, "verified": result.cycle.verification["passed"]}


def write_table(out: Path, name: str, doc: dict, header: list[str], lines: list[list[str]]) -> None:
    (out / f"{name}.json").write_text(json.dumps({**stamp(), **doc}, indent=2) + "\n")
    (out / f"{name}.md").write_text(md_table(header, lines))


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def run_atlas(args, robot, out: Path) -> None:
    speeds = parse_speeds(args.speeds)
    settings = base_settings(args)
    solvers = {"defaults": GaitSolver(robot, GaitOptions()), "paper": GaitSolver(robot, GaitOptions.paper())}
    started = stamp()
    gaits = {"defaults": seeded_gaits(solvers["defaults"], speeds, log),
             "paper": swept_gaits(solvers["paper"], speeds, args.start_speed, log)}
    rows, lines = [], []
    for v in speeds:
        for name in FORMULATIONS:
            result, failure = gaits[name].get(v, (None, "not reached by the sweep"))
            row = {"speed": v, "formulation": name, "solve": gait_row(result, failure)}
            if result is None:
                rows.append(row | {"failure": failure})
                lines.append([f"{v:.1f}", name, "no verified gait: " + failure.split(":")[0]] + [""] * 8)
                continue
            _, metrics, extra = check_gait(result.cycle, settings, gait_options=solvers[name].options.as_dict())
            r = row | row_of(metrics, extra, settings)
            rows.append(r)
            lines.append([f"{v:.1f}", name, fate(r, args.periods), f"{r['speed_achieved_m_s']:.3f}",
                          f"{r['max_tracking_error_rad']:.3f}", f"{r['rms_tracking_error_rad']:.4f}",
                          f"{r['slip_m']:.3f}", f"{r['scuffs']} ({r['max_scuff_impulse_Ns']:.1f})",
                          f"{100 * r['ds_share_ref']:.1f} / {100 * r['ds_share_sim']:.1f}",
                          f"{r['peak_normal_ratio_ref']:.2f} / {r['peak_normal_ratio_sim']:.2f}",
                          f"{r['inverse_max_abs_error_Nm']:.1e}"])
            log(f"atlas {v} {name}: {lines[-1]}")
    write_table(out, "atlas_sim", {"started": started, "periods": args.periods,
                                   "gait_options": {k: s.options.as_dict() for k, s in solvers.items()},
                                   "settings": settings.as_dict(), "rows": rows},
                ["V (m/s)", "formulation", f"N = {args.periods} periods", "speed (m/s)", "max err (rad)",
                 "RMS err (rad)", "slip (m)", "mid-swing scuffs (max N s)", "DS % ref / sim",
                 "peak normal force / weight, ref / sim", "mj_inverse (N m)"], lines)


def run_robustness(args, robot, out: Path) -> None:
    rows, lines = [], []
    base = base_settings(args)
    solver = GaitSolver(robot, GaitOptions())
    started = stamp()
    for v, (result, failure) in seeded_gaits(solver, parse_speeds(args.robustness_speeds), log).items():
        if result is None:
            rows.append({"speed": v, "failure": failure})
            lines.append([f"{v:.1f}", "", "", "no verified gait: " + failure.split(":")[0]] + [""] * 5)
            continue
        for group, label, settings in variants(base):
            _, metrics, extra = check_gait(result.cycle, settings, gait_options=solver.options.as_dict())
            r = {"speed": v, "group": group, "variant": label, **row_of(metrics, extra, settings)}
            rows.append(r)
            lines.append([f"{v:.1f}", group, label, fate(r, args.periods),
                          f"{r['max_tracking_error_rad']:.3f}", f"{r['trunk_pitch_error_rad']:.3f}",
                          f"{r['slip_m']:.3f}", f"{r['scuffs']} ({r['max_scuff_impulse_Ns']:.1f})",
                          f"{r['saturated_steps']}"])
            log(f"robustness {v}: {lines[-1]}")
    write_table(out, "robustness_sim", {"started": started, "periods": args.periods,
                                        "gait_options": solver.options.as_dict(),
                                        "base_settings": base.as_dict(), "rows": rows},
                ["V (m/s)", "varied", "value", f"N = {args.periods} periods", "max err (rad)",
                 "trunk pitch err (rad)", "slip (m)", "mid-swing scuffs (max N s)", "saturated steps"], lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="docs/results/sim", help="output folder")
    p.add_argument("--only", choices=("atlas", "robustness"), help="one table only")
    p.add_argument("--speeds", default="0.2:1.6:0.1", help="atlas speeds (START:STOP:STEP or list)")
    p.add_argument("--start-speed", type=float, default=0.8,
                   help="where the paper formulation's sweep starts cold (default 0.8, as bipgait atlas)")
    p.add_argument("--robustness-speeds", default="0.4,1.3")
    p.add_argument("--periods", type=int, default=10)
    p.add_argument("--trunk-kp", type=float, default=DEFAULT_TRUNK[0],
                   help=f"trunk correction (default {DEFAULT_TRUNK[0]:g}, the controller's)")
    p.add_argument("--trunk-kd", type=float, default=DEFAULT_TRUNK[1])
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot()
    t0 = time.perf_counter()
    if args.only in (None, "robustness"):
        run_robustness(args, robot, out)
    if args.only in (None, "atlas"):
        run_atlas(args, robot, out)
    log(f"wrote {out} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
