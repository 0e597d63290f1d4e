"""The two gait phases as point functions of their splined coordinates.

Each phase splines only independent coordinates, so the contact conditions hold
exactly, at every instant, not only at knots:

* Double support: ``DS_COORDS`` = (q3, q4, q5, q6, q9). The front leg pivots on its
  heel at the origin, which places the hip (eq. 39); the rear foot pivots on its toe
  at (l_F - l_s, 0) and the rear leg reaches it by inverse kinematics on the
  knee-forward branch (eq. 38). The closure phi_R = phi_F = 0 (eq. 10) is then an
  identity; torques and forces come from the pseudo-inverse (eq. 16) or from the
  torque-optimal point of the solution line.
* Single support: the reduced coordinates q* = (q3, q4, q5, q7, q8, q9) (eq. 19), the
  stance foot flat with its heel at the origin; torques and stance-foot forces from the
  reduced model (eqs. 25-26) and the foot's equilibrium.

Each point function maps (coordinates, d/dt, d2/dt2, l_s) to the full state, the
torques u = (u4..u9), the contact forces and the geometric quantities the constraints
need; it is built once as an SX ``Function`` and evaluated at many instants.
"""
from __future__ import annotations

import casadi as ca

from bipgait_ros.model.dynamics import SS_COORDS, BipedDynamics
from bipgait_ros.model.kinematics import relative_joint_angles

DS_COORDS = (2, 3, 4, 5, 8)
"""0-based indices in q of the splined double-support coordinates (q3, q4, q5, q6, q9)."""

DS_COORDS_PENALTY = tuple(range(9))
"""With the paper's penalty closure (eqs. 17-18) double support splines all of q."""

FORCE_SPLITS = ("pinv", "torque_optimal")
CLOSURES = ("exact", "penalty")

POINT_OUTPUTS = ("q", "dq", "ddq", "u", "forces", "joints", "feet")
"""Outputs of both point functions.

forces: the 8 columns of cycle.FORCE_NAMES (ground on each foot, heel/toe, x/y).
joints: the six relative joint angles (hip, knee, ankle of leg 1, then leg 2).
feet: heel and toe points of both feet, (A6, B6, A9, B9) as 8 numbers.
"""


def obstacle_height(x, l_s, sole_length, apex, l_rear=None):
    """Height of the virtual obstacle (eq. 35, Fig. 6) at abscissa x, 0 outside it.

    A circular arc from the swing toe's take-off point x = l_F - l_rear to the swing
    heel's landing point x = l_s, with apex height ``apex`` at its middle; l_rear, the
    previous step's length, is l_s in a periodic gait (the default).
    """
    x_start = sole_length - (l_s if l_rear is None else l_rear)
    chord = l_s - x_start
    radius = (chord * chord / 4.0 + apex * apex) / (2.0 * apex)
    middle = 0.5 * (x_start + l_s)
    centre_y = apex - radius
    # A chord shorter than twice the apex (start and stop steps) puts the circle's centre
    # above the ground: the height is the arc's only between its end points. The floor
    # under the square root keeps its derivative finite where it is not used.
    arc = centre_y + ca.sqrt(ca.fmax(radius * radius - (x - middle) ** 2, 1e-12))
    return ca.if_else((x - x_start) * (l_s - x) > 0.0, ca.fmax(0.0, arc), 0.0)


def _time_derivatives(q_expr, coords, rates, accels):
    """dq = J dq_c and ddq = J ddq_c + (dJ/dt) dq_c for q = q(coords), exactly."""
    dq = ca.jtimes(q_expr, coords, rates)
    ddq = ca.jtimes(q_expr, coords, accels) + ca.jtimes(dq, coords, rates)
    return dq, ddq


class Phases:
    """Point functions of both phases for one robot, DS force split and DS closure.

    ``closure="exact"`` (default) splines the independent DS coordinates so that eq. (10)
    holds identically; ``closure="penalty"`` is the paper's choice: all nine coordinates
    are splined and the closure residual is penalised in the criterion (eqs. 17-18).
    """

    def __init__(self, dyn: BipedDynamics, force_split: str = "pinv", closure: str = "exact"):
        if force_split not in FORCE_SPLITS:
            raise ValueError(f"force_split must be one of {FORCE_SPLITS}, got {force_split!r}")
        if closure not in CLOSURES:
            raise ValueError(f"closure must be one of {CLOSURES}, got {closure!r}")
        self.dyn = dyn
        self.kin = dyn.kin
        self.force_split = force_split
        self.closure = closure
        self.ds_coords = DS_COORDS if closure == "exact" else DS_COORDS_PENALTY
        self.double_support = self._build_double_support()
        self.single_support = self._build_single_support()

    def ds_configuration(self, qc, l_s):
        """Full q of double support from (q3, q4, q5, q6, q9) (eqs. 38-39)."""
        kin = self.kin
        l_f = kin.robot.foot_geometry.sole_length
        q3, q4, q5, q6, q9 = (qc[k] for k in range(5))
        hip = kin.hip_from_heel(ca.vertcat(0.0, 0.0), q4, q5, q6)
        rear_ankle = kin.ankle_from_toe(ca.vertcat(l_f - l_s, 0.0), q9)
        q7, q8 = kin.leg_ik(hip, rear_ankle)
        return ca.vertcat(hip, q3, q4, q5, q6, q7, q8, q9)

    def _feet(self, q):
        kin = self.kin
        return ca.vertcat(kin.heel(q, 1), kin.toe(q, 1), kin.heel(q, 2), kin.toe(q, 2))

    def _build_double_support(self):
        n = len(self.ds_coords)
        qc, dqc, ddqc = (ca.SX.sym(name, n) for name in ("qc", "dqc", "ddqc"))
        l_s = ca.SX.sym("l_s")
        if self.closure == "exact":
            q = self.ds_configuration(qc, l_s)
            dq, ddq = _time_derivatives(q, qc, dqc, ddqc)
        else:
            q, dq, ddq = qc, dqc, ddqc
        solve = self.dyn.ds_pinv if self.force_split == "pinv" else self.dyn.ds_torque_optimal
        u_star = solve(q, dq, ddq)  # (u, F_R, F_F), eqs. (13)-(16)
        f_rear, f_front = u_star[6:8], u_star[8:10]
        forces = ca.vertcat(f_front, 0.0, 0.0, 0.0, 0.0, f_rear)
        return ca.Function(
            "double_support", [qc, dqc, ddqc, l_s],
            [q, dq, ddq, u_star[0:6], forces, relative_joint_angles(q), self._feet(q)],
            ["qc", "dqc", "ddqc", "l_s"], list(POINT_OUTPUTS),
        )

    def _build_single_support(self):
        qc, dqc, ddqc = (ca.SX.sym(n, 6) for n in ("qc", "dqc", "ddqc"))
        l_s = ca.SX.sym("l_s")
        q, dq, ddq = self.dyn.ss_embedding(qc, dqc, ddqc)
        u, _, contact = self.dyn.ss_reduced(qc, dqc, ddqc)
        f_tangential, f_heel, f_toe = contact[0], contact[1], contact[2]
        forces = ca.vertcat(f_tangential, f_heel, 0.0, f_toe, 0.0, 0.0, 0.0, 0.0)
        return ca.Function(
            "single_support", [qc, dqc, ddqc, l_s],
            [q, dq, ddq, u, forces, relative_joint_angles(q), self._feet(q)],
            ["qc", "dqc", "ddqc", "l_s"], list(POINT_OUTPUTS),
        )


__all__ = ["CLOSURES", "DS_COORDS", "DS_COORDS_PENALTY", "SS_COORDS", "FORCE_SPLITS", "POINT_OUTPUTS", "Phases", "obstacle_height"]
