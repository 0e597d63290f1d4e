"""SciPy's SLSQP (a sequential quadratic programming method, as the paper used) on the
same NLP as IPOPT, for comparison.

SLSQP works with dense matrices, so it is given the NLP in the core unknowns w alone
(:func:`reduced_problem`: the lifted control points eliminated, the same cost and the
same constraints), with the same exact derivatives as IPOPT (``derivatives.py``) times
the lifting's Jacobian. It offers the same ``solve`` interface as :class:`GaitSolver`,
so the pipeline, verification and exports treat both alike.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Callable

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from bipgait_ros.gait.derivatives import StructuredDerivatives
from bipgait_ros.gait.guess import GuessShape, initial_guess
from bipgait_ros.gait.nlp import GaitNLP, GaitOptions
from bipgait_ros.gait.solve import GaitSolution, Progress, SolveCancelled, SolverReport, rescaled_warm_start
from bipgait_ros.model.robot import RobotParams


def reduced_problem(nlp: GaitNLP, derivatives: StructuredDerivatives) -> dict:
    """The NLP in the core unknowns w alone, lifting eliminated: z = lift(w).

    Returns CasADi functions f(w, speed) -> (scaled criterion, gradient) and
    g(w, speed) -> (every constraint but the lifting, Jacobian), with g's bounds.
    """
    w, speed = ca.MX.sym("w", nlp.n_w), ca.MX.sym("speed")
    w_sx, speed_sx = ca.SX.sym("w", nlp.n_w), ca.SX.sym("speed")
    z_sx = nlp.lift_function(w_sx, speed_sx)
    lift = ca.Function("lift_jac", [w_sx, speed_sx], [z_sx, ca.jacobian(z_sx, w_sx)])
    z, dz_dw = lift(w, speed)
    f, grad = derivatives.grad_f(z, speed)
    g, jac = derivatives.jac_g(z, speed)
    keep = list(np.flatnonzero(nlp.g_family != "spline_lifting"))
    return {
        "f": ca.Function("f_w", [w, speed], [f, ca.mtimes(dz_dw.T, grad)]),
        "g": ca.Function("g_w", [w, speed], [g[keep], ca.mtimes(jac[keep, :], dz_dw)]),
        "lbg": nlp.lbg[keep], "ubg": nlp.ubg[keep], "family": nlp.g_family[keep],
        "lbw": nlp.lbz[: nlp.n_w], "ubw": nlp.ubz[: nlp.n_w],
    }


class SlsqpSolver:
    """scipy.optimize.minimize(method="SLSQP") on :func:`reduced_problem`."""

    name = "slsqp"

    def __init__(self, robot: RobotParams, options: GaitOptions = GaitOptions(), nlp: GaitNLP | None = None):
        started = time.perf_counter()
        self.robot = robot
        self.options = options
        self.nlp = nlp or GaitNLP(robot, options)
        self.problem = reduced_problem(self.nlp, StructuredDerivatives(self.nlp))
        self.setup_time_s = time.perf_counter() - started

    def solve(self, speed: float, warm_start: GaitSolution | None = None, shape: GuessShape = GuessShape(),
              on_progress: Callable[[Progress], None] | None = None,
              cancel: threading.Event | None = None, settings=None, budget=None, screening=None) -> GaitSolution:
        """As :meth:`GaitSolver.solve`; ``settings``, ``budget`` and ``screening`` (IPOPT's
        warm-start settings, iteration budget and constraint screening) do not apply to
        SLSQP and are ignored."""
        if not math.isfinite(speed) or speed <= 0.0:
            raise ValueError(f"speed must be a positive finite number, got {speed}")
        pr = self.problem
        if warm_start is not None:
            w0 = rescaled_warm_start(self.nlp, warm_start, speed)  # the start IPOPT gets
            origin = f"warm start from {warm_start.speed:.3f} m/s"
        else:
            w0, origin = initial_guess(self.nlp, speed, shape), f"cold guess {shape}"
        lbg, ubg = pr["lbg"], pr["ubg"]
        eq = np.flatnonzero(lbg == ubg)
        lo = np.flatnonzero((lbg != ubg) & np.isfinite(lbg))
        hi = np.flatnonzero((lbg != ubg) & np.isfinite(ubg))
        cache: dict = {}

        def constraints(w):
            key = w.tobytes()
            if cache.get("key") != key:
                g, jac = pr["g"](w, speed)
                cache.update(key=key, g=np.array(g).ravel(), jac=np.array(jac))
            return cache["g"], cache["jac"]

        def objective(w):
            f, grad = pr["f"](w, speed)
            return float(f), np.array(grad).ravel()

        cons = [
            {"type": "eq", "fun": lambda w: constraints(w)[0][eq] - lbg[eq], "jac": lambda w: constraints(w)[1][eq]},
            {"type": "ineq", "fun": lambda w: np.concatenate([constraints(w)[0][lo] - lbg[lo], ubg[hi] - constraints(w)[0][hi]]),
             "jac": lambda w: np.vstack([constraints(w)[1][lo], -constraints(w)[1][hi]])},
        ]
        iteration = [0]
        started = time.perf_counter()

        def callback(w):
            iteration[0] += 1
            if on_progress is not None:
                g = constraints(w)[0]
                violation = float(np.max(np.concatenate([lbg - g, g - ubg, [0.0]])))
                on_progress(Progress(iteration[0], objective(w)[0] * self.nlp.cost_scale, violation,
                                     time.perf_counter() - started))
            if cancel is not None and cancel.is_set():
                raise SolveCancelled(f"SLSQP at {speed} m/s cancelled after {iteration[0]} iterations")

        res = minimize(objective, w0, jac=True, method="SLSQP", constraints=cons,
                       bounds=list(zip(pr["lbw"], pr["ubw"])), callback=callback,
                       options={"maxiter": self.options.max_iter, "ftol": 1e-10})
        elapsed = time.perf_counter() - started
        g = constraints(res.x)[0]
        feasible = float(np.max(np.concatenate([lbg - g, g - ubg, [0.0]]))) < 1e-6
        report = SolverReport(
            name=self.name, status=f"{res.message} (status {res.status})", success=bool(res.success and feasible),
            iterations=int(res.nit), solve_time_s=elapsed, setup_time_s=self.setup_time_s,
        )
        return GaitSolution(speed, self.nlp.lift(res.x, speed), report, self.options, origin)
