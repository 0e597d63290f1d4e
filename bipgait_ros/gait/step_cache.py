"""A persistent store of solved start, transition and stop steps (issue 10).

Keyed like the gait cache (``service/cache.py``): the step's kind, its from and to
speeds in whole mm/s, the robot file's sha256 and the options' hash
(``seeds.options_sha256``). One compressed npz per key,
``step_<kind>_v<from>_v<to>mmps_<16 hex>.npz``, holding the NLP parameter p (the two
boundary states the step was solved between), the optimum z with its IPOPT multipliers
and the solver's report. A stored step is served only if its p is the one the current
cycles give (the same boundary states, to ``PARAMETER_TOLERANCE``) and it passes the
1 kHz verification again (``steps.step_from_solution``); otherwise it is a miss, and
its optimum may still warm-start the solve.

Steps are looked up in the writable directory first (the user's cache), then in the
packaged ones (``bipgait_ros/data/steps``: a few verified steps shipped with the
package, as the seed table, so that a start and a stop need no solve).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bipgait_ros.export.files import atomic_write
from bipgait_ros.gait.nlp import GaitNLP, GaitOptions
from bipgait_ros.gait.seeds import options_sha256
from bipgait_ros.gait.solve import GaitSolution, SolverReport

FORMAT = "bipgait_ros.step_cache/1"
KINDS = ("start", "transition", "stop")

PARAMETER_TOLERANCE = 1e-9
"""Largest difference of a stored step's boundary parameters from the current ones."""


def packaged_step_dir() -> Path:
    """``bipgait_ros/data/steps`` of this installation."""
    return Path(__file__).resolve().parents[1] / "data" / "steps"


class StepCacheError(ValueError):
    """A stored step that cannot be used (unreadable, or made for something else)."""


@dataclass(frozen=True)
class StepKey:
    """What identifies a solved step: kind, from and to speeds (mm/s), model and options hashes."""

    kind: str
    from_mm: int
    to_mm: int
    model_sha256: str
    options_sha256: str

    @property
    def digest(self) -> str:
        return hashlib.sha256(f"{self.model_sha256}|{self.options_sha256}".encode()).hexdigest()[:16]

    @property
    def file_name(self) -> str:
        return f"step_{self.kind}_v{self.from_mm:04d}_v{self.to_mm:04d}mmps_{self.digest}.npz"

    def as_dict(self) -> dict:
        return {"kind": self.kind, "from_mm": self.from_mm, "to_mm": self.to_mm,
                "model_sha256": self.model_sha256, "options_sha256": self.options_sha256}


def step_key(kind: str, from_speed: float, to_speed: float, model_sha256: str, options: GaitOptions) -> StepKey:
    if kind not in KINDS:
        raise ValueError(f"step kind must be one of {KINDS}, got {kind!r}")
    return StepKey(kind, int(round(from_speed * 1000)), int(round(to_speed * 1000)), model_sha256,
                   options_sha256(options))


class StepStore:
    """Solved steps on disk: ``directory`` (written; None: nothing is written) and
    read-only ``packaged`` directories, searched in that order."""

    def __init__(self, directory: Path | None = None, packaged=(packaged_step_dir(),)):
        self.directory = Path(directory).expanduser() if directory is not None else None
        self.packaged = tuple(Path(p) for p in packaged)

    def _dirs(self) -> list[Path]:
        return ([self.directory] if self.directory is not None else []) + list(self.packaged)

    def paths(self, key: StepKey) -> list[Path]:
        return [d / key.file_name for d in self._dirs() if (d / key.file_name).is_file()]

    def save(self, key: StepKey, solution: GaitSolution) -> Path | None:
        """Write a solved step atomically into the writable directory (None if there is none)."""
        if self.directory is None:
            return None
        self.directory.mkdir(parents=True, exist_ok=True)
        meta = {"format": FORMAT, "key": key.as_dict(), "speed": solution.speed, "options": solution.options.as_dict(),
                "initial_guess": solution.initial_guess, "solver": solution.report.__dict__}
        arrays = {"z": solution.z, "p": solution.parameters, "lam_x": solution.lam_x, "lam_g": solution.lam_g}
        path = self.directory / key.file_name
        atomic_write(path, lambda f: np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays), binary=True)
        return path

    def load(self, key: StepKey, nlp: GaitNLP) -> list[tuple[Path, GaitSolution]]:
        """The stored solutions of ``key`` that fit ``nlp`` (validated records, not yet
        verified), with the files they came from; unusable files are skipped."""
        out = []
        for path in self.paths(key):
            try:
                out.append((path, read_step(path, key, nlp)))
            except StepCacheError:
                continue
        return out

    def of_another_robot(self, key: StepKey, nlp: GaitNLP) -> list[tuple[Path, GaitSolution]]:
        """The stored steps of ``key``'s kind and speeds made for another robot file with
        the same options (so the same NLP): starts for a robot file changed by its users,
        which has none of its own (as seeds.find_seed_table falls back to another robot
        file's table). Each is read with its own key; unusable files are skipped."""
        out = []
        for path, other in self._of_other_robots(key):
            try:
                out.append((path, read_step(path, other, nlp)))
            except StepCacheError:
                continue
        return out

    def has_another_robots(self, key: StepKey) -> bool:
        """Whether :meth:`of_another_robot` may find one (its files' keys read, not their arrays)."""
        return bool(self._of_other_robots(key))

    def _of_other_robots(self, key: StepKey) -> list[tuple[Path, StepKey]]:
        pattern = f"step_{key.kind}_v{key.from_mm:04d}_v{key.to_mm:04d}mmps_*.npz"
        out = []
        for path in sorted(p for d in self._dirs() if d.is_dir() for p in d.glob(pattern)):
            try:
                with np.load(path, allow_pickle=False) as data:
                    other = StepKey(**json.loads(str(data["meta"]))["key"])
            except (OSError, ValueError, KeyError, TypeError):
                continue
            if other.model_sha256 != key.model_sha256 and other.options_sha256 == key.options_sha256:
                out.append((path, other))
        return out


def read_step(path: Path, key: StepKey, nlp: GaitNLP) -> GaitSolution:
    """A stored step's solution, checked against its key and the NLP's sizes."""
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: np.array(data[k], dtype=float) for k in ("z", "p", "lam_x", "lam_g")}
        if meta.get("format") != FORMAT:
            raise StepCacheError(f"{path}: not a {FORMAT} file")
        if meta["key"] != key.as_dict():
            raise StepCacheError(f"{path}: holds another key than its name says")
        report = SolverReport(**meta["solver"])
        options = GaitOptions(**meta["options"])
    except StepCacheError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise StepCacheError(f"{path}: not a readable step file ({type(exc).__name__}: {exc})") from exc
    if options != nlp.options:
        raise StepCacheError(f"{path}: solved with other options")
    sizes = {"z": nlp.n_z, "p": nlp.n_p, "lam_x": nlp.n_z, "lam_g": len(nlp.lbg)}
    if any(arrays[k].shape != (n,) for k, n in sizes.items()) or not all(np.all(np.isfinite(v)) for v in arrays.values()):
        raise StepCacheError(f"{path}: its arrays do not fit this NLP or hold non-finite values")
    solution = GaitSolution(float(meta["speed"]), arrays["z"], report, options,
                            str(meta.get("initial_guess", "")), lam_x=arrays["lam_x"], lam_g=arrays["lam_g"],
                            parameters=arrays["p"])
    solution.notes["stored"] = str(path)
    return solution
