"""Clamped C2 cubic splines through uniformly spaced knots (paper section 5.1, Fig. 8).

Each phase's coordinates are splines over that phase's own normalised time
tau = t / T in [0, 1], through ``n`` uniform knots, with the end slopes prescribed by
the transition velocities (a clamped spline). A cubic spline is linear in its data,
so with p = (y_0 .. y_{n-1}, s_0, s_1) (knot values, then dq/dtau at both ends):

    q(tau) = b(tau) . p,   q'(tau) = b'(tau) . p,   q''(tau) = b''(tau) . p

The basis rows b are computed once, numerically, from the tridiagonal moment equations
(the paper's ref. 20); the optimiser then only multiplies constant matrices. Physical
derivatives follow from the chain rule: dq/dt = q' / T, d2q/dt2 = q'' / T^2.

The same splines have a local basis: uniform cubic B-splines, n + 2 control points c
with p = K c (:meth:`ClampedSpline.control_map`). A value at tau depends on four
control points only, where b(tau) . p depends on every knot; the NLP lifts c so that
its KKT matrix stays banded.
"""
from __future__ import annotations

import numpy as np


_BSPLINE_SEGMENT = np.array([[-1.0, 3.0, -3.0, 1.0],
                             [3.0, -6.0, 3.0, 0.0],
                             [-3.0, 0.0, 3.0, 0.0],
                             [1.0, 4.0, 1.0, 0.0]]) / 6.0
"""Uniform cubic B-spline segment: [u^3 u^2 u 1] @ this @ (c_k .. c_k+3)."""


class ClampedSpline:
    """The linear map from spline data p (n knots + 2 end slopes) to values at any tau."""

    def __init__(self, n_knots: int):
        if n_knots < 2:
            raise ValueError(f"a spline needs at least 2 knots, got {n_knots}")
        self.n_knots = n_knots
        self.knots = np.linspace(0.0, 1.0, n_knots)
        self.h = 1.0 / (n_knots - 1)
        self._moments = self._moment_map()

    @property
    def n_params(self) -> int:
        return self.n_knots + 2

    def _moment_map(self) -> np.ndarray:
        """Matrix K with moments m = q''(knots) = K p, from the C2 conditions.

        Interior knots: m_{k-1} + 4 m_k + m_{k+1} = 6 (y_{k-1} - 2 y_k + y_{k+1}) / h^2;
        clamped ends: 2 m_0 + m_1 = 6 ((y_1 - y_0)/h - s_0)/h, and symmetrically.
        """
        n, h = self.n_knots, self.h
        lhs = np.zeros((n, n))
        rhs = np.zeros((n, n + 2))
        lhs[0, 0], lhs[0, 1] = 2.0, 1.0
        rhs[0, 0], rhs[0, 1], rhs[0, n] = -6.0 / h**2, 6.0 / h**2, -6.0 / h
        lhs[-1, -1], lhs[-1, -2] = 2.0, 1.0
        rhs[-1, n - 1], rhs[-1, n - 2], rhs[-1, n + 1] = -6.0 / h**2, 6.0 / h**2, 6.0 / h
        for k in range(1, n - 1):
            lhs[k, k - 1 : k + 2] = (1.0, 4.0, 1.0)
            rhs[k, k - 1 : k + 2] = np.array([6.0, -12.0, 6.0]) / h**2
        return np.linalg.solve(lhs, rhs)

    @staticmethod
    def _checked(tau) -> np.ndarray:
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        if np.any(tau < -1e-12) or np.any(tau > 1.0 + 1e-12):
            raise ValueError("tau must lie in [0, 1]")
        return tau

    def _interval(self, tau):
        """Interval index k of each tau and the local coordinate u in [0, 1] on it."""
        k = np.clip(np.floor(tau / self.h).astype(int), 0, self.n_knots - 2)
        return k, (tau - self.knots[k]) / self.h

    def basis(self, tau, derivative: int = 0) -> np.ndarray:
        """Rows b^(derivative)(tau) for each tau: shape (len(tau), n_knots + 2)."""
        tau = self._checked(tau)
        n, h = self.n_knots, self.h
        k, b = self._interval(tau)
        a = 1.0 - b  # weight of the left knot
        rows = np.zeros((len(tau), n + 2))
        ml = self._moments[k]
        mr = self._moments[k + 1]
        idx = np.arange(len(tau))
        if derivative == 0:
            rows[idx, k] += a
            rows[idx, k + 1] += b
            rows += ((a**3 - a) * h * h / 6.0)[:, None] * ml + ((b**3 - b) * h * h / 6.0)[:, None] * mr
        elif derivative == 1:
            rows[idx, k] -= 1.0 / h
            rows[idx, k + 1] += 1.0 / h
            rows += (-(3 * a * a - 1) * h / 6.0)[:, None] * ml + ((3 * b * b - 1) * h / 6.0)[:, None] * mr
        elif derivative == 2:
            rows += a[:, None] * ml + b[:, None] * mr
        else:
            raise ValueError("derivative must be 0, 1 or 2")
        return rows

    def local_basis(self, tau, derivative: int = 0) -> np.ndarray:
        """Uniform cubic B-spline rows N^(derivative)(tau): shape (len(tau), n_knots + 2).

        Four non-zeros per row (control points k .. k+3 on interval k), exact zeros
        elsewhere; derivatives are with respect to tau.
        """
        tau = self._checked(tau)
        k, u = self._interval(tau)
        powers = [np.stack([u**3, u**2, u, np.ones_like(u)], axis=1),
                  np.stack([3 * u**2, 2 * u, np.ones_like(u), np.zeros_like(u)], axis=1) / self.h,
                  np.stack([6 * u, 2 * np.ones_like(u), np.zeros_like(u), np.zeros_like(u)], axis=1) / self.h**2]
        if derivative not in (0, 1, 2):
            raise ValueError("derivative must be 0, 1 or 2")
        local = powers[derivative] @ _BSPLINE_SEGMENT  # (len(tau), 4)
        rows = np.zeros((len(tau), self.n_knots + 2))
        for j in range(4):
            rows[np.arange(len(tau)), k + j] = local[:, j]
        return rows

    def control_map(self) -> np.ndarray:
        """K with spline data p = K c from the B-spline control points c (square, invertible)."""
        return np.vstack([self.local_basis(self.knots), self.local_basis([0.0, 1.0], 1)])

    def fit_params(self, values_at_knots, slope0, slope1) -> np.ndarray:
        """p = (knot values (n, d), dq/dtau at tau = 0, at tau = 1) stacked, shape (n + 2, d)."""
        return np.vstack([np.asarray(values_at_knots, dtype=float), slope0, slope1])


def gauss_legendre_points(n_intervals: int, points_per_interval: int):
    """Quadrature nodes and weights on [0, 1], Gauss-Legendre on each spline interval.

    Inside one interval the torques are smooth functions of a cubic, so a few Gauss
    points per interval integrate the criterion (eq. 59) to high accuracy.
    """
    x, w = np.polynomial.legendre.leggauss(points_per_interval)
    h = 1.0 / n_intervals
    nodes = np.concatenate([(k + 0.5 * (x + 1.0)) * h for k in range(n_intervals)])
    weights = np.tile(0.5 * h * w, n_intervals)
    return nodes, weights
