"""A walk: a sequence of verified steps, and the planner that builds it from speed commands.

A :class:`Walk` is what is streamed, recorded and replayed: steps (``steps.Step``: start,
cycle, transition, stop), each with its boundary states. Appending checks the junction
with the last step (state, acceleration, torque and foot-wrench jumps within the
verification tolerances of ``verify.TOLERANCES``) and never changes a step already in
the walk, so what has been streamed stays valid.

:class:`WalkPlanner` turns speed commands into steps. Cycles come from a cache of
verified cycles (from the packaged seed table, else warm from the nearest speed solved);
transitions, starts and stops between cycle speeds on a grid (``speed_resolution``) come
from memory, a step store (``step_cache.py``: the user's and the packaged steps) or a
solve, and are cached under (kind, from speed, to speed, model hash, options). Where one
transition cannot bridge A and B (it fails, or the change exceeds ``max_speed_change``)
the planner chains transitions through intermediate grid speeds (steps at hand first); a
start (from rest) or stop (to rest) is made at the fastest speed from which it is at hand
or feasible, reached by transitions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.pipeline import GaitFailure, GaitResult, solve_and_verify
from bipgait_ros.gait.seeds import find_seed_table
from bipgait_ros.gait.step_cache import PARAMETER_TOLERANCE, StepStore, step_key
from bipgait_ros.gait.steps import (BoundaryState, Step, StepProblem, StepSolvers, solve_problem, start_problem,
                                    step_from_solution, stop_problem, transition_problem)
from bipgait_ros.gait.verify import TOLERANCES

JUNCTION_FAMILIES = ("state_jump", "acceleration_jump", "torque_jump", "force_jump")


class WalkError(ValueError):
    """A step that does not continue the walk (a junction beyond tolerance, a wrong kind)."""


def _foot_wrenches(state: BoundaryState, sole_length: float) -> np.ndarray:
    """Per foot (net x force, net y force, moment about the heel), from the 8 force
    columns and the foot angles q6 (leg 1), q9 (leg 2)."""
    out = []
    for leg, angle in ((0, state.q[5]), (1, state.q[8])):
        hx, hy, tx, ty = state.forces[4 * leg: 4 * leg + 4]
        out += [hx + tx, hy + ty, sole_length * (math.cos(angle) * ty - math.sin(angle) * tx)]
    return np.array(out)


def junction_mismatch(before: Step, after: Step) -> dict:
    """Jumps between the end of ``before`` (in the next frame) and the start of ``after``."""
    a, b = before.exit, after.entry
    l_f = before.robot.foot_geometry.sole_length
    return {
        "state_jump": float(max(np.abs(a.q - b.q).max(), np.abs(a.dq - b.dq).max())),
        "acceleration_jump": float(np.abs(a.ddq - b.ddq).max()),
        "torque_jump": float(np.abs(a.u - b.u).max()),
        "force_jump": float(np.abs(_foot_wrenches(a, l_f) - _foot_wrenches(b, l_f)).max()),
        "rear_step_length": float(abs(before.step_length - after.entry.l_rear)),
    }


def junction_failures(mismatch: dict) -> list[str]:
    out = [f"{k}: {mismatch[k]:.3g} > {TOLERANCES[k][0]:.3g} {TOLERANCES[k][1]}"
           for k in JUNCTION_FAMILIES if mismatch[k] > TOLERANCES[k][0]]
    if mismatch["rear_step_length"] > TOLERANCES["step_length"][0]:
        out.append(f"the step starts with a rear foot placed by a {mismatch['rear_step_length']:.3g} m "
                   "different step length")
    return out


@dataclass
class Walk:
    """Verified steps in order; append-only."""

    steps: list = field(default_factory=list)
    junctions: list = field(default_factory=list)  # mismatch dicts, junction k between steps k and k+1

    def append(self, step: Step) -> None:
        """Add a verified step; :class:`WalkError` if it does not continue the walk."""
        if not step.verification.get("passed", False):
            raise WalkError(f"the {step.kind} step failed its own verification: {step.verification['failures']}")
        if self.steps:
            if self.steps[-1].kind == "stop" and step.kind != "start":
                raise WalkError(f"after a stop the walk continues with a start step, not a {step.kind} step")
            mismatch = junction_mismatch(self.steps[-1], step)
            failures = junction_failures(mismatch)
            if failures:
                raise WalkError(f"step {len(self.steps)} ({step.kind}) does not continue step "
                                f"{len(self.steps) - 1} ({self.steps[-1].kind}): " + "; ".join(failures))
            self.junctions.append(mismatch)
        elif step.kind not in ("start", "cycle"):
            raise WalkError(f"a walk begins with a start or cycle step, not a {step.kind} step")
        self.steps.append(step)

    def extend(self, steps) -> None:
        """Append all of ``steps`` or none (a failed junction leaves the walk as it was)."""
        trial = Walk(list(self.steps), list(self.junctions))
        for step in steps:
            trial.append(step)
        self.steps, self.junctions = trial.steps, trial.junctions

    @property
    def start_times(self) -> np.ndarray:
        """Walk time at which each step starts (s)."""
        return np.concatenate([[0.0], np.cumsum([s.step_time for s in self.steps])])[:-1]

    @property
    def x_offsets(self) -> np.ndarray:
        """World x of each step's frame origin (its front heel at (i)): the sum of the
        lengths of the steps before."""
        return np.concatenate([[0.0], np.cumsum([s.step_length for s in self.steps])])[:-1]

    @property
    def duration(self) -> float:
        return float(sum(s.step_time for s in self.steps))

    def verify(self) -> dict:
        """Every step's own verification and every junction, re-checked."""
        failures = []
        for k, step in enumerate(self.steps):
            if not step.verification["passed"]:
                failures.append(f"step {k} ({step.kind}): " + "; ".join(step.verification["failures"]))
        worst = {name: 0.0 for name in JUNCTION_FAMILIES}
        for k in range(len(self.steps) - 1):
            mismatch = junction_mismatch(self.steps[k], self.steps[k + 1])
            failures += [f"junction {k}/{k + 1}: {f}" for f in junction_failures(mismatch)]
            for name in JUNCTION_FAMILIES:
                worst[name] = max(worst[name], mismatch[name])
        return {"passed": not failures, "failures": failures, "worst_junction": worst,
                "steps": len(self.steps)}

    def summary(self) -> list[dict]:
        """walk.json's per-step rows."""
        rows = []
        for k, step in enumerate(self.steps):
            f = step.figures
            rows.append({
                "index": k, "kind": step.kind, "from_speed": step.from_speed, "to_speed": step.to_speed,
                "mean_speed": f["speed"], "step_length": step.step_length, "start_time": float(self.start_times[k]),
                "durations": list(step.durations), "step_time": step.step_time, "J": f["J"],
                "energy": f["energy_per_step"], "verified": bool(step.verification["passed"]),
                "worst_violation": {"family": step.verification["worst_family"],
                                    "fraction_of_tolerance": step.verification["worst_fraction"]},
                "junction_before": self.junctions[k - 1] if k > 0 else None,
                "solver": {"status": step.solution.report.status, "iterations": step.solution.report.iterations,
                           "solve_time_s": step.solution.report.solve_time_s,
                           "initial_guess": step.solution.initial_guess},
            })
        return rows


def _grid(speed: float, resolution: float) -> float:
    return round(round(speed / resolution) * resolution, 6)


class WalkPlanner:
    """Steps from speed commands, with caches of cycles and transitions.

    ``min_speed``/``max_speed``: the commandable range; ``speed_resolution``: the grid
    on which cycles are solved (commands are rounded to it); ``max_speed_change``: the
    largest speed change one transition step is asked to make (larger changes are chained;
    a failed transition is split in two as well). ``store``: a persistent
    :class:`~bipgait_ros.gait.step_cache.StepStore` of solved steps (default: the
    packaged steps only, nothing written). Cycles start from the packaged seed table
    where it fits (``seeds.py``), else from the nearest cycle solved.
    """

    def __init__(self, solvers: StepSolvers, min_speed: float = 0.2, max_speed: float = 1.6,
                 speed_resolution: float = 0.1, max_speed_change: float = 0.2, log=lambda msg: None,
                 store: StepStore | None = None):
        self.solvers = solvers
        self.min_speed, self.max_speed = min_speed, max_speed
        self.resolution, self.max_change = speed_resolution, max_speed_change
        self.log = log
        self.store = store if store is not None else StepStore()
        self.cycles: dict[float, GaitResult] = {}
        self.transitions: dict[tuple, Step] = {}
        self.failed: dict[tuple, str] = {}
        self._seeds = None

    # -- caches ---------------------------------------------------------------------------
    def key(self, kind: str, from_speed: float, to_speed: float) -> tuple:
        """Cache key of a step: (kind, from, to, model hash, options)."""
        options: GaitOptions = self.solvers.options
        return (kind, from_speed, to_speed, self.solvers.robot.source_sha256, tuple(sorted(options.as_dict().items())))

    def store_key(self, kind: str, from_speed: float, to_speed: float):
        """The step store's key of a step (``step_cache.StepKey``)."""
        return step_key(kind, from_speed, to_speed, self.solvers.robot.source_sha256, self.solvers.options)

    def check_speed(self, speed: float) -> float:
        """A commanded speed on the grid, or ValueError saying what is valid (0 = stop)."""
        if not isinstance(speed, (int, float)) or not math.isfinite(speed):
            raise ValueError(f"speed must be a finite number in m/s, got {speed!r}")
        if speed == 0.0:
            return 0.0
        if not self.min_speed <= speed <= self.max_speed:
            raise ValueError(f"speed {speed} m/s is out of range: give 0 (stop) or a speed in "
                             f"[{self.min_speed}, {self.max_speed}] m/s")
        return _grid(speed, self.resolution)

    def grid_speeds(self, a: float, b: float) -> list[float]:
        """The grid speeds from a to b, both included, in that order."""
        step = math.copysign(self.resolution, b - a)
        return [_grid(a + k * step, self.resolution) for k in range(int(round(abs(b - a) / self.resolution)) + 1)]

    def cycle(self, speed: float) -> GaitResult:
        if speed not in self.cycles:
            if self._seeds is None:
                self._seeds = find_seed_table(self.solvers.robot.source_sha256, self.solvers.options,
                                              self.solvers.cycle.nlp)[0] or False
            near = min(self.cycles, key=lambda v: abs(v - speed)) if self.cycles else None
            seeded = bool(self._seeds) and self._seeds.covers(speed)
            self.log(f"cycle {speed:.2f} m/s" + (" (seed table)" if seeded else f" (warm from {near:.2f})"
                                                 if near is not None else " (cold)"))
            self.cycles[speed] = solve_and_verify(self.solvers.cycle, speed, seeds=self._seeds or None,
                                                  warm_start=self.cycles[near].solution if near is not None else None)
        return self.cycles[speed]

    def _stored(self, kind: str, problem: StepProblem, a: float, b: float):
        """(a verified stored step of this problem or None, a stored optimum to warm-start from or None)."""
        warm = None
        for path, solution in self.store.load(self.store_key(kind, a, b), problem.nlp):
            if np.abs(solution.parameters - problem.p).max() > PARAMETER_TOLERANCE:
                warm = warm or solution  # other boundary states (other cycles): a warm start at most
                continue
            try:
                return step_from_solution(problem, solution), None
            except GaitFailure as exc:
                self.log(f"stored {problem.label} not used: {exc}")
        return None, warm

    def _cached(self, kind: str, a: float, b: float, problem) -> Step:
        key = self.key(kind, a, b)
        if key in self.failed:
            raise GaitFailure("infeasible", self.failed[key])
        if key in self.transitions:
            return self.transitions[key]
        problem = problem()
        step, warm = self._stored(kind, problem, a, b)
        if step is not None:
            self.log(f"{problem.label}: stored step")
            self.transitions[key] = step
            return step
        if warm is None and kind != "transition":
            foreign = self.store.of_another_robot(self.store_key(kind, a, b), problem.nlp)
            if foreign:
                # A robot file changed by its users: the same step of another robot file (the
                # packaged one) with its multipliers. Trunk 72 kg / ankle 150 N m: the start
                # into 0.4 m/s in 22 / 18 iterations, where its own guess failed after 765;
                # the stop from 0.4 in 65 / 106 against 283 / 468 (docs/WALKING.md).
                path, solution = foreign[0]
                problem.start_first(solution.z, f"the {problem.label} of another robot file ({path.name})",
                                    (solution.lam_x, solution.lam_g))
            else:
                # Start and stop steps also start from the step of the same kind nearest in
                # speeds (their own guesses are poor). Transitions do not: from their own
                # start (transition_problem) 0.4 -> 0.5 m/s takes 34 iterations, warm from the
                # 0.5 -> 0.6 optimum and its multipliers it found none in 400 (docs/WALKING.md).
                same = [s for k, s in self.transitions.items() if k[0] == kind]
                near = min(same, key=lambda s: abs(s.from_speed - a) + abs(s.to_speed - b)) if same else None
                warm = near.solution if near is not None else None
        if warm is not None:
            # Another step's optimum is the first guess, without its multipliers (into the
            # polished table's 0.4 m/s cycle the start took 112 iterations from the previous
            # start's optimum, 200 with its multipliers, and was infeasible from its own
            # guess after 514); the problem's own guesses follow if it fails.
            source = warm.notes.get("label") or warm.notes.get("stored", "a stored step")
            problem.start_first(warm.z, f"the optimum of {source}")
        self.log(f"{problem.label} (from {problem.origin})")
        try:
            step = solve_problem(problem)
        except GaitFailure as exc:
            self.failed[key] = str(exc)
            raise
        self.transitions[key] = step
        path = self.store.save(self.store_key(kind, a, b), step.solution)
        if path is not None:
            self.log(f"{problem.label}: stored in {path}")
        return step

    def transition(self, a: float, b: float) -> Step:
        return self._cached("transition", a, b,
                            lambda: transition_problem(self.solvers, self.cycle(a), self.cycle(b)))

    def start(self, b: float) -> Step:
        return self._cached("start", 0.0, b, lambda: start_problem(self.solvers, self.cycle(b)))

    def stop(self, a: float) -> Step:
        return self._cached("stop", a, 0.0, lambda: stop_problem(self.solvers, self.cycle(a)))

    def cycle_step(self, speed: float) -> Step:
        return Step.from_cycle(self.cycle(speed))

    # -- routes ---------------------------------------------------------------------------
    def bridge(self, a: float, b: float) -> list[Step]:
        """Transition steps from cycle speed a to b: one if it is feasible and within
        ``max_speed_change``, else a chain through the grid speed in the middle. A chain of
        grid steps all at hand (solved or stored) is preferred to one step that is not."""
        if a == b:
            return []
        grid = self.grid_speeds(a, b)
        if (len(grid) > 2 and not self.available("transition", a, b)
                and all(self.available("transition", x, y) for x, y in zip(grid, grid[1:]))):
            return [self.transition(x, y) for x, y in zip(grid, grid[1:])]
        if abs(b - a) <= self.max_change + 1e-9:
            try:
                return [self.transition(a, b)]
            except GaitFailure as exc:
                if abs(b - a) <= self.resolution + 1e-9:
                    raise GaitFailure(exc.reason, f"no transition {a:.2f} -> {b:.2f} m/s, one grid step "
                                      f"apart: {exc}") from exc
                self.log(f"transition {a:.2f} -> {b:.2f} m/s not feasible; chaining")
        middle = _grid(0.5 * (a + b), self.resolution)
        if middle in (a, b):
            middle = _grid(a + math.copysign(self.resolution, b - a), self.resolution)
        return self.bridge(a, middle) + self.bridge(middle, b)

    def available(self, kind: str, a: float, b: float) -> bool:
        """Whether a step is at hand without a solve: solved in this process or stored
        (the check of its boundary states and its verification come when it is used)."""
        key = self.key(kind, a, b)
        return key in self.transitions or (key not in self.failed and bool(self.store.paths(self.store_key(kind, a, b))))

    def _speeds_to_try(self, kind: str, top: float) -> list[float]:
        """Grid speeds from ``top`` down to min_speed for a start into or a stop from them:
        those whose step is at hand first (a stop from 0.8 m/s through the packaged 0.4
        m/s stop takes transitions of seconds, not a stop solve of a minute), then those
        whose step another robot file with these options has (a changed robot file's
        start from the packaged one's: a second, where its own guess fails after a
        minute), fastest first."""
        speeds, v = [], top
        while v >= self.min_speed - 1e-9:
            speeds.append(v)
            v = _grid(v - self.resolution, self.resolution)
        ends = {"start": lambda v: (0.0, v), "stop": lambda v: (v, 0.0)}[kind]
        return sorted(speeds, key=lambda v: (not self.available(kind, *ends(v)),
                                             not self.of_another_robot(kind, *ends(v))))

    def of_another_robot(self, kind: str, a: float, b: float) -> bool:
        """Whether another robot file with these options has this step stored (a start for it)."""
        return self.store.has_another_robots(self.store_key(kind, a, b))

    def route(self, a: float, b: float) -> list[Step]:
        """The steps from cycle speed a to b, either of them 0 for rest: a start, a stop,
        or transitions (none if a == b)."""
        if a == b:
            return []
        if a == 0.0:
            return self.start_to(b)
        if b == 0.0:
            return self.stop_from(a)
        return self.bridge(a, b)

    def start_to(self, b: float) -> list[Step]:
        """From rest to cycle speed b: a start into the fastest speed <= b it can reach
        (one at hand first), then transitions."""
        failure = None
        for v in self._speeds_to_try("start", b):
            try:
                return [self.start(v)] + self.bridge(v, b)
            except GaitFailure as exc:
                failure = exc
        raise GaitFailure(failure.reason, f"no start step into any speed up to {b:.2f} m/s: {failure}") from failure

    def stop_from(self, a: float) -> list[Step]:
        """From cycle speed a to rest: transitions down to the fastest speed <= a from which
        a stop is feasible (one at hand first), then the stop. The way down is the fewest
        transitions at hand where they reach there (:meth:`fewest_down`: a stop command
        brings the robot to rest in as few steps as the stored and solved steps allow;
        from 1.6 m/s through the packaged 1.6 -> 1.2 -> 0.4 m/s, two transitions before the
        stop instead of twelve), else :meth:`bridge`."""
        failure = None
        for v in self._speeds_to_try("stop", a):
            try:
                stop = self.stop(v)
                try:
                    down = self.fewest_down(a, v)
                except GaitFailure as exc:  # a stored step of other cycles whose solve failed
                    self.log(f"the fewest steps down from {a:.2f} m/s failed ({exc}); bridging")
                    down = None
                return (down if down is not None else self.bridge(a, v)) + [stop]
            except GaitFailure as exc:
                failure = exc
        raise GaitFailure(failure.reason, f"no stop step from any speed up to {a:.2f} m/s: {failure}") from failure

    def fewest_down(self, a: float, v: float) -> list[Step] | None:
        """The fewest transitions at hand (:meth:`available`) from cycle speed a down to v,
        each slowing down, the gentler first step where several routes are as short; None
        if those at hand do not reach v."""
        speeds = self.grid_speeds(v, a)
        at_hand = {(x, y) for i, x in enumerate(speeds) for y in speeds[:i] if self.available("transition", x, y)}
        steps_to_v = {v: 0}  # fewest transitions at hand from a speed to v
        for x in speeds[1:]:
            reach = [steps_to_v[y] for y in steps_to_v if (x, y) in at_hand]
            if reach:
                steps_to_v[x] = 1 + min(reach)
        if a not in steps_to_v:
            return None
        route, x = [], a
        while x != v:
            y = max(y for y in steps_to_v if steps_to_v[y] == steps_to_v[x] - 1 and (x, y) in at_hand)
            route.append(self.transition(x, y))
            x = y
        return route


def parse_plan(spec: str) -> list[tuple[int, float]]:
    """'0:0.4,3:0.8,12:0' -> [(0, 0.4), (3, 0.8), (12, 0.0)]: at step index k, command v."""
    plan = []
    for item in spec.split(","):
        try:
            k, v = item.split(":")
            plan.append((int(k), float(v)))
        except ValueError:
            raise ValueError(f"plan item {item!r}: give STEP:SPEED, e.g. 0:0.4,3:0.8,12:0") from None
    indices = [k for k, _ in plan]
    if not plan or indices[0] != 0 or any(b <= a for a, b in zip(indices, indices[1:])):
        raise ValueError("a plan starts at step 0 and its step indices increase: e.g. 0:0.4,3:0.8,12:0")
    if plan[0][1] == 0.0:
        raise ValueError("a walk starts from rest: the command at step 0 must be a speed > 0")
    if plan[-1][1] != 0.0:
        raise ValueError("a plan ends with a stop (speed 0), e.g. ...,12:0")
    return plan


def plan_walk(planner: WalkPlanner, plan: list[tuple[int, float]]) -> Walk:
    """The walk a plan commands, from rest: at step index k the command v takes effect
    (the steps a command needs, e.g. a chain of transitions, run on from there; a later
    command takes over at the first step boundary at or after its index)."""
    commands = [(k, planner.check_speed(v)) for k, v in plan]
    walk = Walk()
    speed = 0.0  # the cycle speed at the end of the walk so far; 0 = at rest
    for n, (k, target) in enumerate(commands):
        until = commands[n + 1][0] if n + 1 < len(commands) else None
        walk.extend(planner.route(speed, target))
        speed = target
        while until is not None and len(walk.steps) < until and speed != 0.0:  # walk on in this gait
            walk.append(planner.cycle_step(speed))
    return walk
