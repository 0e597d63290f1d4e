"""A design study on disk: what is settled, what is missing, and the results table.

Layout of a sweep's output directory (``--out``)::

    sweep.json                         what the sweep is (base robot, options, --vary, speeds)
    sweep.parquet                      one row per (variant, speed): ROW_COLUMNS + gait.json figures
    sweep_vs_speed.png, heatmap_*.png  the plots (studies.plots)
    variants/<variant>/robot.yaml      the variant's robot file (its hash names its gaits)
    variants/<variant>/v0.400/         what ``bipgait solve`` writes (gait.json, samples.csv,
                                       solution.json, PNGs) when verified, rejected_gait.json
                                       when it failed verification; row.json always, last

``row.json`` is written atomically once a speed is settled (verified or failed): it is
the only record that a speed is done, so a sweep stopped anywhere (Ctrl-C, a killed
worker, a reboot) and started again solves exactly the speeds without one. A speed whose
task failed (not its solve) is recorded too, with ``failure_reason`` "task_failed", and is
solved again by the next run; a solver's own failure (infeasible, no convergence, failed
verification) is a result and stays unless the sweep is run with ``--retry-failed``.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from bipgait_ros.export.files import SolutionFileError, atomic_write, atomic_write_text, read_solution
from bipgait_ros.gait.nlp import FORMULATION, GaitOptions
from bipgait_ros.gait.solve import GaitSolution

FORMAT = "bipgait_ros.sweep/1"
SWEEP_FILE = "sweep.json"
TABLE_FILE = "sweep.parquet"
ROBOT_FILE = "robot.yaml"
ROW_FILE = "row.json"
VARIANTS_DIR = "variants"
TASK_FAILED = "task_failed"
"""``failure_reason`` of a speed whose task failed twice (a lost worker, an exception):
a missing result, solved again by the next run."""
ROW_COLUMNS = ("variant", "robot_sha256", "speed", "verified", "failure_reason", "failure",
               "warm_from", "solve_time_s", "worker", "attempt", "gait_dir")
"""The row's own columns; then the varied fields (by dotted path) and gait.json's figures
(nested ones flattened to dotted names: ``peak_torque.u4``, ``solver.iterations``)."""


class SweepMismatch(ValueError):
    """``--out`` holds another sweep (other base robot or options): not resumable."""


def gait_dir_name(speed: float) -> str:
    return f"v{speed:.3f}"


def variant_dir(out: Path, name: str) -> Path:
    return Path(out) / VARIANTS_DIR / name


def open_sweep(out: Path, definition: dict) -> bool:
    """Create ``out/sweep.json``, or check that the one there is the same sweep (same base
    robot, options and formulation; --vary and speeds may grow). True if it existed."""
    out = Path(out)
    path = out / SWEEP_FILE
    definition = {"format": FORMAT, "formulation": FORMULATION, **definition}
    existed = path.exists()
    if existed:
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise SweepMismatch(f"{path} is not readable ({exc}); move it away or use another --out") from None
        for key in ("format", "formulation", "base_robot_sha256", "options"):
            if old.get(key) != definition[key]:
                raise SweepMismatch(
                    f"{out} holds a sweep with another {key.replace('_', ' ')} ({old.get(key)!r}, "
                    f"now {definition[key]!r}): its results would not be comparable; use another --out")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(definition, indent=2) + "\n")
    return existed


def write_row(gait_dir: Path, row: dict) -> None:
    Path(gait_dir).mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(gait_dir) / ROW_FILE, json.dumps(row, indent=2) + "\n")


def read_row(gait_dir: Path) -> dict | None:
    try:
        return json.loads((Path(gait_dir) / ROW_FILE).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return None  # unreadable: as missing, solved again


def settled(vdir: Path, speeds: list[float], robot_sha256: str, options: GaitOptions,
            retry_failed: bool = False) -> dict[float, GaitSolution | None]:
    """The speeds of a variant not to solve again: {speed: its solution (a warm start) or
    None (a recorded failure)}. A verified row whose solution.json cannot be read back
    for this robot and these options counts as missing."""
    out = {}
    for v in speeds:
        gdir = Path(vdir) / gait_dir_name(v)
        row = read_row(gdir)
        if row is None or row.get("failure_reason") == TASK_FAILED:
            continue
        if not row.get("verified"):
            if not retry_failed:
                out[v] = None
            continue
        try:
            out[v] = read_solution(gdir / "solution.json", robot_sha256, options)
        except SolutionFileError:
            continue
    return out


def flatten(data: dict, prefix: str = "") -> dict:
    """Nested dicts to dotted keys; lists to JSON text (Parquet columns stay scalar)."""
    out = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(value)
        else:
            out[name] = value
    return out


def table_rows(out: Path, variants, speeds: list[float]) -> list[dict]:
    """The study's rows in (variant, speed) order; a (variant, speed) with no record yet is
    a row too, ``failure_reason`` "missing" (so nothing is silently absent)."""
    rows = []
    for variant in variants:
        for v in sorted(speeds):
            gdir = variant_dir(out, variant.name) / gait_dir_name(v)
            row = read_row(gdir) or {
                "variant": variant.name, "robot_sha256": variant.robot_sha256, "speed": v,
                "verified": False, "failure_reason": "missing", "failure": "not solved yet",
                "params": dict(variant.params)}
            flat = {k: row.get(k) for k in ROW_COLUMNS}
            flat.update(row.get("params", {}))
            flat.update({k: v for k, v in flatten(row.get("gait", {})).items() if k not in flat})
            rows.append(flat)
    return rows


def write_table(path: Path, rows: list[dict]) -> Path:
    """``rows`` as a Parquet file (pandas + pyarrow), written atomically."""
    import pandas as pd

    frame = pd.DataFrame(rows)
    atomic_write(Path(path), lambda f: frame.to_parquet(f, engine="pyarrow", index=False), binary=True)
    return Path(path)


def read_table(path: Path):
    import pandas as pd

    return pd.read_parquet(path, engine="pyarrow")


def list_variant_dirs(out: Path) -> list[Path]:
    root = Path(out) / VARIANTS_DIR
    try:
        return sorted(root / name for name in os.listdir(root) if (root / name / ROBOT_FILE).is_file())
    except OSError:
        return []
