"""Transition postures (i), (m), (f) of a step from x_B and l_s (paper eqs. 36-51).

x_B = (q3i, q4i, q5i, q6i, q3m, q4m, q5m, q9m, dq1i, dq2i, dq3i, dq1m, dq2m, dq3m)
(eq. 51 prints q6m where section 4.2.2 means q9m; MODEL.md). Ground points, in the
step's frame: front heel A6 at the origin, rear toe B9 at (l_F - l_s, 0); the stance
foot is flat (alpha = 0, eq. 36).

* (i): front heel touches with the foot at q6i, rear foot flat. Legs placed by eqs.
  (38)-(39); the front leg's velocities are the minimal-norm solution (46) of zero
  heel velocity (45); the rear ankle is at rest (42)-(44).
* (m): front foot flat and at rest (47)-(48); rear foot at q9m pivoting on its toe,
  its leg velocities the minimal-norm solution (50) of zero toe velocity (49).
* (f): (i) with the legs swapped and x shifted by l_s (eqs. 37, 41). Eq. (37) as
  printed reads q4f = q4i, q5f = q5i; with (41) and Fig. 7 the stance leg at (f) is
  the rear leg at (i): q4f = q7i, q5f = q8i.

All functions take CasADi symbols or numbers.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from bipgait_ros.model.kinematics import Kinematics

X_B_NAMES = ("q3i", "q4i", "q5i", "q6i", "q3m", "q4m", "q5m", "q9m",
             "dq1i", "dq2i", "dq3i", "dq1m", "dq2m", "dq3m")

SWAP = (0, 1, 2, 6, 7, 8, 3, 4, 5)
"""Permutation of q exchanging the legs: q_swapped = q[SWAP]."""


@dataclass
class TransitionPostures:
    """Full q and dq (9-vectors, CasADi expressions) at (i), (m) and (f)."""

    q_i: object
    dq_i: object
    q_m: object
    dq_m: object
    q_f: object
    dq_f: object


def _right_pseudo_inverse_solve(jac, rhs):
    """Minimal-norm x with jac x = rhs: x = J^T (J J^T)^-1 rhs (eqs. 46, 50)."""
    return ca.mtimes(jac.T, ca.solve(ca.mtimes(jac, jac.T), rhs))


def transition_postures(kin: Kinematics, x_b, l_s) -> TransitionPostures:
    """Eqs. (36)-(50): the three boundary configurations of a step."""
    l_f = kin.robot.foot_geometry.sole_length
    front_heel = ca.vertcat(0.0, 0.0)
    rear_toe = ca.vertcat(l_f - l_s, 0.0)
    q3i, q4i, q5i, q6i, q3m, q4m, q5m, q9m = (x_b[k] for k in range(8))
    hip_vel_i = ca.vertcat(x_b[8], x_b[9])
    hip_vel_m = ca.vertcat(x_b[11], x_b[12])

    # Jacobians of the hip relations, taken symbolically on fresh symbols.
    a = ca.SX.sym("a", 3)
    hip_heel = kin.hip_from_heel(front_heel, a[0], a[1], a[2])
    hip_toe = kin.hip_from_toe(ca.SX.zeros(2), a[0], a[1], a[2])
    jac_heel = ca.Function("jac_heel", [a], [ca.jacobian(hip_heel, a)])
    jac_toe = ca.Function("jac_toe", [a], [ca.jacobian(hip_toe, a)])

    # (i): eqs. (38)-(39), (42)-(46)
    hip_i = kin.hip_from_heel(front_heel, q4i, q5i, q6i)
    rear_ankle_i = kin.ankle_from_toe(rear_toe, 0.0)
    q7i, q8i = kin.leg_ik(hip_i, rear_ankle_i)
    q_i = ca.vertcat(hip_i, q3i, q4i, q5i, q6i, q7i, q8i, 0.0)
    front_rates_i = _right_pseudo_inverse_solve(jac_heel(ca.vertcat(q4i, q5i, q6i)), hip_vel_i)
    rear_rates_i = ca.solve(jac_toe(ca.vertcat(q7i, q8i, 0.0))[:, 0:2], hip_vel_i)  # eq. (44)
    dq_i = ca.vertcat(hip_vel_i, x_b[10], front_rates_i, rear_rates_i, 0.0)

    # (m): eqs. (47)-(50)
    hip_m = kin.hip_from_heel(front_heel, q4m, q5m, 0.0)
    rear_ankle_m = kin.ankle_from_toe(rear_toe, q9m)
    q7m, q8m = kin.leg_ik(hip_m, rear_ankle_m)
    q_m = ca.vertcat(hip_m, q3m, q4m, q5m, 0.0, q7m, q8m, q9m)
    front_rates_m = ca.solve(jac_heel(ca.vertcat(q4m, q5m, 0.0))[:, 0:2], hip_vel_m)  # eq. (48)
    rear_rates_m = _right_pseudo_inverse_solve(jac_toe(ca.vertcat(q7m, q8m, q9m)), hip_vel_m)
    dq_m = ca.vertcat(hip_vel_m, x_b[13], front_rates_m, 0.0, rear_rates_m)

    # (f): eqs. (37), (41)
    q_f = swap_legs(q_i) + ca.vertcat(l_s, 0, 0, 0, 0, 0, 0, 0, 0)
    dq_f = swap_legs(dq_i)
    return TransitionPostures(q_i, dq_i, q_m, dq_m, q_f, dq_f)


def swap_legs(v):
    """Exchange leg 1 and leg 2 in a q-shaped vector (eqs. 37, 41)."""
    return ca.vertcat(*[v[k] for k in SWAP])
