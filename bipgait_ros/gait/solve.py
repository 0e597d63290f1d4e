"""Solving the step NLP with IPOPT (exact derivatives from CasADi), cold or warm.

The solver object is built once per (robot, options) and reused for every speed: the
speed is an NLP parameter. Results are deterministic: IPOPT with MUMPS is run with
fixed options from a deterministic guess.
"""
from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from bipgait_ros.gait.derivatives import StructuredDerivatives
from bipgait_ros.gait.guess import GuessShape, initial_guess
from bipgait_ros.gait.ipm import STOPPED as IPM_STOPPED
from bipgait_ros.gait.ipm import CondensedIPM, IpmOptions
from bipgait_ros.gait.nlp import CYCLE_STEP, GaitNLP, GaitOptions, StepKind
from bipgait_ros.model.robot import RobotParams

IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

WARM_MAX_ITER = 400
"""A warm start converges in tens of iterations; past this it is abandoned for a cold one."""


NLPSOL_OPTIONS = {"print_time": False, "calc_lam_p": False}
"""calc_lam_p off: nothing reads the speed's multiplier."""


@dataclass(frozen=True)
class WarmSettings:
    """How IPOPT starts from an earlier optimum (docs/SOLVER.md, "Robust warm starts").

    Solver policy, not part of the problem: kept out of :class:`GaitOptions` (whose hash
    keys the cache, the seed table and the packaged steps).
    """

    name: str
    multipliers: bool = True
    """Start at the optimum's primal-dual point (``warm_start_init_point``); False: the
    optimum is a plain primal guess under the cold settings (bound_push 1e-2, mu from 0.1)."""
    push: float = 1e-9
    """warm_start_bound_push, _slack_bound_push and _mult_bound_push (the _frac's stay 1e-3)."""
    mu_init: float | None = None
    mu_strategy: str = "adaptive"

    def ipopt_options(self) -> dict:
        if not self.multipliers:
            return {}
        out = {"warm_start_init_point": "yes", "warm_start_bound_push": self.push,
               "warm_start_slack_bound_push": self.push, "warm_start_mult_bound_push": self.push,
               "mu_strategy": self.mu_strategy}
        if self.mu_init is not None:
            out["mu_init"] = self.mu_init
        return out


WARM_PRIMAL_DUAL = WarmSettings("primal-dual, pushes 1e-9")
"""The warm start of every earlier session: the optimum's primal-dual point barely pushed
into the interior, the adaptive barrier from there."""


@dataclass(frozen=True)
class Budget:
    """Where a solve stops short of IPOPT's own limits: after ``iterations`` IPOPT
    iterations or ``seconds`` of wall time, whichever comes first (None: no limit). The
    time limit is for the pathological case: a warm start whose iterations turned 20-30x
    dearer than usual (MUMPS and inertia corrections on a near-singular KKT system:
    149 iterations in 179 s, bench_warm.py 2026-12-18)."""

    iterations: int | None = None
    seconds: float | None = None

    def remaining(self, done: int, spent_s: float) -> "Budget":
        """What is left after ``done`` iterations and ``spent_s`` seconds."""
        return Budget(None if self.iterations is None else max(self.iterations - done, 0),
                      None if self.seconds is None else max(self.seconds - spent_s, 0.0))

    def exceeded(self, done: int, elapsed_s: float) -> bool:
        return ((self.iterations is not None and done >= self.iterations)
                or (self.seconds is not None and elapsed_s >= self.seconds))

    def __str__(self) -> str:
        parts = ([f"{self.iterations} iterations"] if self.iterations is not None else []) + (
            [f"{self.seconds:g} s"] if self.seconds is not None else [])
        return " or ".join(parts) or "none"


@dataclass(frozen=True)
class Screening:
    """Constraint screening (issue 12; docs/SOLVER.md, "Constraint screening").

    IPOPT sees the equalities and only the inequality rows near their bounds at the
    start (and, for a warm start, at the optimum it was moved from: moving an optimum to
    another speed rescales its times, which moves the forces away from their bounds where
    the new optimum finds them again): of the ~3260 inequality rows of a cycle, 30 or so
    are active at an optimum and 400-1000 lie within 0.1 of a bound (rows are scaled:
    torques by their limits, forces by the weight, clearances by 5 cm, angles in rad).
    IPOPT's own work per iteration is then 4.5-8x smaller, an iteration ~2.5x cheaper
    (docs/SOLVER.md). After a solve every row is evaluated: where a dropped row is
    violated, it and the rows near their bounds there are added and IPOPT restarts warm
    from the point it reached, for at most ``rounds`` rounds, and then on the whole
    problem. A result with no dropped row violated is a KKT point of the whole NLP (the
    dropped rows hold with zero multipliers); the 1 kHz verification judges it as any.
    """

    margin: float = 0.1
    """Scaled distance to a bound under which an inequality row is imposed."""
    joint_margin: float = 0.3
    """The same for the joint bounds, rad: the splines' angles swing further between
    neighbouring speeds than the other rows move (0.25 rad past a bound 0.16 rad away,
    0.3 -> 0.25 m/s, when screened at 0.1)."""
    rounds: int = 3

    def rows(self, nlp: GaitNLP, g: list, imposed=None, lam_g=None) -> np.ndarray:
        """The rows to impose at points whose constraint values are ``g`` (a list): the
        equalities, the rows within ``margin`` of a bound or violated at any of them, the
        rows active in ``lam_g`` (ACTIVE_MULTIPLIER), and those ``imposed`` already."""
        keep = nlp.lbg == nlp.ubg
        margin = np.where(nlp.g_family == "joint_bounds", self.joint_margin, self.margin)
        for values in g:
            keep |= np.minimum(values - nlp.lbg, nlp.ubg - values) < margin
        if lam_g is not None and lam_g.size:  # IPOPT's multipliers are never exactly zero
            keep |= np.abs(lam_g) > ACTIVE_MULTIPLIER * np.max(np.abs(lam_g))
        if imposed is not None:
            keep[imposed] = True
        return np.flatnonzero(keep)


ACTIVE_MULTIPLIER = 1e-5
"""A row whose multiplier exceeds this share of the largest one is imposed as active."""

SCREENING = Screening()

SCREENED_SOLVERS = 16
"""IPOPT instances kept per solver for screened row sets (a few milliseconds to build)."""


@dataclass(frozen=True)
class Progress:
    """What a running solve reports once per IPOPT iteration."""

    iteration: int
    cost: float               # J (eq. 58), N^2 m^2 s
    constraint_violation: float
    elapsed_s: float


@dataclass
class SolverReport:
    name: str
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    setup_time_s: float
    message: str = ""
    evaluation_time_s: float | None = None  # of solve_time_s: f, g and their derivatives (the rest
                                            # is IPOPT's linear algebra and bookkeeping)


@dataclass
class GaitSolution:
    """The unknowns z at the end of a solve, with how they were obtained."""

    speed: float
    z: np.ndarray
    report: SolverReport
    options: GaitOptions
    initial_guess: str
    lam_x: np.ndarray | None = None   # IPOPT's multipliers, for warm starts
    lam_g: np.ndarray | None = None
    notes: dict = field(default_factory=dict)  # JSON-safe facts for gait.json (multi-start spread)
    parameters: np.ndarray | None = None  # the NLP parameter of a non-periodic step (its boundary)

    @property
    def step_length(self) -> float:
        return float(self.speed * (self.z[0] + self.z[1]))


def rescaled_warm_start(nlp: GaitNLP, warm: GaitSolution, speed: float) -> np.ndarray:
    """Core unknowns w of an earlier optimum moved to the new speed: same step length,
    rescaled times.

    Keeping l_s and the postures while scaling T_DS, T_SS by V_old / V_new keeps
    eq. (52) and the transition geometry; hip rates scale with the speed.
    """
    w = warm.z[: nlp.n_w].copy()
    ratio = warm.speed / speed
    w[0:2] *= ratio
    xb = nlp.slices["x_b"]
    w[xb.start + 8: xb.stop] /= ratio
    return nlp.within_bounds(w)


class SolveCancelled(RuntimeError):
    """The caller asked the running solve to stop."""


class _IterationCallback(ca.Callback):
    """IPOPT's intermediate callback: progress reports and cooperative cancellation."""

    def __init__(self, nlp: GaitNLP, rows=None):
        ca.Callback.__init__(self)
        rows = slice(None) if rows is None else rows
        self.nx = nlp.n_z
        self.lbg, self.ubg = nlp.lbg[rows], nlp.ubg[rows]
        self.ng = len(self.lbg)
        self.cost_scale = nlp.cost_scale
        self.on_progress: Callable[[Progress], None] | None = None
        self.cancel: threading.Event | None = None
        self.budget: Budget | None = None
        self.iteration = self.offset = 0
        self.started = time.perf_counter()
        self.construct("iteration_callback", {})

    def reset(self, on_progress, cancel, budget=None, offset: int = 0):
        """``offset``: iterations of earlier screening rounds, counted on in progress reports."""
        self.on_progress, self.cancel, self.budget, self.offset = on_progress, cancel, budget, offset
        self.iteration = 0
        self.started = time.perf_counter()

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        self.iteration += 1
        if self.on_progress is not None:
            g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
            violation = float(np.max(np.concatenate([self.lbg - g, g - self.ubg, [0.0]])))
            cost = float(arg[ca.nlpsol_out().index("f")]) * self.cost_scale
            self.on_progress(Progress(self.offset + self.iteration, cost, violation,
                                      time.perf_counter() - self.started))
        stop = self.cancel is not None and self.cancel.is_set()
        # the first call reports IPOPT's iteration 0
        over = self.budget is not None and self.budget.exceeded(self.iteration - 1,
                                                                time.perf_counter() - self.started)
        return [1 if stop or over else 0]


class GaitSolver:
    """IPOPT on a :class:`GaitNLP`; build once, solve many speeds (or boundary states)."""

    name = "ipopt"

    def __init__(self, robot: RobotParams, options: GaitOptions = GaitOptions(), nlp: GaitNLP | None = None,
                 compile_dir=None, kind: StepKind = CYCLE_STEP):
        started = time.perf_counter()
        self.robot = robot
        self.options = options
        self.nlp = nlp or GaitNLP(robot, options, kind=kind)
        self.derivatives = StructuredDerivatives(self.nlp, compile_dir)
        self.nlp.use_compiled_instants(self.derivatives.value_blocks)  # the 1 kHz verification's
        self._callback = _IterationCallback(self.nlp)
        self._screened: OrderedDict = OrderedDict()
        self._ipopt = {
            "print_level": 0,
            "tol": options.tol,
            "max_iter": options.max_iter,
            "mu_strategy": "adaptive",
            "sb": "yes",
        }
        # Every IPOPT instance shares the derivatives assembled from per-instant blocks
        # (derivatives.py); one instance per set of warm-start settings, made when first used.
        self._common = {**NLPSOL_OPTIONS, "iteration_callback": self._callback}
        self._solvers: dict[WarmSettings | None, ca.Function] = {}
        self._solver = self._ipopt_solver(None)
        self.setup_time_s = time.perf_counter() - started
        self._lock = threading.Lock()

    @staticmethod
    def _instance_key(settings: WarmSettings | None) -> WarmSettings | None:
        """Which IPOPT instance runs ``settings``: None, the cold one, also for a warm start
        without multipliers."""
        return settings if settings is not None and settings.multipliers else None

    def _ipopt_options(self, key: WarmSettings | None) -> dict:
        ipopt = dict(self._ipopt)
        if key is not None:
            ipopt.update(max_iter=min(self.options.max_iter, WARM_MAX_ITER), **key.ipopt_options())
        return ipopt

    def _ipopt_solver(self, settings: WarmSettings | None) -> ca.Function:
        """IPOPT with the cold settings (None, or a warm start without multipliers) or
        ``settings``' warm-start options."""
        key = self._instance_key(settings)
        if key not in self._solvers:
            name = "gait" if key is None else f"gait_warm{len(self._solvers)}"
            nlp, derivatives = self.derivatives.restricted()
            self._solvers[key] = ca.nlpsol(name, "ipopt", nlp,
                                           {"ipopt": self._ipopt_options(key), **self._common, **derivatives})
        return self._solvers[key]

    def _screened_solver(self, settings: WarmSettings | None, rows: np.ndarray):
        """(IPOPT, its iteration callback) on the NLP restricted to the constraint ``rows``."""
        key = (self._instance_key(settings), rows.tobytes())
        if key in self._screened:
            self._screened.move_to_end(key)
            return self._screened[key]
        nlp, derivatives = self.derivatives.restricted(rows)
        callback = _IterationCallback(self.nlp, rows)
        solver = ca.nlpsol(f"gait_screened{len(self._screened)}", "ipopt", nlp,
                           {"ipopt": self._ipopt_options(key[0]), **NLPSOL_OPTIONS,
                            "iteration_callback": callback, **derivatives})
        self._screened[key] = (solver, callback)
        if len(self._screened) > SCREENED_SOLVERS:
            self._screened.popitem(last=False)
        return solver, callback

    def constraint_values(self, z, p) -> np.ndarray:
        """g of the whole NLP at ``z``."""
        return np.array(self.derivatives.g(z, p)).ravel()

    def cold_guess(self, speed: float, shape: GuessShape = GuessShape()) -> np.ndarray:
        return self.nlp.lift(initial_guess(self.nlp, speed, shape), speed)

    def solve(
        self,
        speed: float,
        warm_start: GaitSolution | None = None,
        shape: GuessShape = GuessShape(),
        on_progress: Callable[[Progress], None] | None = None,
        cancel: threading.Event | None = None,
        settings: WarmSettings = WARM_PRIMAL_DUAL,
        budget: Budget | None = None,
        screening: Screening | None = None,
    ) -> GaitSolution:
        """Solve at ``speed`` from ``warm_start`` (an earlier solution, started as
        ``settings`` say) or a cold guess; stop at ``budget`` if given.

        Raises :class:`SolveCancelled` if ``cancel`` is set during the solve.
        """
        if not math.isfinite(speed) or speed <= 0.0:
            raise ValueError(f"speed must be a positive finite number, got {speed}")
        if not self.nlp.kind.periodic:
            raise ValueError(f"solve() is for cycle steps; this solver's NLP is a {self.nlp.kind.name} step")
        multipliers, also_near = None, ()
        if warm_start is not None:
            if warm_start.options != self.options or len(warm_start.z) != self.nlp.n_z:
                raise ValueError("the warm start was solved with other options (knots, split, ...)")
            z0 = self.nlp.lift(rescaled_warm_start(self.nlp, warm_start, speed), speed)
            origin = warm_start.notes.get("seed_table") or f"warm start from {warm_start.speed:.3f} m/s"
            if not settings.multipliers:
                origin += " (plain guess)"
            elif warm_start.lam_g is not None and warm_start.lam_x is not None:
                multipliers = (warm_start.lam_x, warm_start.lam_g)
            if screening is not None:
                also_near = (self.constraint_values(warm_start.z, warm_start.speed),)
        else:
            z0, origin = self.cold_guess(speed, shape), f"cold guess {shape}"
        return self.solve_parameters(speed, z0, origin, multipliers, on_progress, cancel, speed=speed,
                                     settings=settings, budget=budget, screening=screening, also_near=also_near)

    def solve_parameters(self, p, z0, origin: str, multipliers=None, on_progress=None, cancel=None,
                         speed: float | None = None, settings: WarmSettings = WARM_PRIMAL_DUAL,
                         budget: Budget | None = None, screening: Screening | None = None,
                         also_near=()) -> GaitSolution:
        """IPOPT from z0 at NLP parameter ``p`` (any kind of step); ``multipliers`` =
        (lam_x, lam_g) of an earlier solve switch to the warm-start ``settings``. At
        ``budget`` the solve stops (status User_Requested_Stop, said in the report's
        message). With ``screening``, IPOPT sees only the constraint rows it selects
        (:class:`Screening`) at z0 and at the points whose constraint values are
        ``also_near``, in rounds until no dropped row is violated.

        Raises :class:`SolveCancelled` if ``cancel`` is set during the solve.
        """
        budget = budget or Budget()
        rows, rounds, z, lam = None, [], np.asarray(z0, dtype=float), multipliers
        if screening is not None:
            rows = screening.rows(self.nlp, [self.constraint_values(z, p)] + list(also_near),
                                  lam_g=None if lam is None else lam[1])
        while True:
            done, spent = sum(r["iterations"] for r in rounds), sum(r["solve_s"] for r in rounds)
            left = budget.remaining(done, spent)
            sol, stats, elapsed = self._run(p, z, lam, settings, rows, on_progress, cancel, left, offset=done)
            rounds.append({"rows": len(self.nlp.lbg) if rows is None else len(rows), "status": stats["return_status"],
                           "iterations": int(stats["iter_count"]), "solve_s": elapsed,
                           "evaluation_s": sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_")),
                           **({"fallback": stats["fallback"]} if "fallback" in stats else {})})
            z = np.array(sol["x"]).ravel()
            lam_g = np.array(sol["lam_g"]).ravel()
            if rows is not None:
                lam_g = _scattered(lam_g, rows, len(self.nlp.lbg))
            lam = (np.array(sol["lam_x"]).ravel(), lam_g)
            if rows is None or stats["return_status"] not in IPOPT_SUCCESS:
                break
            g = self.constraint_values(z, p)
            dropped = np.delete(np.arange(len(g)), rows)  # (setdiff1d imports numpy.ma: 56 ms once)
            tol = self.options.tol  # as far as IPOPT relaxes the bounds of the imposed rows
            violated = dropped[(g[dropped] < self.nlp.lbg[dropped] - tol) | (g[dropped] > self.nlp.ubg[dropped] + tol)]
            rounds[-1]["violated"] = int(violated.size)
            if violated.size == 0:
                break
            # a dropped row crossed its bound: impose it and the rows near theirs now, and go
            # on from here; past the last round, the whole problem
            rows = None if len(rounds) >= screening.rounds else screening.rows(self.nlp, [g], imposed=rows)
            if not settings.multipliers:  # the next round starts from this one's primal-dual point
                settings = WARM_PRIMAL_DUAL
        status = rounds[-1]["status"]
        if status == "User_Requested_Stop" and cancel is not None and cancel.is_set():
            raise SolveCancelled(f"solve ({origin}) cancelled after {sum(r['iterations'] for r in rounds)} iterations")
        stopped = status == "User_Requested_Stop" and budget != Budget()
        report = SolverReport(
            name=self.name, status=status, success=status in IPOPT_SUCCESS,
            iterations=sum(r["iterations"] for r in rounds), solve_time_s=sum(r["solve_s"] for r in rounds),
            setup_time_s=self.setup_time_s, evaluation_time_s=sum(r["evaluation_s"] for r in rounds),
            message="; ".join([f"stopped at its budget of {budget}"] * stopped + [r["fallback"] for r in rounds
                                                                                   if "fallback" in r]),
        )
        notes = {} if screening is None else {"screening": rounds}
        if speed is None:  # a non-periodic step: its mean speed, l_s / step time
            durations = z[: len(self.nlp.phase_keys)]
            speed = float(self.nlp.boundary(np.asarray(p, dtype=float))["l_s"]) / float(durations.sum())
        return GaitSolution(speed, z, report, self.options, origin, lam_x=lam[0], lam_g=lam[1], notes=notes,
                            parameters=None if self.nlp.kind.periodic else np.asarray(p, dtype=float))

    def _run(self, p, z0, multipliers, settings, rows, on_progress, cancel, budget: Budget, offset: int):
        """One IPOPT run on the whole NLP (``rows`` None) or on its ``rows``."""
        extra = {} if multipliers is None else {
            "lam_x0": multipliers[0], "lam_g0": multipliers[1] if rows is None else multipliers[1][rows]}
        key = None if multipliers is None else settings
        with self._lock:  # one IPOPT run at a time per solver object (and one instance per settings)
            if rows is None:
                solver, callback = self._ipopt_solver(key), self._callback
            else:
                solver, callback = self._screened_solver(key, rows)
            callback.reset(on_progress, cancel, budget, offset)
            lbg, ubg = (self.nlp.lbg, self.nlp.ubg) if rows is None else (self.nlp.lbg[rows], self.nlp.ubg[rows])
            started = time.perf_counter()
            sol = solver(x0=z0, p=p, lbx=self.nlp.lbz, ubx=self.nlp.ubz, lbg=lbg, ubg=ubg, **extra)
            elapsed = time.perf_counter() - started
            return sol, solver.stats(), elapsed


IPM_MAX_ITER = 150
"""Where the condensed interior-point method hands over to IPOPT: from their bridge
guesses the transitions between neighbouring atlas speeds took it 30-123 iterations,
median 50 (docs/SOLVER.md)."""

IPM_INSTANCES = 16
"""Interior-point instances kept per solver (one per set of screened rows)."""


class CondensedSolver(GaitSolver):
    """:class:`GaitSolver` whose runs go to the interior-point method on the condensed
    system (:mod:`~bipgait_ros.gait.ipm`, issue 12) and, where it stops short of an
    optimum (its line search would need a restoration phase, or IPM_MAX_ITER), to IPOPT
    from the same start; the report's message says so. The same NLP, the same
    derivatives, the same warm starts, screening rounds, budgets and verification."""

    name = "condensed"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._ipms: OrderedDict = OrderedDict()

    def _ipm(self, rows) -> CondensedIPM:
        key = None if rows is None else rows.tobytes()
        if key not in self._ipms:
            nlp, derivatives = self.derivatives.restricted(rows)
            self._ipms[key] = CondensedIPM(nlp, derivatives["grad_f"], derivatives["jac_g"], derivatives["hess_lag"],
                                           IpmOptions(tol=self.options.tol, max_iter=IPM_MAX_ITER))
            if len(self._ipms) > IPM_INSTANCES:
                self._ipms.popitem(last=False)
        self._ipms.move_to_end(key)
        return self._ipms[key]

    def _run(self, p, z0, multipliers, settings, rows, on_progress, cancel, budget: Budget, offset: int):
        warm = multipliers is not None and settings.multipliers
        sel = slice(None) if rows is None else rows
        started = time.perf_counter()

        def stop(k: int, f: float, violation: float) -> bool:
            elapsed = time.perf_counter() - started
            if on_progress is not None:
                on_progress(Progress(offset + k, f * self.nlp.cost_scale, violation, elapsed))
            return (cancel is not None and cancel.is_set()) or budget.exceeded(k, elapsed)

        with self._lock:
            result = self._ipm(rows).solve(z0, p, self.nlp.lbz, self.nlp.ubz, self.nlp.lbg[sel], self.nlp.ubg[sel],
                                           multipliers[0] if warm else None, multipliers[1][sel] if warm else None,
                                           push=settings.push, stop=stop)
        stats = {"return_status": result.status, "iter_count": result.iterations,
                 "t_wall_nlp_condensed": result.evaluation_s}
        if result.success or result.status == IPM_STOPPED:
            return {"x": result.x, "lam_x": result.lam_x, "lam_g": result.lam_g}, stats, result.solve_s
        sol, ipopt_stats, elapsed = super()._run(p, z0, multipliers, settings, rows, on_progress, cancel,
                                                 budget.remaining(result.iterations, result.solve_s),
                                                 offset + result.iterations)
        stats = {**ipopt_stats, "iter_count": int(ipopt_stats["iter_count"]) + result.iterations,
                 "t_wall_nlp_condensed": result.evaluation_s,
                 "fallback": f"condensed IPM: {result.status} after {result.iterations} iterations "
                             f"({result.message or 'no optimum'}); IPOPT from the same start"}
        return sol, stats, elapsed + result.solve_s


def _scattered(values, rows, n) -> np.ndarray:
    """A vector of length ``n``, ``values`` at ``rows``, zero elsewhere."""
    out = np.zeros(n)
    out[rows] = values
    return out
