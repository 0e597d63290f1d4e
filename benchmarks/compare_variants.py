"""Side-by-side table: the paper's figures, ours with the paper's formulation and each
variant, each gait-quality constraint alone and all of them (the defaults).

Runs ``bipgait solve`` for every (speed, variant) into OUT/<variant>_v<speed>/ (two at a
time, one per core) and prints a Markdown table built from the gait.json files. The
paper's figures are the ones the design page MODEL.md quotes, shown in their own rows,
never mixed into ours.

    .venv/bin/python benchmarks/compare_variants.py --out /tmp/variants
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

PAPER = {  # Saidouni & Bessonnet 2003, section 6 (as quoted by MODEL.md)
    0.4: {"step_time": 1.26, "ds_share": 0.102, "step_length": 0.504, "energy_per_step": 114.0,
          "mean_power": 90.0, "energy_per_meter": 226.0, "peak_normal_force_ratio": 1.8},
    1.3: {"step_time": 0.442, "ds_share": 0.119, "step_length": 0.575, "energy_per_step": 340.0,
          "mean_power": 769.0, "energy_per_meter": 591.0, "peak_normal_force_ratio": 2.6},
}
PAPER_FLAGS = ["--formulation", "paper"]
VARIANTS = {
    # the paper's formulation (section 4 constraints) and its variants
    "paper_formulation": PAPER_FLAGS,
    "penalty_closure": [*PAPER_FLAGS, "--closure", "penalty"],
    "torque_optimal_split": [*PAPER_FLAGS, "--force-split", "torque_optimal"],
    "slsqp": [*PAPER_FLAGS, "--solver", "slsqp"],
    # the gait-quality constraints (docs/MODEL.md): each alone on the paper's formulation
    # at its default value, then all of them (the defaults)
    "paper+clearance": [*PAPER_FLAGS, "--swing-clearance", "profile", "--clearance-backoff", "0.003"],
    "paper+backoff": [*PAPER_FLAGS, "--contact-backoff", "5"],
    "paper+min_double_support": [*PAPER_FLAGS, "--min-double-support", "0.05"],
    "paper+max_normal_force": [*PAPER_FLAGS, "--max-normal-force", "2.0", "--contact-backoff", "5"],
    "defaults": [],
}
COLUMNS = ("step_length", "step_time", "ds_share", "J", "energy_per_step", "mean_power",
           "energy_per_meter", "peak_normal_force_ratio")


def run(out: Path, variant: str, speed: float, timeout: float) -> dict:
    target = out / f"{variant}_v{speed}"
    cmd = [sys.executable, "-m", "bipgait_ros.cli", "solve", "--speed", str(speed), "--out", str(target),
           *VARIANTS[variant]]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"variant": variant, "speed": speed, "failure": [f"not finished within {timeout:.0f} s"]}
    gait_file = target / ("gait.json" if proc.returncode == 0 else "rejected_gait.json")
    if not gait_file.exists():
        return {"variant": variant, "speed": speed, "failure": proc.stderr.strip().splitlines()[-1:]}
    g = json.loads(gait_file.read_text())
    rejected = {} if proc.returncode == 0 else {"failure": proc.stderr.strip().splitlines()[-1:]}
    return {"variant": variant, "speed": speed, **rejected, **{k: g[k] for k in COLUMNS},
            "closure_drift": g["max_violation"]["closure_drift"], "iterations": g["solver"]["iterations"],
            "solve_time_s": g["solver"]["solve_time_s"]}


def fmt(row: dict) -> str:
    cells = [f"{row.get('step_length', float('nan')):.3f}", f"{row.get('step_time', float('nan')):.3f}",
             f"{100 * row.get('ds_share', float('nan')):.1f}",
             f"{row['J']:.0f}" if "J" in row else "-",
             f"{row.get('energy_per_step', float('nan')):.0f}", f"{row.get('mean_power', float('nan')):.0f}",
             f"{row.get('energy_per_meter', float('nan')):.0f}",
             f"{100 * row.get('peak_normal_force_ratio', float('nan')):.0f}",
             f"{row['closure_drift']:.1e}" if "closure_drift" in row else "-",
             f"{row['iterations']} / {row['solve_time_s']:.1f}" if "iterations" in row else "-"]
    return " | ".join(cells)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--speeds", default="0.4,1.3")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per solve (default 3600)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(v, float(s)) for s in args.speeds.split(",") for v in args.variants.split(",")]
    with ThreadPoolExecutor(max(1, min(2, os.cpu_count() or 1))) as pool:
        rows = list(pool.map(lambda job: run(out, *job, args.timeout), jobs))
    (out / "variants.json").write_text(json.dumps(rows, indent=2))
    print("| speed | source | step length (m) | step time (s) | DS % | J | energy/step (J) | mean power (W) "
          "| energy/m (J/m) | peak normal force (% weight) | closure drift (m) | iterations / solve s |")
    print("|---" * 12 + "|")
    for speed in sorted({s for _, s in jobs}):
        if speed in PAPER:
            print(f"| {speed} | paper | {fmt(dict(PAPER[speed]))} |")
        for row in rows:
            if row["speed"] == speed:
                label = row["variant"] + (" (not verified: " + " ".join(row["failure"]) + ")" if "failure" in row else "")
                print(f"| {speed} | {label} | {fmt(row)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
