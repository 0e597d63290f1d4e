"""Solving the step NLP with IPOPT (exact derivatives from CasADi), cold or warm.

The solver object is built once per (robot, options) and reused for every speed: the
speed is an NLP parameter. Results are deterministic: IPOPT with MUMPS is run with
fixed options from a deterministic guess.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from bipgait_ros.gait.derivatives import StructuredDerivatives
from bipgait_ros.gait.guess import GuessShape, initial_guess
from bipgait_ros.gait.nlp import CYCLE_STEP, GaitNLP, GaitOptions, StepKind
from bipgait_ros.model.robot import RobotParams

IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

WARM_MAX_ITER = 400
"""A warm start converges in tens of iterations; past this it is abandoned for a cold one."""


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

    def exceeded(self, done: int, elapsed_s: float) -> bool:
        return ((self.iterations is not None and done >= self.iterations)
                or (self.seconds is not None and elapsed_s >= self.seconds))

    def __str__(self) -> str:
        parts = ([f"{self.iterations} iterations"] if self.iterations is not None else []) + (
            [f"{self.seconds:g} s"] if self.seconds is not None else [])
        return " or ".join(parts) or "none"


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

    def __init__(self, nlp: GaitNLP):
        ca.Callback.__init__(self)
        self.nx, self.ng = nlp.n_z, len(nlp.lbg)
        self.lbg, self.ubg = nlp.lbg, nlp.ubg
        self.cost_scale = nlp.cost_scale
        self.on_progress: Callable[[Progress], None] | None = None
        self.cancel: threading.Event | None = None
        self.budget: Budget | None = None
        self.iteration = 0
        self.started = time.perf_counter()
        self.construct("iteration_callback", {})

    def reset(self, on_progress, cancel, budget=None):
        self.on_progress, self.cancel, self.budget = on_progress, cancel, budget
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
            self.on_progress(Progress(self.iteration, cost, violation, time.perf_counter() - self.started))
        stop = self.cancel is not None and self.cancel.is_set()
        # the first call reports IPOPT's iteration 0
        over = self.budget is not None and self.budget.exceeded(self.iteration - 1,
                                                                time.perf_counter() - self.started)
        return [1 if stop or over else 0]


class GaitSolver:
    """IPOPT on a :class:`GaitNLP`; build once, solve many speeds (or boundary states)."""

    def __init__(self, robot: RobotParams, options: GaitOptions = GaitOptions(), nlp: GaitNLP | None = None,
                 compile_dir=None, kind: StepKind = CYCLE_STEP):
        started = time.perf_counter()
        self.robot = robot
        self.options = options
        self.nlp = nlp or GaitNLP(robot, options, kind=kind)
        self.derivatives = StructuredDerivatives(self.nlp, compile_dir)
        self._callback = _IterationCallback(self.nlp)
        self._ipopt = {
            "print_level": 0,
            "tol": options.tol,
            "max_iter": options.max_iter,
            "mu_strategy": "adaptive",
            "sb": "yes",
        }
        # Every IPOPT instance shares the derivatives assembled from per-instant blocks
        # (derivatives.py); one instance per set of warm-start settings, made when first used.
        self._common = {"print_time": False, "iteration_callback": self._callback,
                        **self.derivatives.nlpsol_options()}
        self._solvers: dict[WarmSettings | None, ca.Function] = {}
        self._solver = self._ipopt_solver(None)
        self.setup_time_s = time.perf_counter() - started
        self._lock = threading.Lock()

    def _ipopt_solver(self, settings: WarmSettings | None) -> ca.Function:
        """IPOPT with the cold settings (None, or a warm start without multipliers) or
        ``settings``' warm-start options."""
        key = settings if settings is not None and settings.multipliers else None
        if key not in self._solvers:
            ipopt = dict(self._ipopt)
            if key is not None:
                ipopt.update(max_iter=min(self.options.max_iter, WARM_MAX_ITER), **key.ipopt_options())
            name = "gait" if key is None else f"gait_warm{len(self._solvers)}"
            self._solvers[key] = ca.nlpsol(name, "ipopt", self.nlp.nlp, {"ipopt": ipopt, **self._common})
        return self._solvers[key]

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
    ) -> GaitSolution:
        """Solve at ``speed`` from ``warm_start`` (an earlier solution, started as
        ``settings`` say) or a cold guess; stop at ``budget`` if given.

        Raises :class:`SolveCancelled` if ``cancel`` is set during the solve.
        """
        if not math.isfinite(speed) or speed <= 0.0:
            raise ValueError(f"speed must be a positive finite number, got {speed}")
        if not self.nlp.kind.periodic:
            raise ValueError(f"solve() is for cycle steps; this solver's NLP is a {self.nlp.kind.name} step")
        multipliers = None
        if warm_start is not None:
            if warm_start.options != self.options or len(warm_start.z) != self.nlp.n_z:
                raise ValueError("the warm start was solved with other options (knots, split, ...)")
            z0 = self.nlp.lift(rescaled_warm_start(self.nlp, warm_start, speed), speed)
            origin = warm_start.notes.get("seed_table") or f"warm start from {warm_start.speed:.3f} m/s"
            if not settings.multipliers:
                origin += " (plain guess)"
            elif warm_start.lam_g is not None and warm_start.lam_x is not None:
                multipliers = (warm_start.lam_x, warm_start.lam_g)
        else:
            z0, origin = self.cold_guess(speed, shape), f"cold guess {shape}"
        return self.solve_parameters(speed, z0, origin, multipliers, on_progress, cancel, speed=speed,
                                     settings=settings, budget=budget)

    def solve_parameters(self, p, z0, origin: str, multipliers=None, on_progress=None, cancel=None,
                         speed: float | None = None, settings: WarmSettings = WARM_PRIMAL_DUAL,
                         budget: Budget | None = None) -> GaitSolution:
        """IPOPT from z0 at NLP parameter ``p`` (any kind of step); ``multipliers`` =
        (lam_x, lam_g) of an earlier solve switch to the warm-start ``settings``. At
        ``budget`` the solve stops (status User_Requested_Stop, said in the report's
        message).

        Raises :class:`SolveCancelled` if ``cancel`` is set during the solve.
        """
        extra = {} if multipliers is None else {"lam_x0": multipliers[0], "lam_g0": multipliers[1]}
        with self._lock:  # one IPOPT run at a time per solver object (and one instance per settings)
            solver = self._solver if multipliers is None else self._ipopt_solver(settings)
            self._callback.reset(on_progress, cancel, budget)
            started = time.perf_counter()
            sol = solver(x0=z0, p=p, lbx=self.nlp.lbz, ubx=self.nlp.ubz,
                         lbg=self.nlp.lbg, ubg=self.nlp.ubg, **extra)
            elapsed = time.perf_counter() - started
            stats = solver.stats()
        status = stats["return_status"]
        if status == "User_Requested_Stop" and cancel is not None and cancel.is_set():
            raise SolveCancelled(f"solve ({origin}) cancelled after {stats['iter_count']} iterations")
        report = SolverReport(
            name="ipopt", status=status, success=status in IPOPT_SUCCESS,
            iterations=int(stats["iter_count"]), solve_time_s=elapsed, setup_time_s=self.setup_time_s,
            evaluation_time_s=sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_")),
            message=f"stopped at its budget of {budget}"
            if status == "User_Requested_Stop" and budget is not None else "",
        )
        z = np.array(sol["x"]).ravel()
        if speed is None:  # a non-periodic step: its mean speed, l_s / step time
            durations = z[: len(self.nlp.phase_keys)]
            speed = float(self.nlp.boundary(np.asarray(p, dtype=float))["l_s"]) / float(durations.sum())
        return GaitSolution(speed, z, report, self.options, origin,
                            lam_x=np.array(sol["lam_x"]).ravel(), lam_g=np.array(sol["lam_g"]).ravel(),
                            parameters=None if self.nlp.kind.periodic else np.asarray(p, dtype=float))
