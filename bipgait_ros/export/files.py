"""gait.json, samples.csv and solution.json of a solved step (``bipgait solve``'s output).

* ``gait.json``: the figures (section 6 of the paper), the worst violation per
  constraint family, the solver's report, the knots and the model file's hash.
* ``samples.csv``: one step on the uniform 1 kHz grid, both ends included, paper
  coordinates, SI units (columns: :data:`SAMPLE_COLUMNS`).
* ``solution.json``: the optimiser's unknowns, to warm-start a later solve
  (``--warm-start DIR``); loading checks the model hash and the options.

Files are written to a temporary name and renamed, so a reader never sees half a file.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from bipgait_ros.gait.cycle import FORCE_NAMES, GaitCycle
from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.solve import GaitSolution, SolverReport

SAMPLE_COLUMNS = (
    ["t", "phase"] + [f"q{i}" for i in range(1, 10)] + [f"dq{i}" for i in range(1, 10)]
    + [f"ddq{i}" for i in range(1, 10)] + [f"u{i}" for i in range(4, 10)] + list(FORCE_NAMES)
)

J_NORMALISATION = "J / ((M g L)^2 * step_time): M total mass, g gravity, L hip-to-sole leg length"


class SolutionFileError(ValueError):
    """A solution file that is missing, corrupt or made for another model or options."""


def atomic_write(path: Path, write, binary: bool = False) -> None:
    """Call ``write(file)`` on a temporary file in the same folder, fsync, make it
    world-readable, rename it to ``path``: a reader sees all of it or nothing."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda f: f.write(text))


def gait_summary(cycle: GaitCycle, solution: GaitSolution) -> dict:
    """The gait.json content."""
    rep = solution.report
    out = dict(cycle.figures)
    out["J_normalization"] = J_NORMALISATION
    out["max_violation"] = dict(cycle.verification["max_violation"])
    out["verified"] = bool(cycle.verification["passed"])
    out["worst_violation"] = {"family": cycle.verification["worst_family"],
                              "fraction_of_tolerance": cycle.verification["worst_fraction"]}
    out["solver"] = {
        "name": rep.name, "status": rep.status, "iterations": rep.iterations,
        "solve_time_s": rep.solve_time_s, "initial_guess": solution.initial_guess,
        "message": rep.message,  # a budget stop, or the condensed method handing over to IPOPT
    }
    out["model_setup_time_s"] = rep.setup_time_s
    out["knots"] = {"ds": solution.options.knots_ds, "ss": solution.options.knots_ss}
    out["options"] = solution.options.as_dict()
    out["model_sha256"] = cycle.robot.source_sha256
    out.update(solution.notes)
    return out


def write_gait_json(path: Path, cycle: GaitCycle, solution: GaitSolution) -> None:
    atomic_write_text(path, json.dumps(gait_summary(cycle, solution), indent=2, sort_keys=False) + "\n")


def samples_table(cycle: GaitCycle) -> np.ndarray:
    """(N, len(SAMPLE_COLUMNS)) array in SAMPLE_COLUMNS order."""
    return np.column_stack([cycle.t, cycle.phase, cycle.q, cycle.dq, cycle.ddq, cycle.u, cycle.forces])


def write_samples_csv(path: Path, cycle: GaitCycle) -> None:

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(SAMPLE_COLUMNS)
    for row in samples_table(cycle):
        writer.writerow([f"{row[0]:.6f}", int(row[1])] + [f"{v:.9g}" for v in row[2:]])
    atomic_write_text(path, buf.getvalue())


def solution_record(solution: GaitSolution, model_sha256: str) -> dict:
    """What solution.json (and a cache entry) holds: enough to warm-start from."""
    data = {
        "speed": solution.speed,
        "model_sha256": model_sha256,
        "options": solution.options.as_dict(),
        "initial_guess": solution.initial_guess,
        "solver": solution.report.__dict__,
        "z": [float(v) for v in solution.z],
    }
    if solution.lam_x is not None and solution.lam_g is not None:
        data["lam_x"] = [float(v) for v in solution.lam_x]
        data["lam_g"] = [float(v) for v in solution.lam_g]
    return data


def write_solution(path: Path, solution: GaitSolution, model_sha256: str) -> None:
    atomic_write_text(path, json.dumps(solution_record(solution, model_sha256)) + "\n")


def read_solution(path: Path, model_sha256: str, options: GaitOptions) -> GaitSolution:
    """Load a solution for warm starting; refuse one for another model or options."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        z = np.asarray(data["z"], dtype=float)
        speed = float(data["speed"])
        stored = GaitOptions(**data["options"])
        report = SolverReport(**data["solver"])
    except FileNotFoundError as exc:
        raise SolutionFileError(f"{path}: no such solution file") from exc
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SolutionFileError(f"{path}: not a readable solution file ({exc})") from exc
    if data.get("model_sha256") != model_sha256:
        raise SolutionFileError(f"{path}: solved for another robot model file (hash differs)")
    if stored != options:
        raise SolutionFileError(f"{path}: solved with other options {stored}, not {options}")
    lam = {k: np.asarray(data[k], dtype=float) for k in ("lam_x", "lam_g") if k in data}
    if not (math.isfinite(speed) and speed > 0 and all(np.all(np.isfinite(v)) for v in (z, *lam.values()))):
        raise SolutionFileError(f"{path}: holds non-finite values")
    return GaitSolution(speed, z, report, stored, str(data.get("initial_guess", "")), **lam)


def write_gait_directory(out: Path, result, model_sha256: str, plots: bool = True) -> None:
    """What ``bipgait solve`` writes for a verified gait (a ``GaitResult``): solution.json,
    samples.csv, the three plots, and gait.json last (its presence means the rest is there)."""
    from bipgait_ros.export.plots import write_plots  # plots imports this module

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_solution(out / "solution.json", result.solution, model_sha256)
    write_samples_csv(out / "samples.csv", result.cycle)
    if plots:
        write_plots(result.cycle, out)
    write_gait_json(out / "gait.json", result.cycle, result.solution)
def read_result_dir(out_dir, robot) -> GaitCycle:
    """The step a ``bipgait solve`` directory holds (gait.json + samples.csv), as a
    GaitCycle of ``robot`` (figures from gait.json, no verification re-run). Raises
    SolutionFileError when the files are missing, unreadable or made for another robot."""
    out_dir = Path(out_dir)
    try:
        gait = json.loads((out_dir / "gait.json").read_text())
        with open(out_dir / "samples.csv", newline="") as f:
            rows = list(csv.reader(f))
        header, body = rows[0], np.array(rows[1:], dtype=float)
    except FileNotFoundError as exc:
        raise SolutionFileError(f"{out_dir} is not a `bipgait solve` directory: no {Path(exc.filename).name}") from exc
    except (OSError, ValueError, IndexError) as exc:
        raise SolutionFileError(f"{out_dir}: unreadable gait.json or samples.csv ({exc})") from exc
    if tuple(header) != tuple(SAMPLE_COLUMNS) or body.ndim != 2 or body.shape[0] < 2:
        raise SolutionFileError(f"{out_dir}/samples.csv: expected the columns {', '.join(SAMPLE_COLUMNS)}")
    if gait.get("model_sha256") != robot.source_sha256:
        raise SolutionFileError(f"{out_dir} was solved for another robot file (model hash differs); "
                                "give that file with --robot")
    col = {name: k for k, name in enumerate(SAMPLE_COLUMNS)}

    def block(prefix, names):
        return body[:, [col[f"{prefix}{n}"] for n in names]]

    qs = range(1, 10)
    try:
        return GaitCycle(
            robot=robot, speed=float(gait["speed"]), step_length=float(gait["step_length"]),
            t_ds=float(gait["t_ds"]), t_ss=float(gait["t_ss"]), t=body[:, 0],
            phase=body[:, 1].astype(int), q=block("q", qs), dq=block("dq", qs),
            ddq=block("ddq", qs), u=block("u", range(4, 10)),
            forces=body[:, [col[n] for n in FORCE_NAMES]], figures=gait,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise SolutionFileError(f"{out_dir}/gait.json lacks the step's figures ({exc})") from exc
