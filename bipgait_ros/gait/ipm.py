"""A primal-dual interior-point method whose Newton steps are solved on the condensed
system (issue 12, route (d); docs/SOLVER.md, "A condensed interior-point method").

IPOPT factorises the augmented system of a step NLP with MUMPS: 174 unknowns, ~3400 rows
of g and their slacks, ~6500 rows in all, 25-40 ms per iteration on the whole NLP. Here
the slacks and the inequality multipliers are eliminated first, and the Newton step
solves

    [ W + Sigma_x + delta_w I + J_I^T D J_I    J_E^T      ] [dx  ]   [ -r_x - J_I^T (D c_I + r_s) ]
    [ J_E                                      -delta_c I ] [dy_E] = [ -c_E                        ]

(D = Sigma_s + delta_w): the unknowns and the ~119 equalities, dense. With J_E of full
rank the step comes from J_E's null space, where the reduced Hessian's Cholesky factor
exists exactly when the matrix has the inertia IPOPT requires; a rank-deficient J_E
(delta_c > 0) goes to LAPACK's Bunch-Kaufman factorisation of the whole matrix, whose
block-diagonal factor counts the eigenvalues' signs.

The algorithm is IPOPT's (Waechter & Biegler, Math. Program. 106, 2006; the IPOPT
options named here have IPOPT's defaults) on the same NLP: gradient-based scaling at the
start, bounds relaxed by bound_relax_factor, the adaptive barrier with the
quality-function oracle and a monotone mode when the KKT error stalls (IPOPT's
adaptive_mu_globalization kkt-error; IPOPT's default, obj-constr-filter, and IPOPT's free
mode tau = 1 - error were slower on the transitions, docs/WALKING.md), the fraction to
the boundary, the inertia correction of delta_w and delta_c, the filter line search with
its switching condition and Armijo rule, and the kappa_Sigma safeguard of the bound
multipliers. It has no restoration phase and no second-order corrections: where the line
search needs them it stops with ``RESTORATION_NEEDED`` and the caller
(``solve.CondensedSolver``) runs IPOPT itself from the same start.

The NLP comes as the functions ``nlpsol`` takes (``StructuredDerivatives.restricted``):
fg(x, p) -> (f, g), grad_f(x, p) -> (f, grad f), jac_g(x, p) -> (g, jac g) and
hess_lag(x, p, lam_f, lam_g) -> the upper triangle of the Lagrangian's Hessian.
Multipliers have CasADi's signs (L = f + lam_g . g + lam_x . x: positive at an upper bound).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import casadi as ca
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.linalg import lapack

SUCCESS = "Solve_Succeeded"
RESTORATION_NEEDED = "Restoration_Needed"
MAX_ITER = "Maximum_Iterations_Exceeded"
STOPPED = "User_Requested_Stop"
NUMERICAL = "Error_In_Step_Computation"

ZERO_PIVOT = 1e-300
"""A pivot counted as zero. The equalities' block of the condensed system has genuine
pivots of 1e-10 and less (the Schur complement J_E W^-1 J_E^T, with barrier terms of
1e10 in W), so no relative threshold is used."""


@dataclass(frozen=True)
class IpmOptions:
    """IPOPT's names and defaults where the two coincide."""

    tol: float = 1e-8
    max_iter: int = 100
    constr_viol_tol: float = 1e-4     # unscaled, as IPOPT's
    bound_push: float = 1e-2          # a warm start: its WarmSettings' push
    bound_relax_factor: float = 1e-8
    mu_min: float = 1e-11
    sigma_max: float = 100.0
    sigma_min: float = 1e-6
    quality_section_steps: int = 8
    monotone_init_factor: float = 0.8
    kkt_error_red_iters: int = 4
    kkt_error_red_fact: float = 0.9999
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
    """A CasADi function evaluated into numpy buffers (no DM conversions): its outputs
    are the nonzeros of each result, in CasADi's column-major order."""

    def __init__(self, function: ca.Function):
        self.args = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.res = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._buffer, self._trigger = function.buffer()
        for i, a in enumerate(self.args):
            self._buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buffer.set_res(i, memoryview(r))
        self.seconds = 0.0

    def __call__(self, *args) -> list[np.ndarray]:
        started = time.perf_counter()
        for target, value in zip(self.args, args):
            target[:] = value
        self._trigger()
        self.seconds += time.perf_counter() - started
        return [r.copy() for r in self.res]


class _RowBlock:
    """Rows ``rows`` of a CSC sparsity, as CSC (for J^T y), as CSR scaled by row weights
    (for J^T D J) and dense, from the whole matrix's nonzeros; index arrays made once."""

    def __init__(self, sparsity: ca.Sparsity, rows: np.ndarray):
        n_rows, n = sparsity.shape
        all_rows = np.array(sparsity.row(), dtype=np.int64)
        cols = np.repeat(np.arange(n), np.diff(np.array(sparsity.colind())))
        local = np.full(n_rows, -1)
        local[rows] = np.arange(len(rows))
        self.mask = local[all_rows] >= 0
        self.rows, self.cols = local[all_rows[self.mask]], cols[self.mask]
        self.shape = (len(rows), n)
        self.colind = np.concatenate([[0], np.cumsum(np.bincount(self.cols, minlength=n))])
        order = np.lexsort((self.cols, self.rows))  # CSC order -> CSR order
        self.csr_order, self.csr_cols = order, self.cols[order]
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(self.rows, minlength=len(rows)))])

    def csc(self, values: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((values[self.mask], self.rows, self.colind), shape=self.shape)

    def gram(self, values: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """J^T diag(weights) J, dense (J: these rows of the matrix with ``values``): the
        sum over groups of rows with the same columns (an instant's path constraints, a
        dense joint bound's control points) of V^T diag(w) V, in batches of groups with
        as many columns, then scattered into the result. 3-4x faster than scipy's sparse
        product, whose symbolic pass alone took ~0.9 ms per call on a transition."""
        v = np.append(values[self.mask][self.csr_order], 0.0)  # CSR order, then the padding's zero
        w = np.append(weights, 0.0)
        out = np.zeros(self.shape[1] ** 2)
        for values_at, rows_at, scatter in self._batches:
            block = v[values_at]                                   # (groups, rows, columns)
            products = np.matmul(block.transpose(0, 2, 1), block * w[rows_at][:, :, None])
            out += np.bincount(scatter, products.ravel(), minlength=out.size)
        return out.reshape(self.shape[1], self.shape[1])

    @cached_property
    def _batches(self) -> list:
        """Per number of columns: the index of each group's values in the CSR nonzeros
        (padded rows point past them), of its rows, and where its products go."""
        n, padding_value, padding_row = self.shape[1], len(self.csr_cols), self.shape[0]
        groups: dict = {}
        for row in range(self.shape[0]):
            part = slice(self.indptr[row], self.indptr[row + 1])
            if part.stop > part.start:
                groups.setdefault(tuple(self.csr_cols[part].tolist()), []).append(row)
        by_width: dict = {}
        for columns, rows in groups.items():
            by_width.setdefault(len(columns), []).append((columns, rows))
        batches = []
        for width, members in by_width.items():
            height = max(len(rows) for _, rows in members)
            values_at = np.full((len(members), height, width), padding_value)
            rows_at = np.full((len(members), height), padding_row)
            scatter = np.empty((len(members), width, width), dtype=np.int64)
            for k, (columns, rows) in enumerate(members):
                values_at[k, :len(rows)] = self.indptr[rows][:, None] + np.arange(width)
                rows_at[k, :len(rows)] = rows
                c = np.asarray(columns)
                scatter[k] = c[:, None] * n + c[None, :]
            batches.append((values_at, rows_at, scatter.ravel()))
        return batches

    def dense(self, values: np.ndarray) -> np.ndarray:
        out = np.zeros(self.shape)
        out[self.rows, self.cols] = values[self.mask]
        return out


class CondensedIPM:
    """The method on one NLP (fixed sizes and sparsity); solves many starts and parameters."""

    def __init__(self, fg: ca.Function, grad_f: ca.Function, jac_g: ca.Function, hess_lag: ca.Function,
                 options: IpmOptions = IpmOptions()):
        self.options = options
        self.n = fg.nnz_in(0)
        self._fg, self._grad, self._jac, self._hess = (_Call(f) for f in (fg, grad_f, jac_g, hess_lag))
        self._jac_sparsity = jac_g.sparsity_out(1)
        self._jac_rows = np.array(self._jac_sparsity.row(), dtype=np.int64)  # converted once, not per solve
        hs = hess_lag.sparsity_out(0)
        self._hess_index = (np.array(hs.row()), np.repeat(np.arange(hs.size2()), np.diff(np.array(hs.colind()))))
        self._blocks: dict = {}

    def seconds_in_evaluations(self) -> float:
        return sum(c.seconds for c in (self._fg, self._grad, self._jac, self._hess))

    def _row_blocks(self, equality: np.ndarray) -> tuple[_RowBlock, _RowBlock]:
        key = equality.tobytes()
        if key not in self._blocks:
            self._blocks[key] = tuple(_RowBlock(self._jac_sparsity, np.flatnonzero(m)) for m in (equality, ~equality))
        return self._blocks[key]

    def solve(self, x0, p, lbx, ubx, lbg, ubg, lam_x0=None, lam_g0=None, push: float | None = None,
              stop: Callable[[int, float, float], bool] | None = None) -> IpmResult:
        """From x0 (with, for a warm start, the multipliers lam_x0, lam_g0 of an earlier
        optimum, its slacks and multipliers pushed ``push`` into their bounds) to a KKT
        point of the NLP at parameter ``p``. ``stop(iteration, f, violation)`` is asked
        once per iteration; True ends the solve (status User_Requested_Stop)."""
        started, spent = time.perf_counter(), self.seconds_in_evaluations()
        o = self.options
        nlp = _Scaled(self, p, lbx, ubx, lbg, ubg, x0)
        warm = lam_x0 is not None and lam_g0 is not None
        pt = nlp.start(x0, lam_x0 if warm else None, lam_g0 if warm else None,
                       push if warm and push is not None else o.bound_push)
        mu = pt.mean_complementarity()  # the free mode's oracle sets mu at once (no mu_init)
        free, errors, reference = True, [], math.inf
        theta_0 = nlp.theta(pt)
        theta_max, theta_min = 1e4 * max(1.0, theta_0), 1e-4 * max(1.0, theta_0)
        filt: list[tuple[float, float]] = []
        delta_w_last = 0.0
        status, message, k = MAX_ITER, "", 0
        for k in range(o.max_iter + 1):
            error, dual, primal = nlp.optimality_error(pt, 0.0)
            violation = nlp.unscaled_violation(pt)
            if error <= o.tol and violation <= o.constr_viol_tol:
                status = SUCCESS
                break
            if stop is not None and stop(k, pt.f / nlp.obj_scale, violation):
                status = STOPPED
                break
            if k == o.max_iter:
                break
            if not free:
                if error <= 0.5 * reference:  # the error fell well below where the free mode stalled
                    free, errors = True, []
                else:  # monotone: mu down while the barrier problem is solved well enough
                    while mu > o.mu_min and nlp.optimality_error(pt, mu)[0] <= o.kappa_eps * mu:
                        mu = max(o.mu_min, min(o.kappa_mu * mu, mu ** o.theta_mu))
                        filt = []
            system, delta_w_last = nlp.factorised(pt, delta_w_last)
            if system is None:
                status, message = NUMERICAL, f"no factorisation with the right inertia at iteration {k}"
                break
            if free:
                step, mu = self._free_step(nlp, pt, system)
                filt = []  # the barrier problem changes with mu
            else:
                step = system.step(pt, np.full(len(pt.v), mu))
            tau = max(o.tau_min, 1.0 - mu)
            alpha_max = _fraction_to_boundary(pt.dist, step.ddist, tau)
            alpha_v = _fraction_to_boundary(pt.v, step.dv, tau)

            # the filter line search on this mu's barrier problem (Waechter & Biegler, sec. 2.3)
            th, phi = nlp.theta(pt), nlp.barrier(pt, mu)
            slope = nlp.barrier_slope(pt, step, mu)
            alpha, trial = alpha_max, None
            alpha_min = _alpha_min(th, slope, theta_min)
            while alpha >= alpha_min:
                candidate = nlp.moved(pt, step, alpha)
                tht, phit = nlp.theta(candidate), nlp.barrier(candidate, mu)
                if math.isfinite(phit) and math.isfinite(tht) and tht <= theta_max and not any(
                        tht >= f_th and phit >= f_phi for f_th, f_phi in filt):
                    if slope < 0 and alpha * (-slope) ** 2.3 > th ** 1.1 and th <= theta_min:
                        if phit <= phi + 1e-8 * alpha * slope:  # Armijo, the filter unchanged
                            trial = candidate
                            break
                    elif tht <= (1 - 1e-5) * th or phit <= phi - 1e-8 * th:
                        filt.append(((1 - 1e-5) * th, phi - 1e-8 * th))
                        trial = candidate
                        break
                alpha /= 2
            if trial is None:
                if free:  # the monotone mode from this point
                    free, reference, filt = False, error, []
                    mu = max(o.mu_min, o.monotone_init_factor * pt.mean_complementarity())
                    continue
                status, message = RESTORATION_NEEDED, f"the line search failed at iteration {k} (theta {th:.3g})"
                break
            pt = nlp.accepted(trial, step, alpha, alpha_v, mu, o.kappa_sigma)
            if free:  # IPOPT's kkt-error globalisation: the free mode must keep reducing the error
                errors.append(nlp.optimality_error(pt, 0.0)[0])
                window = errors[-o.kkt_error_red_iters - 1:-1]
                if len(window) == o.kkt_error_red_iters and errors[-1] > o.kkt_error_red_fact * max(window):
                    free, reference, filt = False, errors[-1], []
                    mu = max(o.mu_min, o.monotone_init_factor * pt.mean_complementarity())
        x, lam_x, lam_g = nlp.unscaled(pt)
        return IpmResult(x=x, lam_x=lam_x, lam_g=lam_g, f=pt.f / nlp.obj_scale, g=pt.g / nlp.row_scale,
                         status=status, iterations=k, solve_s=time.perf_counter() - started,
                         evaluation_s=self.seconds_in_evaluations() - spent, message=message)

    def _free_step(self, nlp: "_Scaled", pt: "_Point", system: "_Factorised"):
        """The step and mu of the free barrier mode: IPOPT's quality-function oracle.
        The step towards complementarity sigma * (the mean complementarity) is affine in
        sigma (two back-solves); sigma minimises the predicted KKT error after the step,
        (1 - alpha_d)^2 dual^2 + (1 - alpha_p)^2 primal^2 + |complementarity|^2 / n,
        golden sections on the side of sigma = 1 where it falls."""
        o = self.options
        average = pt.mean_complementarity()
        affine = system.step(pt, np.zeros(len(pt.v)))
        centred = system.step(pt, np.full(len(pt.v), average))
        d_dist, d_v = centred.ddist - affine.ddist, centred.dv - affine.dv
        n_c = max(len(pt.v), 1)
        r_x, r_s = nlp._lagrangian_gradient(pt, pt.v)
        dual = math.sqrt((float(r_x @ r_x) + float(r_s @ r_s)) / (len(r_x) + len(r_s)))
        c = np.concatenate([pt.g[nlp.E] - nlp.bE, pt.g[nlp.I] - pt.s])
        primal = math.sqrt(float(c @ c) / max(len(c), 1))

        def quality(sigma):
            ddist, dv = affine.ddist + sigma * d_dist, affine.dv + sigma * d_v
            tau = max(o.tau_min, 1.0 - sigma * average)
            a_p = _fraction_to_boundary(pt.dist, ddist, tau)
            a_d = _fraction_to_boundary(pt.v, dv, tau)
            comp = (pt.dist + a_p * ddist) * (pt.v + a_d * dv)
            return (1 - a_d) ** 2 * dual ** 2 + (1 - a_p) ** 2 * primal ** 2 + float(comp @ comp) / n_c

        low = min(max(o.sigma_min, o.mu_min / average), 1.0)
        lo, hi = (low, 1.0) if quality(1.0 - 1e-2 * (1.0 - low)) < quality(1.0) else (1.0, o.sigma_max)
        golden = (math.sqrt(5) - 1) / 2
        a, b = hi - golden * (hi - lo), lo + golden * (hi - lo)
        qa, qb = quality(a), quality(b)
        for _ in range(o.quality_section_steps):
            if hi - lo <= 1e-2 * hi:
                break
            if qa <= qb:
                hi, b, qb = b, a, qa
                a = hi - golden * (hi - lo)
                qa = quality(a)
            else:
                lo, a, qa = a, b, qb
                b = lo + golden * (hi - lo)
                qb = quality(b)
        mu = max(o.mu_min, (a if qa <= qb else b) * average)
        return affine.combined(centred, mu / average), mu


@dataclass
class _Point:
    """A primal-dual iterate of the scaled NLP with its evaluations."""

    x: np.ndarray
    s: np.ndarray            # the inequality rows' slack variables
    yE: np.ndarray
    yI: np.ndarray
    v: np.ndarray            # bound multipliers: x lower, x upper, s lower, s upper
    dist: np.ndarray         # the distances to those bounds
    f: float
    g: np.ndarray
    grad: np.ndarray | None = None
    jac: np.ndarray | None = None   # nonzeros of jac g
    JE: sp.csc_matrix | None = None
    JI: sp.csc_matrix | None = None
    JEt: sp.csr_matrix | None = None  # their transposes, made once (scipy builds one per .T)
    JIt: sp.csr_matrix | None = None
    H: np.ndarray | None = None

    def mean_complementarity(self) -> float:
        return float(self.v @ self.dist) / max(len(self.v), 1)


@dataclass
class _Step:
    dx: np.ndarray
    ds: np.ndarray
    dyE: np.ndarray
    dyI: np.ndarray
    ddist: np.ndarray
    dv: np.ndarray

    def combined(self, other: "_Step", weight: float) -> "_Step":
        """(1 - weight) self + weight other."""
        return _Step(*(a + weight * (b - a) for a, b in
                       zip((self.dx, self.ds, self.dyE, self.dyI, self.ddist, self.dv),
                           (other.dx, other.ds, other.dyE, other.dyI, other.ddist, other.dv))))


class _Scaled:
    """The NLP at one parameter and bounds, scaled as IPOPT scales it (gradient-based, at
    the start): index sets, evaluations, residuals and the Newton system.

    The bounds of x and of the slacks s are one vector: dist = B_x x + B_s s + offset
    (rows of +1 for lower bounds, -1 for upper ones)."""

    def __init__(self, ipm: CondensedIPM, p, lbx, ubx, lbg, ubg, x0):
        o = ipm.options
        self.ipm, self.n = ipm, ipm.n
        self.p = np.atleast_1d(np.asarray(p, dtype=float))
        lbx, ubx = np.asarray(lbx, dtype=float), np.asarray(ubx, dtype=float)
        lbg, ubg = np.asarray(lbg, dtype=float), np.asarray(ubg, dtype=float)
        self.m = len(lbg)
        equality = lbg == ubg
        self.E, self.I = np.flatnonzero(equality), np.flatnonzero(~equality)
        self.blockE, self.blockI = ipm._row_blocks(equality)
        x = np.clip(np.asarray(x0, dtype=float), lbx, ubx)
        _, grad = ipm._grad(x, self.p)
        _, jnz = ipm._jac(x, self.p)
        row_max = np.zeros(self.m)
        np.maximum.at(row_max, ipm._jac_rows, np.abs(jnz))
        self.obj_scale = min(1.0, o.nlp_scaling_max_gradient / max(float(np.max(np.abs(grad))), 1e-300))
        self.row_scale = np.minimum(1.0, o.nlp_scaling_max_gradient / np.maximum(row_max, 1e-300))
        self._jnz_scale = self.row_scale[ipm._jac_rows]
        self.bE = lbg[self.E] * self.row_scale[self.E]

        def relaxed(bounds, sign):  # IPOPT's bound_relax_factor: both solve the same NLP
            return bounds + sign * o.bound_relax_factor * np.maximum(1.0, np.abs(bounds))

        self.lbx, self.ubx = relaxed(lbx, -1.0), relaxed(ubx, 1.0)
        self.lsI = relaxed(lbg[self.I] * self.row_scale[self.I], -1.0)
        self.usI = relaxed(ubg[self.I] * self.row_scale[self.I], 1.0)
        n_s = len(self.I)
        self.groups = [np.flatnonzero(np.isfinite(b)) for b in (self.lbx, self.ubx, self.lsI, self.usI)]
        lx, ux, ls, us = self.groups
        cols = np.concatenate([lx, ux, ls + self.n, us + self.n])
        signs = np.concatenate([np.ones(len(lx)), -np.ones(len(ux)), np.ones(len(ls)), -np.ones(len(us))])
        self.n_b = len(cols)
        self.B = sp.csr_matrix((signs, (np.arange(self.n_b), cols)), shape=(self.n_b, self.n + n_s))
        self.Bt = self.B.T.tocsr()
        self.B_squared_t = abs(self.B).T.tocsr()
        self.offset = np.concatenate([-self.lbx[lx], self.ubx[ux], -self.lsI[ls], self.usI[us]])

    # evaluations ------------------------------------------------------------------------
    def _dist(self, x, s) -> np.ndarray:
        return self.B @ np.concatenate([x, s]) + self.offset

    def _values(self, x):
        f, g = self.ipm._fg(x, self.p)
        return float(f[0]) * self.obj_scale, g * self.row_scale

    def _derivatives(self, pt: _Point) -> _Point:
        ipm = self.ipm
        f, grad = ipm._grad(pt.x, self.p)
        g, jnz = ipm._jac(pt.x, self.p)
        pt.f, pt.grad, pt.g = float(f[0]) * self.obj_scale, grad * self.obj_scale, g * self.row_scale
        pt.jac = jnz * self._jnz_scale
        pt.JE, pt.JI = self.blockE.csc(pt.jac), self.blockI.csc(pt.jac)
        pt.JEt, pt.JIt = pt.JE.T, pt.JI.T
        rows, cols = ipm._hess_index
        h = np.zeros((self.n, self.n))
        h[rows, cols] = ipm._hess(pt.x, self.p, [self.obj_scale], self._y(pt) * self.row_scale)[0]
        pt.H = h + np.triu(h, 1).T
        return pt

    def start(self, x0, lam_x0, lam_g0, push: float) -> _Point:
        """x0 and its rows' values pushed ``push`` into their bounds (relative, as IPOPT's
        bound_push); a warm start's multipliers (scaled) split into the bound multipliers,
        pushed likewise; a start without them has bound multipliers 1 and y = 0."""
        x = _pushed(np.asarray(x0, dtype=float), self.lbx, self.ubx, push)
        f, g = self._values(x)
        s = _pushed(g[self.I], self.lsI, self.usI, push)
        lx, ux, ls, us = self.groups
        if lam_x0 is not None:
            lam_x = np.asarray(lam_x0, dtype=float) * self.obj_scale
            y = np.asarray(lam_g0, dtype=float) * self.obj_scale / self.row_scale
            yI = y[self.I]
            # CasADi's signs: a lower bound's multiplier is -lam, an upper one's +lam
            v = np.maximum(np.concatenate([-lam_x[lx], lam_x[ux], -yI[ls], yI[us]]), 0.0) + push
        else:
            y, v = np.zeros(self.m), np.ones(self.n_b)
        pt = _Point(x, s, y[self.E].copy(), y[self.I].copy(), v, self._dist(x, s), f, g)
        return self._derivatives(pt)

    def moved(self, pt: _Point, step: _Step, alpha: float) -> _Point:
        """The primal trial point (f and g only)."""
        x, s = pt.x + alpha * step.dx, pt.s + alpha * step.ds
        f, g = self._values(x)
        return _Point(x, s, pt.yE, pt.yI, pt.v, self._dist(x, s), f, g)

    def accepted(self, trial: _Point, step: _Step, alpha: float, alpha_v: float, mu: float,
                 kappa_sigma: float) -> _Point:
        """The trial point with the multipliers moved (y by the primal step, the bound
        multipliers by theirs, then within kappa_sigma of mu / distance), and its derivatives."""
        trial.yE, trial.yI = trial.yE + alpha * step.dyE, trial.yI + alpha * step.dyI
        trial.v = np.clip(trial.v + alpha_v * step.dv, mu / (kappa_sigma * trial.dist), kappa_sigma * mu / trial.dist)
        return self._derivatives(trial)

    # residuals ----------------------------------------------------------------------------
    def theta(self, pt: _Point) -> float:
        """The constraint violation (1-norm) of the slack formulation."""
        return float(np.sum(np.abs(pt.g[self.E] - self.bE)) + np.sum(np.abs(pt.g[self.I] - pt.s)))

    def barrier(self, pt: _Point, mu: float) -> float:
        with np.errstate(invalid="ignore", divide="ignore"):
            return pt.f - mu * float(np.sum(np.log(pt.dist)))

    def _lagrangian_gradient(self, pt: _Point, bound_multipliers: np.ndarray):
        """The Lagrangian's gradients in x and s with these bound multipliers."""
        bound = self.Bt @ bound_multipliers
        r_x = pt.grad + pt.JEt @ pt.yE + pt.JIt @ pt.yI - bound[: self.n]
        r_s = -pt.yI - bound[self.n:]
        return r_x, r_s

    def optimality_error(self, pt: _Point, mu: float) -> tuple[float, float, float]:
        """IPOPT's scaled optimality error of the barrier problem (mu = 0: of the NLP),
        with its dual and primal parts."""
        o = self.ipm.options
        r_x, r_s = self._lagrangian_gradient(pt, pt.v)
        n_mult = len(pt.yE) + len(pt.yI) + len(pt.v)
        s_d = max(o.s_max, (np.sum(np.abs(pt.yE)) + np.sum(np.abs(pt.yI)) + np.sum(pt.v)) / max(n_mult, 1)) / o.s_max
        s_c = max(o.s_max, np.sum(pt.v) / max(len(pt.v), 1)) / o.s_max
        dual = max(_inf(r_x), _inf(r_s)) / s_d
        primal = max(_inf(pt.g[self.E] - self.bE), _inf(pt.g[self.I] - pt.s))
        comp = _inf(pt.v * pt.dist - mu) / s_c
        return max(dual, primal, comp), dual, primal

    def unscaled_violation(self, pt: _Point) -> float:
        rs = self.row_scale
        return max(_inf((pt.g[self.E] - self.bE) / rs[self.E]), _inf((pt.g[self.I] - pt.s) / rs[self.I]))

    def barrier_slope(self, pt: _Point, step: _Step, mu: float) -> float:
        """The directional derivative of the barrier function along the step."""
        return float(pt.grad @ step.dx - mu * float(np.sum(step.ddist / pt.dist)))

    def unscaled(self, pt: _Point):
        """x and CasADi's multipliers of the unscaled NLP."""
        lam_x = -(self.Bt @ pt.v)[: self.n]
        return pt.x, lam_x / self.obj_scale, self._y(pt) * self.row_scale / self.obj_scale

    def _y(self, pt: _Point) -> np.ndarray:
        """The multipliers of all rows of g (scaled)."""
        y = np.zeros(self.m)
        y[self.E], y[self.I] = pt.yE, pt.yI
        return y

    # the Newton system ------------------------------------------------------------------------
    def factorised(self, pt: _Point, delta_w_last: float):
        """The condensed system factorised with IPOPT's inertia correction: delta_w grown
        until the matrix has n positive and |E| negative eigenvalues, delta_c where the
        equalities' Jacobian is rank deficient. (None, ...) if no delta_w up to 1e40 works."""
        n, nE = self.n, len(self.E)
        sigma = self.B_squared_t @ (pt.v / pt.dist)
        sig_x, sig_s = sigma[:n], sigma[n:]
        JEd = self.blockE.dense(pt.jac)
        base = pt.H + self.blockI.gram(pt.jac, sig_s)
        base.flat[:: n + 1] += sig_x
        # delta_w also on the slacks' block, as IPOPT adds it (on the unknowns alone a warm
        # start took 64 iterations instead of 21): + delta_w J_I^T J_I, formed when needed
        gram = None
        null_space = _NullSpace.of(JEd)
        # a rank-deficient J_E (IPOPT finds it as zero pivots) is regularised by delta_c
        delta_w = 0.0
        delta_c = 0.0 if null_space is not None else 1e-8 * max(pt.mean_complementarity(), 1e-20) ** 0.25
        for _ in range(60):
            W = base
            if delta_w > 0.0:
                gram = self.blockI.gram(pt.jac, np.ones(len(sig_s))) if gram is None else gram
                W = base + delta_w * gram
                W.flat[:: n + 1] += delta_w
            solver = None
            if null_space is not None:
                solver = null_space.factorised(W)  # None: the inertia is wrong
            else:
                K = np.empty((n + nE, n + nE))
                K[:n, :n], K[n:, :n], K[:n, n:] = W, JEd, JEd.T
                K[n:, n:] = -delta_c * np.eye(nE)
                factor, pivots, info = lapack.dsytrf(K, lower=1)
                if info >= 0 and _inertia(factor, pivots, ZERO_PIVOT) == (n, nE, 0):
                    solver = _LdlSolver(factor, pivots)
            if solver is not None:
                return _Factorised(self, solver, sig_s + delta_w), (delta_w if delta_w > 0 else delta_w_last)
            if delta_w == 0.0:
                delta_w = 1e-4 if delta_w_last == 0.0 else max(1e-20, delta_w_last / 3)
            else:
                delta_w *= 100.0 if delta_w_last == 0.0 else 8.0
            if delta_w > 1e40:
                break
        return None, delta_w_last


class _NullSpace:
    """The saddle-point system [W, A^T; A, 0] of a full-row-rank A by its null space:
    A^T = [Y Z] [R; 0]. Its inertia is (n, m, 0) exactly when Z^T W Z is positive
    definite (then a Cholesky factor of it exists), the test IPOPT makes on the whole
    matrix; the QR factorisation serves every delta_w of an iteration."""

    RANK_TOLERANCE = 1e-10

    def __init__(self, a: np.ndarray, q: np.ndarray, r: np.ndarray):
        m = a.shape[0]
        self.a, self.y, self.z, self.r = a, q[:, :m], q[:, m:], r[:m, :m]

    @classmethod
    def of(cls, a: np.ndarray) -> "_NullSpace | None":
        q, r = sla.qr(a.T, check_finite=False)
        d = np.abs(np.diag(r))
        if d.size and d.min() <= cls.RANK_TOLERANCE * max(d.max(), 1e-300):
            return None
        return cls(a, q, r)

    def factorised(self, w: np.ndarray) -> "_NullSpaceSolver | None":
        wz = w @ self.z
        try:
            return _NullSpaceSolver(self, w, sla.cho_factor(self.z.T @ wz, lower=True, check_finite=False))
        except np.linalg.LinAlgError:
            return None


class _NullSpaceSolver:
    def __init__(self, space: _NullSpace, w: np.ndarray, reduced_factor):
        self.space, self.w, self.reduced_factor = space, w, reduced_factor

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """dx = Y a + Z b with R^T a = r2 (A dx = r2), (Z^T W Z) b = Z^T (r1 - W Y a), and
        R dy = Y^T (r1 - W dx) (the rows of the first block along Y)."""
        sp_, n = self.space, self.w.shape[0]
        r1, r2 = rhs[:n], rhs[n:]
        a = sla.solve_triangular(sp_.r, r2, trans="T", check_finite=False)
        ya = sp_.y @ a
        b = sla.cho_solve(self.reduced_factor, sp_.z.T @ (r1 - self.w @ ya), check_finite=False)
        dx = ya + sp_.z @ b
        dy = sla.solve_triangular(sp_.r, sp_.y.T @ (r1 - self.w @ dx), check_finite=False)
        return np.concatenate([dx, dy])


class _LdlSolver:
    def __init__(self, factor, pivots):
        self.factor, self.pivots = factor, pivots

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return lapack.dsytrs(self.factor, self.pivots, rhs, lower=1)[0]


class _Factorised:
    def __init__(self, nlp: _Scaled, solver, D: np.ndarray):
        self.nlp, self.solver, self.D = nlp, solver, D

    def step(self, pt: _Point, targets: np.ndarray) -> _Step:
        """The Newton step towards the complementarity ``targets`` (mu: the centred step;
        0: the affine one)."""
        nlp, n = self.nlp, self.nlp.n
        rb_x, rb_s = nlp._lagrangian_gradient(pt, targets / pt.dist)
        cE, cI = pt.g[nlp.E] - nlp.bE, pt.g[nlp.I] - pt.s
        sol = self.solver.solve(np.concatenate([-rb_x - pt.JIt @ (self.D * cI + rb_s), -cE]))
        dx, dyE = sol[:n], sol[n:]
        ds = pt.JI @ dx + cI
        dyI = self.D * ds + rb_s
        ddist = nlp.B @ np.concatenate([dx, ds])
        dv = targets / pt.dist - pt.v - (pt.v / pt.dist) * ddist
        return _Step(dx, ds, dyE, dyI, ddist, dv)


def _inertia(factor: np.ndarray, pivots: np.ndarray, zero: float) -> tuple[int, int, int]:
    """(positive, negative, zero) eigenvalues of a symmetric matrix from its LAPACK
    ?sytrf (lower) factorisation: those of the block-diagonal D (Sylvester's law)."""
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
            if abs(det) <= zero:
                nul += 1
                pos, neg = pos + (a + c > 0), neg + (a + c <= 0)
            elif det < 0:
                pos, neg = pos + 1, neg + 1
            elif a + c > 0:
                pos += 2
            else:
                neg += 2
            k += 2
    return pos, neg, nul


def _inf(v: np.ndarray) -> float:
    return float(np.max(np.abs(v))) if v.size else 0.0


def _pushed(values, lower, upper, push) -> np.ndarray:
    """``values`` moved inside their bounds by ``push`` relative (IPOPT's bound_push);
    between two bounds closer than that, to their middle."""
    with np.errstate(invalid="ignore"):
        lo = np.where(np.isfinite(lower), lower + push * np.maximum(1.0, np.abs(lower)), -np.inf)
        hi = np.where(np.isfinite(upper), upper - push * np.maximum(1.0, np.abs(upper)), np.inf)
        both = np.isfinite(lower) & np.isfinite(upper)
        middle = np.where(both, 0.5 * (lower + upper), 0.0)
    lo = np.where(both & (lo > middle), middle, lo)
    hi = np.where(both & (hi < middle), middle, hi)
    return np.clip(np.asarray(values, dtype=float), lo, hi)


def _fraction_to_boundary(values: np.ndarray, steps: np.ndarray, tau: float) -> float:
    """The largest alpha in (0, 1] keeping values + alpha steps >= (1 - tau) values."""
    neg = steps < 0
    if not np.any(neg):
        return 1.0
    return min(1.0, float(np.min(-tau * values[neg] / steps[neg])))


def _alpha_min(theta: float, slope: float, theta_min: float) -> float:
    """Waechter & Biegler's smallest step before restoration (eq. 23), gamma_alpha 0.05."""
    gamma_theta, gamma_phi = 1e-5, 1e-8
    if slope < 0:
        candidates = [gamma_theta, gamma_phi * theta / -slope]
        if theta <= theta_min:
            candidates.append(theta ** 1.1 / (-slope) ** 2.3)
        return 0.05 * min(candidates)
    return 0.05 * gamma_theta
