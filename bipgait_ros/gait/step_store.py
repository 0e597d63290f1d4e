"""Non-periodic steps (transition, start, stop) kept on disk, so a node restart or another
process reuses a step solved once (issue 10: transitions cached like the cycles).

One ``.npz`` file per step (numpy's own format, read with ``allow_pickle=False``: no
code runs on load) named by the key of ``WalkPlanner.key``: kind, from and to speed in
mm/s, the robot file's sha256 and the options' hash. It holds the step's 1 kHz samples,
its solution (unknowns, multipliers, boundary parameter: what a warm start needs) and a
JSON header (figures, verification, solver report). Loading checks the name, the model
hash, the options, the shapes and finiteness and that the step passed its verification;
its boundary states are recomputed from the samples. (The step is not re-sampled from
its NLP on load, which would need the step solver built; a loaded step's junctions are
checked again whenever it is appended to a walk, ``Walk.append``.)
Written atomically (``export.files.atomic_write``).
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.seeds import options_sha256
from bipgait_ros.gait.solve import GaitSolution, SolverReport
from bipgait_ros.gait.steps import KINDS, BoundaryState, Step

ARRAYS = ("t", "phase", "q", "dq", "ddq", "u", "forces")
SOLUTION_ARRAYS = ("z", "lam_x", "lam_g", "parameters")
WIDTHS = {"q": 9, "dq": 9, "ddq": 9, "u": 6, "forces": 8}


class StepFileError(ValueError):
    """A step file that cannot be used (says which file and why)."""


def file_name(kind: str, from_speed: float, to_speed: float, model_sha256: str, options: GaitOptions) -> str:
    return (f"{kind}_v{round(from_speed * 1000):04d}_v{round(to_speed * 1000):04d}mmps_"
            f"{model_sha256[:8]}_{options_sha256(options)[:8]}.npz")


def save_step(directory, step: Step) -> Path:
    """Write ``step`` into ``directory`` (created if missing); returns the file."""
    from bipgait_ros.export.files import atomic_write

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    s = step.solution
    header = {"kind": step.kind, "from_speed": step.from_speed, "to_speed": step.to_speed,
              "model_sha256": step.robot.source_sha256, "options": s.options.as_dict(),
              "step_length": step.step_length, "durations": list(step.durations), "l_rear": step.entry.l_rear,
              "figures": step.figures, "verification": step.verification, "notes": step.notes,
              "solution": {"speed": s.speed, "report": s.report.__dict__, "initial_guess": s.initial_guess,
                           "notes": s.notes}}
    arrays = {name: np.asarray(getattr(step, name)) for name in ARRAYS}
    arrays |= {f"solution_{name}": np.asarray(getattr(s, name)) for name in SOLUTION_ARRAYS
               if getattr(s, name) is not None}
    buf = io.BytesIO()
    np.savez(buf, header=np.array(json.dumps(header, default=float)), **arrays)
    path = directory / file_name(step.kind, step.from_speed, step.to_speed, step.robot.source_sha256, s.options)
    atomic_write(path, lambda f: f.write(buf.getvalue()), binary=True)
    return path


def load_step(path, robot, options: GaitOptions) -> Step:
    """The step of ``path`` for ``robot`` and ``options``; :class:`StepFileError` if not."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            arrays = {name: np.array(data[name]) for name in ARRAYS}
            sol = {name: np.array(data[f"solution_{name}"]) for name in SOLUTION_ARRAYS
                   if f"solution_{name}" in data}
        stored = GaitOptions(**header["options"])
        report = SolverReport(**header["solution"]["report"])
    except FileNotFoundError as exc:
        raise StepFileError(f"{path}: no such step file") from exc
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise StepFileError(f"{path}: not a readable step file ({exc})") from exc
    if header["model_sha256"] != robot.source_sha256:
        raise StepFileError(f"{path}: solved for another robot model file (hash differs)")
    if stored != options:
        raise StepFileError(f"{path}: solved with other options")
    if path.name != file_name(header["kind"], header["from_speed"], header["to_speed"], robot.source_sha256, options):
        raise StepFileError(f"{path}: its name does not match its content")
    if header["kind"] not in KINDS or not header["verification"].get("passed", False):
        raise StepFileError(f"{path}: not a verified step")
    n = arrays["t"].shape[0]
    shapes_ok = n >= 2 and arrays["phase"].shape == (n,) and all(
        arrays[k].shape == (n, w) for k, w in WIDTHS.items())
    if not shapes_ok or not all(np.all(np.isfinite(a)) for a in (*arrays.values(), *sol.values())):
        raise StepFileError(f"{path}: malformed or non-finite samples")
    s = header["solution"]
    solution = GaitSolution(float(s["speed"]), sol["z"], report, stored, s["initial_guess"], sol.get("lam_x"),
                            sol.get("lam_g"), s["notes"], sol.get("parameters"))
    step = Step(header["kind"], float(header["from_speed"]), float(header["to_speed"]), robot,
                float(header["step_length"]), tuple(header["durations"]), arrays["t"], arrays["phase"],
                arrays["q"], arrays["dq"], arrays["ddq"], arrays["u"], arrays["forces"], header["figures"],
                header["verification"], solution, notes=header["notes"])
    step.entry = BoundaryState.at_start(step, float(header["l_rear"]))
    step.exit = BoundaryState.after(step, step.step_length)
    return step
