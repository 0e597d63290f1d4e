"""The gait cache: keys, files on disk (atomic, validated on load) and memory.

A key is (speed in whole mm/s, model-file sha256, hash of the solver options). One JSON
file per key under the cache directory, ``gait_v0400mmps_<16 hex>.json``, holding the
solution.json content (what :func:`bipgait_ros.export.files.read_solution` reads) and
the gait.json summary. Loading a file checks everything :func:`read_solution` checks,
that the file is the one its key names, and that the solution passes the 1 kHz
verification again (:func:`bipgait_ros.gait.verify.sample_and_verify`); anything else
is a :class:`CacheError` and the entry is recomputed, never served.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

from bipgait_ros.export.bag import remove_abandoned
from bipgait_ros.export.files import (SolutionFileError, atomic_write, gait_summary, read_solution,
                                      solution_record)
from bipgait_ros.gait.seeds import options_sha256 as options_hash

FORMAT = "bipgait_ros.gait_cache/1"
_FILE = re.compile(r"gait_v(\d{4,5})mmps_([0-9a-f]{16})\.json")


class CacheError(ValueError):
    """A cache file that cannot be served (corrupt, mismatched or failing verification)."""


def speed_mm(speed: float) -> int:
    """The cache's speed resolution: whole mm/s."""
    return int(round(float(speed) * 1000.0))


@dataclass(frozen=True)
class CacheKey:
    """What identifies a solved gait: speed (mm/s), model file hash, options hash."""

    mm_per_s: int
    model_sha256: str
    options_sha256: str

    @property
    def speed(self) -> float:
        """The speed the gait is solved at, m/s (the request rounded to 1 mm/s)."""
        return self.mm_per_s / 1000.0

    @property
    def digest(self) -> str:
        """16 hex digits of the key's model and options part (the same for all speeds)."""
        return hashlib.sha256(f"{self.model_sha256}|{self.options_sha256}".encode()).hexdigest()[:16]

    @property
    def short(self) -> str:
        """8 hex digits of the whole key (for bag names)."""
        return hashlib.sha256(f"{self.mm_per_s}|{self.digest}".encode()).hexdigest()[:8]

    @property
    def file_name(self) -> str:
        return f"gait_v{self.mm_per_s:04d}mmps_{self.digest}.json"

    def __str__(self) -> str:
        return f"{self.speed:.3f} m/s [{self.digest}]"


def make_key(speed: float, model_sha256: str, options) -> CacheKey:
    return CacheKey(speed_mm(speed), model_sha256, options_hash(options))


def entry_text(key: CacheKey, solution, cycle=None, summary: dict | None = None) -> str:
    """The JSON of a cache file: solution.json's fields, the key, the gait.json summary
    (of ``cycle``, or ``summary`` when it is at hand without one, as a sweep's gait.json)."""
    data = {
        "format": FORMAT,
        "key": {"mm_per_s": key.mm_per_s, "model_sha256": key.model_sha256,
                "options_sha256": key.options_sha256},
        **solution_record(solution, key.model_sha256),
        "summary": summary if summary is not None else gait_summary(cycle, solution),
    }
    return json.dumps(data) + "\n"


def write_entry(cache_dir: Path, key: CacheKey, solution, cycle=None, summary: dict | None = None) -> Path:
    """Write the entry atomically (temporary file, fsync, rename). The temporary file
    is flock'ed while it is written, so :func:`remove_abandoned_temp_files` of another
    process never takes a live writer's file."""
    path = Path(cache_dir) / key.file_name
    text = entry_text(key, solution, cycle, summary)

    def write(f):
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        f.write(text)

    atomic_write(path, write)
    return path


def remove_abandoned_temp_files(cache_dir: Path) -> list[Path]:
    """Temporary cache files left by a writer that died (``.gait_v*.json.*.tmp``)."""
    return remove_abandoned(cache_dir, ".gait_v*mmps_*.json.*.tmp")


def load_entry(path: Path, key: CacheKey, nlp, options):
    """(solution, cycle) of a cache file, validated; raises :class:`CacheError`.

    ``nlp``: the GaitNLP of ``options`` (to re-verify on the 1 kHz grid).
    """
    from bipgait_ros.gait.verify import sample_and_verify

    path = Path(path)
    try:
        data = json.loads(path.read_text())
        stored = data["key"]
        if data.get("format") != FORMAT:
            raise CacheError(f"{path}: not a {FORMAT} file")
        if (stored["mm_per_s"], stored["model_sha256"], stored["options_sha256"]) != (
                key.mm_per_s, key.model_sha256, key.options_sha256):
            raise CacheError(f"{path}: holds another key than its name says")
        solution = read_solution(path, key.model_sha256, options)
    except CacheError:
        raise
    except SolutionFileError as exc:
        raise CacheError(str(exc)) from exc
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CacheError(f"{path}: not a readable cache file ({type(exc).__name__}: {exc})") from exc
    if speed_mm(solution.speed) != key.mm_per_s or abs(solution.speed - key.speed) > 1e-9:
        raise CacheError(f"{path}: solved at {solution.speed} m/s, not {key.speed} m/s")
    if len(solution.z) != nlp.n_z:
        raise CacheError(f"{path}: {len(solution.z)} unknowns, the NLP has {nlp.n_z}")
    try:
        cycle = sample_and_verify(nlp, solution)
    except Exception as exc:  # noqa: BLE001 - garbage numbers can fail anywhere
        raise CacheError(f"{path}: the stored solution cannot be sampled ({exc})") from exc
    if not cycle.verification["passed"]:
        raise CacheError(f"{path}: the stored solution fails verification: "
                         + "; ".join(cycle.verification["failures"]))
    return solution, cycle


def scan(cache_dir: Path, digest: str) -> dict[int, Path]:
    """Cache files of this model and options in ``cache_dir``: {mm/s: path}."""
    out = {}
    try:
        names = os.listdir(cache_dir)
    except OSError:
        return out
    for name in names:
        m = _FILE.fullmatch(name)
        if m and m.group(2) == digest:
            out[int(m.group(1))] = Path(cache_dir) / name
    return out
