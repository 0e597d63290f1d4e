"""A sweep's results as the node's seed table: the verified gaits of the variant it serves.

The node serves one robot file; a sweep holds many variants, each with its own robot file
(``variants/<variant>/robot.yaml``). :func:`seed_table` finds the variant whose robot file
has the same SHA-256 as the node's (deploy a variant by pointing ``robot_file`` at its
robot.yaml, or a byte-identical copy) and returns its verified solutions;
:func:`seed_cache` writes them into the node's disk cache (``seed_dir`` parameter), where
the service loads them like its own entries: re-verified on the 1 kHz grid before they
are served, and warm starts for the speeds between them.
"""
from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

from bipgait_ros.export.files import SolutionFileError, read_solution
from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.solve import GaitSolution
from bipgait_ros.studies import store


class SeedError(ValueError):
    """A sweep directory that holds nothing for this robot file; ``str()`` says why."""


@dataclass(frozen=True)
class SeedGait:
    speed: float
    solution: GaitSolution
    summary: dict          # its gait.json


def matching_variant(sweep_dir: Path, robot_sha256: str) -> Path:
    """The variant directory whose robot.yaml has this hash; :class:`SeedError` if none."""
    dirs = store.list_variant_dirs(sweep_dir)
    for vdir in dirs:
        if hashlib.sha256((vdir / store.ROBOT_FILE).read_bytes()).hexdigest() == robot_sha256:
            return vdir
    raise SeedError(f"{sweep_dir}: none of its {len(dirs)} variants has this robot file "
                    f"(sha256 {robot_sha256[:12]}...); serve one of "
                    f"{store.VARIANTS_DIR}/<variant>/{store.ROBOT_FILE} to use its gaits")


def seed_table(sweep_dir: str | Path, robot_file: str | Path,
               options: GaitOptions | None = None) -> list[SeedGait]:
    """The verified gaits, by speed, of the sweep's variant whose robot file is
    ``robot_file`` (same SHA-256), solved with ``options`` (default: the sweep's own).

    Raises :class:`SeedError` when no variant matches or the sweep was solved with other
    options (its unknowns would not fit the NLP of those)."""
    from bipgait_ros.model.robot import load_robot

    robot = load_robot(robot_file)
    if options is None:
        try:
            options = GaitOptions(**json.loads((Path(sweep_dir) / store.SWEEP_FILE).read_text())["options"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SeedError(f"{sweep_dir}: not a readable sweep output ({exc})") from None
    return verified_gaits(sweep_dir, robot.source_sha256, options)


def verified_gaits(sweep_dir: str | Path, robot_sha256: str, options: GaitOptions) -> list[SeedGait]:
    """:func:`seed_table` for a robot hash."""
    vdir = matching_variant(Path(sweep_dir), robot_sha256)
    out = []
    for gdir in sorted(p for p in vdir.iterdir() if p.is_dir()):
        row = store.read_row(gdir)
        if not (row and row.get("verified")):
            continue
        try:
            solution = read_solution(gdir / "solution.json", robot_sha256, options)
            summary = json.loads((gdir / "gait.json").read_text())
        except SolutionFileError as exc:
            if "other options" in str(exc):
                raise SeedError(f"{vdir.name}: {exc}") from None
            continue
        except (OSError, ValueError):
            continue
        out.append(SeedGait(solution.speed, solution, summary))
    return sorted(out, key=lambda g: g.speed)


def seed_cache(sweep_dir: str | Path, robot, options: GaitOptions, cache_dir: Path, log=None) -> int:
    """Write the matching variant's verified gaits into ``cache_dir`` as cache entries
    (keys already there are left alone); return how many were written. Never raises for
    a sweep that does not fit: it logs why (``log(level, message)``) and seeds nothing."""
    from bipgait_ros.service import cache as cachemod

    log = log or (lambda level, msg: logging.getLogger("bipgait_ros.studies").log(level, msg))
    try:
        gaits = verified_gaits(sweep_dir, robot.source_sha256, options)
    except (SeedError, OSError) as exc:
        log(logging.WARNING, f"seed_dir {sweep_dir}: nothing seeded: {exc}")
        return 0
    written = 0
    for gait in gaits:
        key = cachemod.make_key(gait.speed, robot.source_sha256, options)
        path = Path(cache_dir) / key.file_name
        if path.exists():
            continue
        try:
            cachemod.write_entry(cache_dir, key, gait.solution, summary=gait.summary)
        except OSError as exc:
            log(logging.WARNING, f"seed_dir {sweep_dir}: cannot write {path}: {exc}")
            break
        written += 1
    log(logging.INFO, f"seed_dir {sweep_dir}: {len(gaits)} verified gaits of this robot, "
        f"{written} new in the cache")
    return written
