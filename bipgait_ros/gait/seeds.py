"""A seed table: verified optima at the atlas speeds, shipped with the package as data.

A first gait at any speed the table spans starts warm from the table (an optimum of it,
moved to the requested speed as any warm start, with its IPOPT multipliers) instead of
the cold guess of ``guess.py``; the solve and the 1 kHz verification stay the judge,
the table only saves iterations. A table belongs to one robot file and one set of
options: its file name and contents carry the robot file's sha256 and the options'
hash (:func:`options_sha256`, as the service cache's keys). A table of other options
is ignored, with a note saying so. Where no table was made for this robot file, one made
for another robot file with these options still gives the first gaits their starts (its
optima are another robot's: moved to this one they are warm starts, never kept as its
optima; a trunk 9 % heavier took 11 / 16 iterations from the BIP's table at 0.4 / 1.3 m/s
against 183 / 311 cold, to the same optimum, docs/SOLVER.md). Regenerate the packaged
table after changing ``config/bip.yaml`` or the default options with one command (it
starts from the table it replaces)::

    bipgait seeds --out bipgait_ros/data/seeds
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bipgait_ros.gait.nlp import FORMULATION, GaitNLP, GaitOptions
from bipgait_ros.gait.solve import GaitSolution, SolverReport

FORMAT = "bipgait_ros.seed_table/1"
SEED_SPEEDS = "0.2:1.6:0.05"
"""The atlas speeds the packaged table holds, m/s."""


def options_sha256(options: GaitOptions) -> str:
    """Hash of the solver options and of the NLP's formulation (its unknowns' layout)."""
    data = {**options.as_dict(), "formulation": FORMULATION}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def table_digest(model_sha256: str, options: GaitOptions) -> str:
    return hashlib.sha256(f"{model_sha256}|{options_sha256(options)}".encode()).hexdigest()[:16]


def packaged_seed_dir() -> Path:
    """``bipgait_ros/data/seeds`` of this installation."""
    return Path(__file__).resolve().parents[1] / "data" / "seeds"


def table_file_name(model_sha256: str, options: GaitOptions) -> str:
    return f"seeds_{table_digest(model_sha256, options)}.npz"


class SeedTableError(ValueError):
    """A seed table file that cannot be used (unreadable, or made for something else)."""


@dataclass
class SeedTable:
    """Optima z (one row per speed) with their IPOPT multipliers and costs."""

    speeds: np.ndarray
    z: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    J: np.ndarray
    model_sha256: str
    options_sha256: str
    start_speed: float    # where the generating sweep started cold
    picks: np.ndarray | None = None
    """Per interval between neighbouring speeds, which of its two optima starts a solve
    inside it (0 the slower, 1 the faster; :func:`interval_picks`); None (a table made
    before 2026-12-18): the side the generating sweep came from."""
    another_robot: bool = False
    """Made for another robot file than the one it serves (:func:`find_seed_table`): its
    entries are starts for solves, not optima of this robot (not saved with the table)."""

    def covers(self, speed: float) -> bool:
        return bool(self.speeds[0] - 1e-9 <= speed <= self.speeds[-1] + 1e-9)

    def warm_start(self, options: GaitOptions, speed: float) -> GaitSolution:
        """The warm start of a solve at ``speed``: the table's optimum there, or between two
        table speeds the one its ``picks`` name (the one that reached the interval's middle
        in fewer iterations), else the one on the side the generating sweep came from (it
        reached this interval from there: the same branch of optima, and fewer iterations
        than the other neighbour or a blend of both, docs/SOLVER.md).
        """
        if not self.covers(speed):
            raise ValueError(f"{speed} m/s is outside the seed table's "
                             f"{self.speeds[0]:.2f}-{self.speeds[-1]:.2f} m/s")
        k = int(np.argmin(np.abs(self.speeds - speed)))  # at a table speed, or around the start
        if abs(self.speeds[k] - speed) > 1e-9:
            hi = int(np.clip(np.searchsorted(self.speeds, speed), 1, len(self.speeds) - 1))
            if self.picks is not None:
                k = hi - 1 + int(self.picks[hi - 1])
            elif self.speeds[hi - 1] >= self.start_speed:    # the sweep went up through here
                k = hi - 1
            elif self.speeds[hi] <= self.start_speed:      # and down through here
                k = hi
        return self.entry(options, k)

    def warm_starts(self, options: GaitOptions, speed: float) -> list[GaitSolution]:
        """:meth:`warm_start`'s entry, then between two table speeds the other neighbour
        (a second start when the first wanders: with the gait-quality defaults the 0.9 m/s
        entry is a cold solve's, on another branch than the sweep's 1.0 m/s one)."""
        first = self.warm_start(options, speed)
        hi = int(np.clip(np.searchsorted(self.speeds, speed), 1, len(self.speeds) - 1))
        others = [k for k in (hi - 1, hi) if abs(self.speeds[k] - first.speed) > 1e-9
                  and abs(first.speed - speed) > 1e-9]
        return [first] + [self.entry(options, k) for k in others]

    def entry(self, options: GaitOptions, k: int) -> GaitSolution:
        name = "seed table of another robot file" if self.another_robot else "seed table"
        seed = GaitSolution(float(self.speeds[k]), self.z[k], SolverReport("seed table", "stored", True, 0, 0.0, 0.0),
                            options, name, lam_x=self.lam_x[k], lam_g=self.lam_g[k])
        seed.notes["seed_table"] = f"{name} ({self.speeds[k]:.2f} m/s)"
        if self.another_robot:
            seed.notes[_OTHER_ROBOT] = self.model_sha256
        return seed

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"format": FORMAT, "model_sha256": self.model_sha256, "options_sha256": self.options_sha256,
                "start_speed": self.start_speed, "regenerate": "bipgait seeds --out DIR"}
        tmp = path.with_name(path.name + ".tmp.npz")
        picks = {} if self.picks is None else {"picks": np.asarray(self.picks, dtype=np.int8)}
        np.savez_compressed(tmp, meta=np.array(json.dumps(meta)), speeds=self.speeds, z=self.z,
                            lam_x=self.lam_x, lam_g=self.lam_g, J=self.J, **picks)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: Path) -> "SeedTable":
        try:
            with np.load(Path(path), allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                if meta.get("format") != FORMAT:
                    raise SeedTableError(f"{path}: not a {FORMAT} file")
                table = cls(*(np.array(data[k], dtype=float) for k in ("speeds", "z", "lam_x", "lam_g", "J")),
                            model_sha256=meta["model_sha256"], options_sha256=meta["options_sha256"],
                            start_speed=float(meta["start_speed"]),
                            picks=np.array(data["picks"], dtype=int) if "picks" in data else None)
        except SeedTableError:
            raise
        except (OSError, ValueError, KeyError) as exc:
            raise SeedTableError(f"{path}: not a readable seed table ({type(exc).__name__}: {exc})") from exc
        n = len(table.speeds)
        if n < 2 or np.any(np.diff(table.speeds) <= 0) or any(
                len(x) != n for x in (table.z, table.lam_x, table.lam_g, table.J)):
            raise SeedTableError(f"{path}: needs two or more increasing speeds with one row each")
        if table.picks is not None and (table.picks.shape != (n - 1,) or not np.isin(table.picks, (0, 1)).all()):
            raise SeedTableError(f"{path}: needs one pick (0 or 1) per interval between its speeds")
        return table


def find_seed_table(model_sha256: str, options: GaitOptions, nlp: GaitNLP,
                    directory: Path | None = None) -> tuple[SeedTable | None, str]:
    """The table of this robot file and these options in ``directory`` (default: the
    packaged one); else one made there for another robot file with these options, marked
    ``another_robot`` (a changed robot file's first gaits start from the robot it was
    changed from); else None. The note says which table is used or why none is.
    """
    directory = Path(directory) if directory is not None else packaged_seed_dir()
    path = directory / table_file_name(model_sha256, options)
    if not path.is_file():
        others = sorted(directory.glob("seeds_*.npz")) if directory.is_dir() else []
        for other in others:
            try:
                table = SeedTable.load(other)
            except SeedTableError:
                continue
            if table.options_sha256 == options_sha256(options) and _fits(table, nlp):
                table.another_robot = True
                return table, (f"seed table {other.name} of another robot file with these options "
                               f"({len(table.speeds)} speeds {table.speeds[0]:.2f}-{table.speeds[-1]:.2f} m/s; "
                               "its optima start this robot's solves; `bipgait seeds --out DIR` makes "
                               "this robot file's own)")
        return None, (f"no seed table for this robot file and these options in {directory}"
                      + (f" (ignored {', '.join(p.name for p in others)}: made for other options;"
                         " regenerate with `bipgait seeds --out DIR`)" if others else "")
                      + "; first gaits start from the cold guess")
    try:
        table = SeedTable.load(path)
    except SeedTableError as exc:
        return None, f"seed table ignored: {exc}; first gaits start from the cold guess"
    if (table.model_sha256, table.options_sha256) != (model_sha256, options_sha256(options)):
        return None, f"seed table {path.name} ignored: made for another robot file or other options"
    if not _fits(table, nlp):
        return None, f"seed table {path.name} ignored: its unknowns do not fit this NLP"
    return table, (f"seed table {path.name}: {len(table.speeds)} speeds "
                   f"{table.speeds[0]:.2f}-{table.speeds[-1]:.2f} m/s")


_OTHER_ROBOT = "seed_robot_sha256"
"""The note of a table entry made for another robot file: the sha256 of that file."""


def of_another_robot(start: GaitSolution) -> bool:
    """Whether ``start`` is an entry of another robot file's table (:func:`find_seed_table`):
    a start for this robot's solves, not one of its optima."""
    return _OTHER_ROBOT in start.notes


def _fits(table: SeedTable, nlp: GaitNLP) -> bool:
    return table.z.shape[1] == nlp.n_z and table.lam_g.shape[1] == len(nlp.lbg)


def build_seed_table(solver, speeds: list[float], start_speed: float = 0.8, log=print,
                     polish: bool = True, cold_speeds: list[float] | None = None,
                     start_from: "SeedTable | None" = None, passes: int = 2) -> tuple[SeedTable, list[str]]:
    """Sweep ``speeds`` as ``bipgait atlas`` does (or, with ``start_from``, keep that
    table's optima at its speeds, verified again on the 1 kHz grid but not re-solved, so
    that the packaged steps still match those cycles' boundary states to 1e-9, and solve
    the other speeds from it as a first gait is solved: its warm starts, then the cold
    guess; a table of another robot file keeps none: the sweep then starts from it at
    ``start_speed`` instead of the cold guess); the verified optima make the table.

    With ``polish`` the speeds of ``cold_speeds`` (default: all) are also solved cold and
    every speed warm from its neighbours' entries, and the lowest verified J is kept
    (:func:`polish_optima`): with the gait-quality defaults one warm-start chain from
    0.8 m/s ended on a branch 20 % above the cold optimum at 0.4 m/s (J 1376 against
    1146), and a table is only worth what its entries are. Returns the table and the
    failures (speeds left out of it).
    """
    from bipgait_ros.gait.atlas import sweep
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify, verified_result

    best, failures = {}, {}
    if start_from is None or start_from.another_robot:
        atlas = sweep(solver, speeds, start_speed, log=log, seeds=start_from)
        best = {e.speed: e.result for e in atlas.entries if e.result is not None}
        failures = {e.speed: f"{e.speed:.3f} m/s: {e.failure}" for e in atlas.entries if e.result is None}
    else:
        for v in speeds:
            at = np.flatnonzero(np.abs(start_from.speeds - v) < 1e-9)
            try:
                best[v] = (verified_result(solver.nlp, start_from.entry(solver.options, int(at[0]))) if at.size
                           else solve_and_verify(solver, v, seeds=start_from))
            except (GaitFailure, ValueError) as exc:
                failures[v] = f"{v:.3f} m/s: {exc}"
    if polish:
        polish_optima(solver, sorted(speeds), best, log, passes=passes,
                      cold_speeds=sorted(speeds) if cold_speeds is None else cold_speeds)
    failures = [f for v, f in sorted(failures.items()) if v not in best]
    if len(best) < 2:
        raise RuntimeError("fewer than two speeds solved; no seed table: " + "; ".join(failures))
    done = [best[v] for v in sorted(best)]
    sols = [r.solution for r in done]
    table = SeedTable(
        speeds=np.array([s.speed for s in sols]), z=np.array([s.z for s in sols]),
        lam_x=np.array([s.lam_x for s in sols]), lam_g=np.array([s.lam_g for s in sols]),
        J=np.array([r.cycle.figures["J"] for r in done]),
        model_sha256=solver.robot.source_sha256, options_sha256=options_sha256(solver.options),
        start_speed=float(start_speed if start_from is None or start_from.another_robot
                          else start_from.start_speed))
    table.picks = interval_picks(solver, table, log)
    return table, failures


def interval_picks(solver, table: SeedTable, log=print) -> np.ndarray:
    """For each interval between neighbouring table speeds, which of its two optima (0 the
    slower, 1 the faster) reaches the interval's middle speed in fewer iterations, as the
    first attempt of a first gait runs (pipeline's WARM_SETTINGS, WARM_BUDGET, screened)
    and verified; a tie, or neither reaching it, keeps the side the sweep came from. The
    sweep's side is not always the better: at 0.8-0.95 m/s the optima above were reached
    from above, and 0.825 m/s from 0.8 stopped at the budget where 0.85 took 12
    iterations (docs/SOLVER.md)."""
    from bipgait_ros.gait.pipeline import WARM_BUDGET, WARM_SETTINGS
    from bipgait_ros.gait.solve import SCREENING
    from bipgait_ros.gait.verify import sample_and_verify

    swept = replace(table, picks=None)
    picks = []
    for k in range(len(table.speeds) - 1):
        middle = float(table.speeds[k] + table.speeds[k + 1]) / 2
        default = int(swept.warm_start(solver.options, middle).speed > middle)
        iterations = []
        for side in (0, 1):
            solution = solver.solve(middle, warm_start=table.entry(solver.options, k + side), settings=WARM_SETTINGS,
                                    budget=WARM_BUDGET, screening=SCREENING)
            ok = solution.report.success and sample_and_verify(solver.nlp, solution).verification["passed"]
            iterations.append(solution.report.iterations if ok else None)
        best = [i for i in iterations if i is not None]
        pick = default if not best or iterations[default] == min(best) else iterations.index(min(best))
        log(f"{middle:.3f} m/s: iterations from {table.speeds[k]:.2f} / {table.speeds[k + 1]:.2f} m/s "
            f"{iterations[0]} / {iterations[1]} (None: not within the budget); picks {table.speeds[k + pick]:.2f}")
        picks.append(pick)
    return np.array(picks, dtype=int)


def polish_optima(solver, speeds: list[float], best: dict, log=print, passes: int = 2,
                  cold_speeds: list[float] = ()) -> None:
    """Improve ``best`` ({speed: GaitResult}) in place: a cold solve at each of
    ``cold_speeds``, then up to ``passes`` passes up and down ``speeds`` warm-starting
    each from its neighbour's entry; a verified result with a lower J replaces the entry."""
    from bipgait_ros.gait.pipeline import GaitFailure, solve_and_verify

    def offer(v, attempt, how):
        try:
            result = attempt()
        except GaitFailure as exc:
            log(f"{v:.3f} m/s {how}: {exc}")
            return False
        j = result.cycle.figures["J"]
        if v in best and j >= best[v].cycle.figures["J"] * (1 - 1e-9):
            log(f"{v:.3f} m/s {how}: J {j:.6g}, kept {best[v].cycle.figures['J']:.6g}")
            return False
        log(f"{v:.3f} m/s {how}: J {j:.6g}" + (f" replaces {best[v].cycle.figures['J']:.6g}" if v in best else ""))
        best[v] = result
        return True

    for v in cold_speeds:
        offer(v, lambda: solve_and_verify(solver, v), "cold")
    for _ in range(passes):
        changed = False
        for order in (speeds, speeds[::-1]):
            for i, v in enumerate(order):
                for nb in order[max(i - 1, 0):i]:
                    if nb in best:
                        warm = best[nb].solution
                        changed |= offer(v, lambda: solve_and_verify(solver, v, warm_start=warm, retry_cold=False),
                                         f"warm from {nb:.3f} m/s")
        if not changed:
            break
