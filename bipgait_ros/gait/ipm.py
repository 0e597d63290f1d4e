"""A primal-dual interior-point method whose Newton steps are solved on the condensed
system (issue 12, docs/SOLVER.md "A condensed interior-point method").

IPOPT factorises the augmented system of a step NLP: 174 unknowns, ~3400 rows of g and
their slacks, ~6500 rows in all, with MUMPS (~40 ms per iteration; ~4.5 ms on a screened
NLP). Here the slacks and the inequality multipliers are eliminated first: the Newton
step solves

    [ W + Sigma_x + delta_w I + J_I^T D J_I    J_E^T     ] [dx ]     [ -r_x - J_I^T (D c_I + r_s) ]
    [ J_E                                      -delta_c I] [dy_E]  =  [ -c_E                        ]

(D = Sigma_s + delta_w), 174 unknowns plus the ~119 equalities, dense, by LAPACK's
Bunch-Kaufman factorisation, whose block-diagonal factor gives the inertia. The algorithm
is IPOPT's (Waechter & Biegler, Math. Prog. 106, 2006) with the safeguards that matter for
warm starts: the gradient-based NLP scaling, the monotone barrier update, the fraction to
the boundary, the inertia correction of delta_w and delta_c, the filter line search with
its switching condition and Armijo rule, and the bound multipliers' kappa_Sigma
safeguard. There is no restoration phase and no second-order correction: where the line
search would need them the method stops with status ``Restoration_Needed`` and the
caller (``GaitSolver``) runs IPOPT itself from the same start.

The NLP is given as the functions ``nlpsol`` takes (``StructuredDerivatives.restricted``):
fg(x, p) -> (f, g), grad_f(x, p) -> (f, grad f), jac_g(x, p) -> (g, jac g),
hess_lag(x, p, lam_f, lam_g) -> triu of the Lagrangian Hessian. Multipliers follow
CasADi's signs (L = f + lam_g . g + lam_x . x: positive at an upper bound).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack

import os
TRACE = bool(os.environ.get('IPM_TRACE'))
SUCCESS = "Solve_Succeeded"
RESTORATION_NEEDED = "Restoration_Needed"
MAX_ITER = "Maximum_Iterations_Exceeded"
STOPPED = "User_Requested_Stop"
NUMERICAL = "Error_In_Step_Computation"


@dataclass(frozen=True)
class IpmOptions:
    """IPOPT's names and defaults where the two coincide."""

    tol: float = 1e-8
    max_iter: int = 100
    constr_viol_tol: float = 1e-4   # unscaled, as IPOPT's
    mu_init: float | None = None    # None: the start's mean complementarity (a warm start)
    mu_min: float = 1e-11
    mu_oracle: str = "probing"      # or "quality-function"
    mu_safeguard: float = 0.0
    sigma_max: float = 100.0
    sigma_min: float = 1e-6
    quality_section_steps: int = 12
    free_again: float = 0.5         # back to the free barrier once the error fell by this factor
    bound_push: float = 1e-6        # of a warm start's slacks and multipliers
    bound_relax_factor: float = 1e-8
    kappa_eps: float = 10.0
    kappa_mu: float = 0.2
    theta_mu: float = 1.5
    tau_min: float = 0.99
    kappa_sigma: float = 1e10
    s_max: float = 100.0
    nlp_scaling_max_gradient: float = 100.0


@dataclass
class IpmResult:
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    f: float
    g: np.ndarray
    status: str
    iterations: int
    solve_s: float
    evaluation_s: float
    message: str = ""

    @property
    def success(self) -> bool:
        return self.status == SUCCESS


class _Call:
    """A CasADi function evaluated into numpy buffers (no DM conversions): outputs are
    the nonzeros of each result, in CasADi's column-major order."""

    def __init__(self, function: ca.Function):
        self.function = function
        self.args = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.res = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._buffer, self._trigger = function.buffer()
        for i, a in enumerate(self.args):
            self._buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buffer.set_res(i, memoryview(r))
        self.seconds = 0.0
        self.calls = 0

    def __call__(self, *args) -> list[np.ndarray]:
        started = time.perf_counter()
        self.calls += 1
        for target, value in zip(self.args, args):
            target[:] = value
        self._trigger()
        self.seconds += time.perf_counter() - started
        return [r.copy() for r in self.res]


def _csc(sparsity: ca.Sparsity, values: np.ndarray) -> sp.csc_matrix:
    return sp.csc_matrix((values, np.array(sparsity.row()), np.array(sparsity.colind())), shape=sparsity.shape)


ZERO_PIVOT = 1e-300
"""A pivot counted as zero. The condensed system's equality block has genuine pivots
of 1e-10 and less (the Schur complement J_E W^-1 J_E^T where W holds barrier terms of
1e10), so no relative threshold is used."""


def _inertia(factor: np.ndarray, pivots: np.ndarray, zero: float) -> tuple[int, int, int]:
    """(positive, negative, zero) eigenvalues of a matrix from its LAPACK ?sytrf (lower)
    factorisation: those of the block-diagonal D (Sylvester's law of inertia)."""
    pos = neg = nul = 0
    n, k = len(pivots), 0
    diag = np.diag(factor)
    while k < n:
        if pivots[k] > 0:
            d = diag[k]
            if abs(d) <= zero:
                nul += 1
            elif d > 0:
                pos += 1
            else:
                neg += 1
            k += 1
        else:  # a 2x2 block
            a, b, c = diag[k], factor[k + 1, k], diag[k + 1]
            det = a * c - b * b
            if abs(det) <= zero * zero:
                nul += 1
                pos += (a + c) > 0
                neg += (a + c) <= 0
            elif det < 0:
                pos, neg = pos + 1, neg + 1
            elif a + c > 0:
                pos += 2
            else:
                neg += 2
            k += 2
    return pos, neg, nul


class CondensedIPM:
    """The method on one NLP (fixed sizes and sparsity); solves many starts and parameters."""

    def __init__(self, fg: ca.Function, grad_f: ca.Function, jac_g: ca.Function, hess_lag: ca.Function,
                 options: IpmOptions = IpmOptions()):
        self.options = options
        self.n = fg.nnz_in(0)
        self._fg, self._grad, self._jac, self._hess = (_Call(f) for f in (fg, grad_f, jac_g, hess_lag))
        self._jac_pattern = _Pattern(jac_g.sparsity_out(1))
        self._hess_pattern = _Pattern(hess_lag.sparsity_out(0))

    def seconds_in_evaluations(self) -> float:
        return sum(c.seconds for c in (self._fg, self._grad, self._jac, self._hess))

    def solve(self, x0, p, lbx, ubx, lbg, ubg, lam_x0=None, lam_g0=None,
              stop: Callable[[int, float, float], bool] | None = None) -> IpmResult:
        """From x0 (and, for a warm start, the multipliers lam_x0, lam_g0 of an earlier
        optimum) to a KKT point of the NLP at parameter ``p``. ``stop(iteration, f,
        violation)`` is asked once per iteration; True ends the solve (User_Requested_Stop)."""
        started, spent = time.perf_counter(), self.seconds_in_evaluations()
        o = self.options
        nlp = _Scaled(self, p, lbx, ubx, lbg, ubg, x0)
        pt = nlp.start(x0, lam_x0, lam_g0, o.bound_push)
        mu = o.mu_init if o.mu_init is not None else max(pt.mean_complementarity(), o.mu_min)
        free, errors, reference = True, [], math.inf
        theta_0 = nlp.theta(pt)
        theta_max, theta_min = 1e4 * max(1.0, theta_0), 1e-4 * max(1.0, theta_0)
        filt: list[tuple[float, float]] = []
        delta_w_last = 0.0
        status, message, k = MAX_ITER, "", 0
        for k in range(o.max_iter + 1):
            error, parts = nlp.optimality_error(pt, 0.0)
            if error <= o.tol and nlp.unscaled_violation(pt) <= o.constr_viol_tol:
                status = SUCCESS
                break
            if stop is not None and stop(k, pt.f / nlp.obj_scale, nlp.unscaled_violation(pt)):
                status = STOPPED
                break
            if k == o.max_iter:
                break
            if not free:
                if error <= o.free_again * reference:
                    free, errors = True, []
                else:  # monotone: down while the barrier problem is solved well enough
                    while mu > o.mu_min and nlp.optimality_error(pt, mu)[0] <= o.kappa_eps * mu:
                        mu = max(o.mu_min, min(o.kappa_mu * mu, mu ** o.theta_mu))
                        filt = []
            system, delta_w_last = nlp.factorised(pt, delta_w_last)
            if system is None:
                status, message = NUMERICAL, f"no factorisation with the right inertia at iteration {k}"
                break
            if free:
                # IPOPT's adaptive_mu_safeguard_factor: mu no smaller than a share of the
                # infeasibility (a mu of 1e-11 far from the optimum stalls at the bounds)
                floor = max(o.mu_min, o.mu_safeguard * min(1.0, max(parts[0], parts[1])))
                step, mu = (self._free_step(nlp, pt, system, floor) if o.mu_oracle == "quality-function"
                            else self._probing_step(nlp, pt, system, floor))
                filt = []
            else:
                step = system.step(pt, [np.full(len(v), mu) for v in pt.v])
            tau = max(o.tau_min, 1.0 - mu)
            alpha_max = _fraction_to_boundary(pt.slacks, step.dsl, tau)
            alpha_v = _fraction_to_boundary(pt.v, step.dv, tau)

            # the filter line search on the barrier problem of this mu (eqs. 18-22 of the paper above)
            th, phi = nlp.theta(pt), nlp.barrier(pt, mu)
            grad_phi = nlp.barrier_slope(pt, step, mu)
            alpha, trial = alpha_max, None
            alpha_min = _alpha_min(th, grad_phi, theta_min)
            while alpha >= alpha_min:
                candidate = nlp.moved(pt, step, alpha)
                tht, phit = nlp.theta(candidate), nlp.barrier(candidate, mu)
                if math.isfinite(phit) and math.isfinite(tht) and tht <= theta_max and not any(
                        tht >= f_th and phit >= f_phi for f_th, f_phi in filt):
                    if grad_phi < 0 and alpha * (-grad_phi) ** 2.3 > th ** 1.1 and th <= theta_min:
                        if phit <= phi + 1e-8 * alpha * grad_phi:  # Armijo
                            trial = candidate
                            break
                    elif tht <= (1 - 1e-5) * th or phit <= phi - 1e-8 * th:
                        filt.append(((1 - 1e-5) * th, phi - 1e-8 * th))
                        trial = candidate
                        break
                alpha /= 2
            if TRACE:
                print(f"{k:3d} {'free' if free else 'mono'} mu {mu:.1e} err {error:.2e} {np.array(parts)} "
                      f"a_max {alpha_max:.2e} a {alpha:.2e} a_v {alpha_v:.2e} f {pt.f:.10g}")
            if trial is None:
                if free:  # the monotone mode from here
                    free, reference, mu, filt = False, error, max(o.mu_min, 0.8 * pt.mean_complementarity()), []
                    continue
                status, message = RESTORATION_NEEDED, f"line search failed at iteration {k} (theta {th:.3g})"
                break
            pt = nlp.accepted(trial, step, alpha, alpha_v, mu, o.kappa_sigma)
            if free:
                new_error = nlp.optimality_error(pt, 0.0)[0]
                errors.append(new_error)
                if len(errors) > 4 and new_error > 0.9999 * max(errors[-5:-1]):
                    free, reference, mu, filt = False, new_error, max(o.mu_min, 0.8 * pt.mean_complementarity()), []
        x, lam_x, lam_g = nlp.unscaled(pt)
        return IpmResult(x=x, lam_x=lam_x, lam_g=lam_g, f=pt.f / nlp.obj_scale, g=pt.g / nlp.row_scale,
                         status=status, iterations=k, solve_s=time.perf_counter() - started,
                         evaluation_s=self.seconds_in_evaluations() - spent, message=message)


    def _probing_step(self, nlp: "_Scaled", pt: "_Point", system: "_Factorised", floor: float):
        """Mehrotra's predictor-corrector (IPOPT's mu_oracle probing with the corrector):
        the affine step says how far mu can fall, its second-order term corrects."""
        o = self.options
        affine = system.step(pt, [np.zeros(len(v)) for v in pt.v])
        a_p = _fraction_to_boundary(pt.slacks, affine.dsl, 1.0)
        a_d = _fraction_to_boundary(pt.v, affine.dv, 1.0)
        average = pt.mean_complementarity()
        predicted = _mean_product([q + a_p * d for q, d in zip(pt.slacks, affine.dsl)],
                                  [v + a_d * d for v, d in zip(pt.v, affine.dv)])
        mu = min(max((predicted / average) ** 3 * average, floor), o.sigma_max * average)
        return system.step(pt, [mu - ds * dv for ds, dv in zip(affine.dsl, affine.dv)]), mu

    def _free_step(self, nlp: "_Scaled", pt: "_Point", system: "_Factorised", floor: float):
        """The step and mu of the free barrier mode: IPOPT's quality-function oracle.
        The step towards complementarity sigma * (the mean complementarity) is affine in
        sigma (two back-solves); sigma minimises the predicted KKT error after the step,
        (1 - alpha_d)^2 |dual|^2 + (1 - alpha_p)^2 |primal|^2 + |complementarity|^2 (each
        per entry), by golden-section search in log sigma."""
        o = self.options
        average = pt.mean_complementarity()
        affine = system.step(pt, [np.zeros(len(v)) for v in pt.v])
        centred = system.step(pt, [np.full(len(v), average) for v in pt.v])
        r_x, r_s = nlp._lagrangian_gradients(pt)
        dual = (float(r_x @ r_x) + float(r_s @ r_s)) / (len(r_x) + len(r_s))
        c = np.concatenate([pt.g[nlp.E] - nlp.bE, pt.g[nlp.I] - pt.s])
        primal = float(c @ c) / max(len(c), 1)
        n_c = max(sum(len(v) for v in pt.v), 1)
        d_sl = [b - a for a, b in zip(affine.dsl, centred.dsl)]
        d_v = [b - a for a, b in zip(affine.dv, centred.dv)]

        def quality(log_sigma):
            sigma = math.exp(log_sigma)
            dsl = [a + sigma * d for a, d in zip(affine.dsl, d_sl)]
            dv = [a + sigma * d for a, d in zip(affine.dv, d_v)]
            tau = max(o.tau_min, 1.0 - sigma * average)
            a_p = _fraction_to_boundary(pt.slacks, dsl, tau)
            a_d = _fraction_to_boundary(pt.v, dv, tau)
            comp = sum(float(np.sum(((q + a_p * d) * (v + a_d * e)) ** 2))
                       for q, d, v, e in zip(pt.slacks, dsl, pt.v, dv)) / n_c
            return (1 - a_d) ** 2 * dual + (1 - a_p) ** 2 * primal + comp

        lo = math.log(min(max(o.sigma_min, floor / average), o.sigma_max))
        hi = math.log(o.sigma_max)
        golden = (math.sqrt(5) - 1) / 2
        a, b = hi - golden * (hi - lo), lo + golden * (hi - lo)
        qa, qb = quality(a), quality(b)
        for _ in range(o.quality_section_steps):
            if qa <= qb:
                hi, b, qb = b, a, qa
                a = hi - golden * (hi - lo)
                qa = quality(a)
            else:
                lo, a, qa = a, b, qb
                b = lo + golden * (hi - lo)
                qb = quality(b)
        sigma = math.exp(a if qa <= qb else b)
        mu = max(floor, sigma * average)
        sigma = mu / average
        combined = lambda x, y: x + sigma * (y - x)  # noqa: E731
        return _Step(combined(affine.dx, centred.dx), combined(affine.ds, centred.ds),
                     combined(affine.dyE, centred.dyE), combined(affine.dyI, centred.dyI),
                     [combined(x, y) for x, y in zip(affine.dsl, centred.dsl)],
                     [combined(x, y) for x, y in zip(affine.dv, centred.dv)]), mu


class _Pattern:
    """A CasADi sparsity as scipy's CSC index arrays, converted once."""

    def __init__(self, sparsity: ca.Sparsity):
        self.shape = sparsity.shape
        self.rows = np.array(sparsity.row())
        self.colind = np.array(sparsity.colind())
        self.cols = np.repeat(np.arange(self.shape[1]), np.diff(self.colind))

    def csc(self, values) -> sp.csc_matrix:
        return sp.csc_matrix((values, self.rows, self.colind), shape=self.shape)


@dataclass
class _Point:
    """A primal-dual iterate of the scaled NLP with its evaluations."""

    x: np.ndarray
    s: np.ndarray                      # the inequality rows' slacks
    yE: np.ndarray
    yI: np.ndarray
    v: list                            # bound multipliers: x lower, x upper, s lower, s upper
    slacks: list                       # distances to those bounds
    f: float
    g: np.ndarray
    grad: np.ndarray | None = None
    J: sp.csc_matrix | None = None
    H: np.ndarray | None = None

    def mean_complementarity(self) -> float:
        return _mean_product(self.slacks, self.v)


@dataclass
class _Step:
    dx: np.ndarray
    ds: np.ndarray
    dyE: np.ndarray
    dyI: np.ndarray
    dsl: list
    dv: list


class _Scaled:
    """The NLP at one parameter and bounds, scaled as IPOPT scales it (gradient-based, at
    the start): the index sets, the evaluations, the residuals and the Newton system."""

    def __init__(self, ipm: CondensedIPM, p, lbx, ubx, lbg, ubg, x0):
        o = ipm.options
        self.ipm, self.n = ipm, ipm.n
        self.p = np.atleast_1d(np.asarray(p, dtype=float))
        self.lbx, self.ubx = np.asarray(lbx, dtype=float), np.asarray(ubx, dtype=float)
        lbg, ubg = np.asarray(lbg, dtype=float), np.asarray(ubg, dtype=float)
        self.m = len(lbg)
        eq = lbg == ubg
        self.E, self.I = np.flatnonzero(eq), np.flatnonzero(~eq)
        self.lx, self.ux = np.flatnonzero(np.isfinite(self.lbx)), np.flatnonzero(np.isfinite(self.ubx))
        self.ls, self.us = np.flatnonzero(np.isfinite(lbg[self.I])), np.flatnonzero(np.isfinite(ubg[self.I]))
        x = np.clip(np.asarray(x0, dtype=float), self.lbx, self.ubx)
        _, grad = ipm._grad(x, self.p)
        _, jnz = ipm._jac(x, self.p)
        row_max = np.zeros(self.m)
        np.maximum.at(row_max, ipm._jac_pattern.rows, np.abs(jnz))
        self.obj_scale = min(1.0, o.nlp_scaling_max_gradient / max(float(np.max(np.abs(grad))), 1e-300))
        self.row_scale = np.minimum(1.0, o.nlp_scaling_max_gradient / np.maximum(row_max, 1e-300))
        self._jnz_scale = self.row_scale[ipm._jac_pattern.rows]
        self.bE = lbg[self.E] * self.row_scale[self.E]
        self.lsI, self.usI = lbg[self.I] * self.row_scale[self.I], ubg[self.I] * self.row_scale[self.I]
        # IPOPT's bound_relax_factor: the inequality bounds moved out by 1e-8 relative, so
        # that both solve the same NLP (exact bounds: J larger by ~8e-7 relative at 0.4 m/s)
        relax = o.bound_relax_factor
        self.lbx = self.lbx - relax * np.maximum(1.0, np.abs(self.lbx))
        self.ubx = self.ubx + relax * np.maximum(1.0, np.abs(self.ubx))
        self.lsI = self.lsI - relax * np.maximum(1.0, np.abs(self.lsI))
        self.usI = self.usI + relax * np.maximum(1.0, np.abs(self.usI))

    # evaluations -------------------------------------------------------------------------
    def _slacks(self, x, s) -> list:
        return [x[self.lx] - self.lbx[self.lx], self.ubx[self.ux] - x[self.ux],
                s[self.ls] - self.lsI[self.ls], self.usI[self.us] - s[self.us]]

    def _values(self, x):
        f, g = self.ipm._fg(x, self.p)
        return float(f[0]) * self.obj_scale, g * self.row_scale

    def _derivatives(self, pt: _Point) -> _Point:
        ipm = self.ipm
        f, grad = ipm._grad(pt.x, self.p)
        g, jnz = ipm._jac(pt.x, self.p)
        pt.f, pt.grad, pt.g = float(f[0]) * self.obj_scale, grad * self.obj_scale, g * self.row_scale
        pt.J = ipm._jac_pattern.csc(jnz * self._jnz_scale)
        y = np.zeros(self.m)
        y[self.E], y[self.I] = pt.yE, pt.yI
        h = ipm._hess_pattern.csc(ipm._hess(pt.x, self.p, [self.obj_scale], y * self.row_scale)[0]).toarray()
        pt.H = h + np.triu(h, 1).T
        return pt

    def start(self, x0, lam_x0, lam_g0, push: float) -> _Point:
        """x0 and the rows' values pushed into their bounds by ``push``; a warm start's
        multipliers (scaled) split into the bound multipliers, pushed likewise; a cold
        start's bound multipliers are 1 (IPOPT's bound_mult_init_val)."""
        x = _pushed(np.asarray(x0, dtype=float), self.lbx, self.ubx, push)
        f, g = self._values(x)
        s = _pushed(g[self.I], self.lsI, self.usI, push)
        if lam_x0 is not None and lam_g0 is not None:
            lam_x = np.asarray(lam_x0, dtype=float) * self.obj_scale
            y = np.asarray(lam_g0, dtype=float) * self.obj_scale / self.row_scale
            yI = y[self.I]
            v = [np.maximum(-lam_x[self.lx], 0.0) + push, np.maximum(lam_x[self.ux], 0.0) + push,
                 np.maximum(-yI[self.ls], 0.0) + push, np.maximum(yI[self.us], 0.0) + push]
        else:
            y = np.zeros(self.m)
            v = [np.ones(len(k)) for k in (self.lx, self.ux, self.ls, self.us)]
        pt = _Point(x, s, y[self.E].copy(), y[self.I].copy(), v, self._slacks(x, s), f, g)
        return self._derivatives(pt)

    def moved(self, pt: _Point, step: _Step, alpha: float) -> _Point:
        """The primal trial point (its f and g only)."""
        x, s = pt.x + alpha * step.dx, pt.s + alpha * step.ds
        f, g = self._values(x)
        return _Point(x, s, pt.yE, pt.yI, pt.v, self._slacks(x, s), f, g)

    def accepted(self, trial: _Point, step: _Step, alpha: float, alpha_v: float, mu: float,
                 kappa_sigma: float) -> _Point:
        """The trial point with the multipliers moved (y by the primal step, the bound
        multipliers by theirs, then kept within kappa_sigma of mu / slack) and derivatives."""
        trial.yE, trial.yI = trial.yE + alpha * step.dyE, trial.yI + alpha * step.dyI
        trial.v = [np.clip(v + alpha_v * d, mu / (kappa_sigma * q), kappa_sigma * mu / q)
                   for v, d, q in zip(trial.v, step.dv, trial.slacks)]
        return self._derivatives(trial)

    # residuals ----------------------------------------------------------------------------
    def theta(self, pt: _Point) -> float:
        """The constraint violation (1-norm) of the slack formulation."""
        return float(np.sum(np.abs(pt.g[self.E] - self.bE)) + np.sum(np.abs(pt.g[self.I] - pt.s)))

    def barrier(self, pt: _Point, mu: float) -> float:
        with np.errstate(invalid="ignore", divide="ignore"):
            return pt.f - mu * sum(float(np.sum(np.log(q))) for q in pt.slacks)

    def _lagrangian_gradients(self, pt: _Point, targets=None):
        """The gradients of the Lagrangian in x and s, with the bound multipliers v, or
        (``targets``) with their barrier values target / slack."""
        y = np.zeros(self.m)
        y[self.E], y[self.I] = pt.yE, pt.yI
        v = pt.v if targets is None else [t / q for t, q in zip(targets, pt.slacks)]
        r_x = pt.grad + pt.J.T @ y
        r_x[self.lx] -= v[0]
        r_x[self.ux] += v[1]
        r_s = -pt.yI.copy()
        r_s[self.ls] -= v[2]
        r_s[self.us] += v[3]
        return r_x, r_s

    def optimality_error(self, pt: _Point, mu: float):
        """IPOPT's scaled optimality error of the barrier problem (mu = 0: of the NLP)."""
        o = self.ipm.options
        r_x, r_s = self._lagrangian_gradients(pt)
        v_all = np.concatenate(pt.v)
        n_mult = len(pt.yE) + len(pt.yI) + len(v_all)
        s_d = max(o.s_max, (np.sum(np.abs(pt.yE)) + np.sum(np.abs(pt.yI)) + np.sum(v_all)) / max(n_mult, 1)) / o.s_max
        s_c = max(o.s_max, np.sum(v_all) / max(len(v_all), 1)) / o.s_max
        dual = max(_inf(r_x), _inf(r_s)) / s_d
        primal = max(_inf(pt.g[self.E] - self.bE), _inf(pt.g[self.I] - pt.s))
        comp = _inf(np.concatenate([v * q for v, q in zip(pt.v, pt.slacks)]) - mu) / s_c
        return max(dual, primal, comp), (dual, primal, comp)

    def unscaled_violation(self, pt: _Point) -> float:
        rs = self.row_scale
        return max(_inf((pt.g[self.E] - self.bE) / rs[self.E]), _inf((pt.g[self.I] - pt.s) / rs[self.I]))

    def barrier_slope(self, pt: _Point, step: _Step, mu: float) -> float:
        gx = pt.grad.copy()
        gx[self.lx] -= mu / pt.slacks[0]
        gx[self.ux] += mu / pt.slacks[1]
        gs = np.zeros(len(self.I))
        gs[self.ls] -= mu / pt.slacks[2]
        gs[self.us] += mu / pt.slacks[3]
        return float(gx @ step.dx + gs @ step.ds)

    def unscaled(self, pt: _Point):
        """x and CasADi's multipliers of the unscaled NLP."""
        y = np.zeros(self.m)
        y[self.E], y[self.I] = pt.yE, pt.yI
        lam_x = np.zeros(self.n)
        lam_x[self.lx] -= pt.v[0]
        lam_x[self.ux] += pt.v[1]
        return pt.x, lam_x / self.obj_scale, y * self.row_scale / self.obj_scale

    # the Newton system ------------------------------------------------------------------------
    def factorised(self, pt: _Point, delta_w_last: float):
        """The condensed system factorised with IPOPT's inertia correction: delta_w grown
        until the matrix has n positive and |E| negative eigenvalues, delta_c where the
        equalities' Jacobian is rank deficient. (None, ...) if no delta_w up to 1e40 works."""
        n, nE = self.n, len(self.E)
        sig_x = np.zeros(n)
        sig_x[self.lx] += pt.v[0] / pt.slacks[0]
        sig_x[self.ux] += pt.v[1] / pt.slacks[1]
        sig_s = np.zeros(len(self.I))
        sig_s[self.ls] += pt.v[2] / pt.slacks[2]
        sig_s[self.us] += pt.v[3] / pt.slacks[3]
        JE, JI = pt.J[self.E, :], pt.J[self.I, :]
        JEd = JE.toarray()
        base = pt.H + np.diag(sig_x) + _weighted_gram(JI, sig_s)
        # delta_w also on the slacks' block, as IPOPT adds it (on the unknowns alone a warm
        # start took 64 iterations instead of 21): + delta_w J_I^T J_I, formed when needed
        gram = None
        delta_w = delta_c = 0.0
        for attempt in range(60):
            K = np.empty((n + nE, n + nE))
            K[:n, :n] = base
            if delta_w > 0.0:
                gram = _weighted_gram(JI, np.ones(len(sig_s))) if gram is None else gram
                K[:n, :n] += delta_w * gram
                K[:n, :n].flat[:: n + 1] += delta_w
            K[n:, :n], K[:n, n:] = JEd, JEd.T
            K[n:, n:] = -delta_c * np.eye(nE)
            factor, pivots, info = lapack.dsytrf(K, lower=1)
            if info >= 0:
                pos, neg, nul = _inertia(factor, pivots, ZERO_PIVOT)
                if pos == n and neg == nE and nul == 0:
                    return _Factorised(self, factor, pivots, sig_s + delta_w, JE, JI), (delta_w if delta_w > 0 else delta_w_last)
                # a zero pivot, or too few negative ones: the equalities' Jacobian is
                # (numerically) rank deficient
                if (nul > 0 or neg < nE) and delta_c == 0.0 and attempt > 0:
                    delta_c = 1e-8 * max(pt.mean_complementarity(), 1e-20) ** 0.25
                    continue
            if delta_w == 0.0:
                delta_w = 1e-4 if delta_w_last == 0.0 else max(1e-20, delta_w_last / 3)
            else:
                delta_w *= 100.0 if delta_w_last == 0.0 else 8.0
            if delta_w > 1e40:
                break
        return None, delta_w_last


class _Factorised:
    def __init__(self, nlp: _Scaled, factor, pivots, D, JE, JI):
        self.nlp, self.factor, self.pivots, self.D, self.JE, self.JI = nlp, factor, pivots, D, JE, JI

    def step(self, pt: _Point, targets) -> _Step:
        """The Newton step towards complementarity ``targets`` (mu for the centred step,
        0 for the affine one, with a corrector term for Mehrotra's)."""
        nlp, n = self.nlp, self.nlp.n
        rb_x, rb_s = nlp._lagrangian_gradients(pt, targets)
        cE, cI = pt.g[nlp.E] - nlp.bE, pt.g[nlp.I] - pt.s
        rhs = np.concatenate([-rb_x - self.JI.T @ (self.D * cI + rb_s), -cE])
        sol, _ = lapack.dsytrs(self.factor, self.pivots, rhs, lower=1)
        dx, dyE = sol[:n], sol[n:]
        ds = self.JI @ dx + cI
        dyI = self.D * ds + rb_s
        dsl = [dx[nlp.lx], -dx[nlp.ux], ds[nlp.ls], -ds[nlp.us]]
        dv = [t / q - v - (v / q) * d for t, v, q, d in zip(targets, pt.v, pt.slacks, dsl)]
        return _Step(dx, ds, dyE, dyI, dsl, dv)


def _scatter(m, E, yE, I, yI) -> np.ndarray:
    y = np.zeros(m)
    y[E], y[I] = yE, yI
    return y


def _inf(v: np.ndarray) -> float:
    return float(np.max(np.abs(v))) if v.size else 0.0


def _pushed(values, lower, upper, push) -> np.ndarray:
    """``values`` moved inside their bounds by ``push`` relative (IPOPT's bound_push/frac)."""
    out = np.asarray(values, dtype=float).copy()
    with np.errstate(invalid="ignore"):
        return np.clip(out, *_pushed_bounds(lower, upper, push))


def _pushed_bounds(lower, upper, push):
    lo = np.where(np.isfinite(lower), lower + push * np.maximum(1.0, np.abs(lower)), -np.inf)
    hi = np.where(np.isfinite(upper), upper - push * np.maximum(1.0, np.abs(upper)), np.inf)
    both = np.isfinite(lower) & np.isfinite(upper)
    mid = np.where(both, 0.5 * (lower + upper), 0.0)
    lo = np.where(both & (lo > mid), mid, lo)
    hi = np.where(both & (hi < mid), mid, hi)
    return lo, hi


def _fraction_to_boundary(values, steps, tau) -> float:
    alpha = 1.0
    for v, d in zip(values, steps):
        neg = d < 0
        if np.any(neg):
            alpha = min(alpha, float(np.min(-tau * v[neg] / d[neg])))
    return alpha


def _alpha_min(theta, grad_phi, theta_min) -> float:
    """Waechter & Biegler's smallest step before restoration (eq. 23), gamma_alpha 0.05."""
    gamma_theta, gamma_phi = 1e-5, 1e-8
    if grad_phi < 0:
        candidates = [gamma_theta, gamma_phi * theta / -grad_phi]
        if theta <= theta_min:
            candidates.append(theta ** 1.1 / (-grad_phi) ** 2.3)
        return 0.05 * min(candidates)
    return 0.05 * gamma_theta


def _weighted_gram(J: sp.csc_matrix, weights: np.ndarray) -> np.ndarray:
    """J^T diag(weights) J, dense."""
    return (J.T @ J.multiply(weights[:, None]).tocsc()).toarray()


def _mean_product(a: list, b: list) -> float:
    total = sum(float(np.dot(x, y)) for x, y in zip(a, b))
    count = sum(len(x) for x in a)
    return total / max(count, 1)
