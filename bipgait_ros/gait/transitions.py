"""Transition postures (i), (m), (f) of a step from x_B and l_s (paper eqs. 36-51).

x_B = (q3i, q4i, q5i, q6i, q3m, q4m, q5m, q9m, dq1i, dq2i, dq3i, dq1m, dq2m, dq3m)
(eq. 51 prints q6m where section 4.2.2 means q9m; MODEL.md). Ground points, in the
step's frame: front heel A6 at the origin, rear toe B9 at (l_F - l_rear, 0), where
l_rear is the length of the previous step (l_s itself in a periodic gait; a transition
step's rear foot was placed by the gait before it); the stance foot is flat (alpha = 0,
eq. 36).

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


X_I = (0, 1, 2, 3, 8, 9, 10)
"""Positions in x_B of the heel-strike parameters (q3i, q4i, q5i, q6i, dq1i, dq2i, dq3i)."""

X_M = (4, 5, 6, 7, 11, 12, 13)
"""Positions in x_B of the toe-off parameters (q3m, q4m, q5m, q9m, dq1m, dq2m, dq3m)."""


def _hip_jacobians(kin: Kinematics):
    """Jacobians of the hip from a heel and from a toe pivot, on fresh symbols."""
    a = ca.SX.sym("a", 3)
    hip_heel = kin.hip_from_heel(ca.vertcat(0.0, 0.0), a[0], a[1], a[2])
    hip_toe = kin.hip_from_toe(ca.SX.zeros(2), a[0], a[1], a[2])
    return (ca.Function("jac_heel", [a], [ca.jacobian(hip_heel, a)]),
            ca.Function("jac_toe", [a], [ca.jacobian(hip_toe, a)]))


def heel_strike_posture(kin: Kinematics, x_i, l_rear):
    """(i), eqs. (38)-(39), (42)-(46): front heel touching at the origin with its foot at
    q6i, rear foot flat and at rest with its toe at (l_F - l_rear, 0).

    ``x_i`` = (q3i, q4i, q5i, q6i, dq1i, dq2i, dq3i); ``l_rear`` is the length of the step
    that brought the rear foot there (the step length itself in a periodic gait).
    Returns (q_i, dq_i).
    """
    l_f = kin.robot.foot_geometry.sole_length
    jac_heel, jac_toe = _hip_jacobians(kin)
    q3i, q4i, q5i, q6i = (x_i[k] for k in range(4))
    hip_vel = ca.vertcat(x_i[4], x_i[5])
    hip = kin.hip_from_heel(ca.vertcat(0.0, 0.0), q4i, q5i, q6i)
    q7i, q8i = kin.leg_ik(hip, kin.ankle_from_toe(ca.vertcat(l_f - l_rear, 0.0), 0.0))
    q_i = ca.vertcat(hip, q3i, q4i, q5i, q6i, q7i, q8i, 0.0)
    front_rates = _right_pseudo_inverse_solve(jac_heel(ca.vertcat(q4i, q5i, q6i)), hip_vel)
    rear_rates = ca.solve(jac_toe(ca.vertcat(q7i, q8i, 0.0))[:, 0:2], hip_vel)  # eq. (44)
    return q_i, ca.vertcat(hip_vel, x_i[6], front_rates, rear_rates, 0.0)


def toe_off_posture(kin: Kinematics, x_m, l_rear):
    """(m), eqs. (47)-(50): front foot flat at rest with its heel at the origin, rear foot
    at q9m pivoting on its toe at (l_F - l_rear, 0).

    ``x_m`` = (q3m, q4m, q5m, q9m, dq1m, dq2m, dq3m). Returns (q_m, dq_m).
    """
    l_f = kin.robot.foot_geometry.sole_length
    jac_heel, jac_toe = _hip_jacobians(kin)
    q3m, q4m, q5m, q9m = (x_m[k] for k in range(4))
    hip_vel = ca.vertcat(x_m[4], x_m[5])
    hip = kin.hip_from_heel(ca.vertcat(0.0, 0.0), q4m, q5m, 0.0)
    q7m, q8m = kin.leg_ik(hip, kin.ankle_from_toe(ca.vertcat(l_f - l_rear, 0.0), q9m))
    q_m = ca.vertcat(hip, q3m, q4m, q5m, 0.0, q7m, q8m, q9m)
    front_rates = ca.solve(jac_heel(ca.vertcat(q4m, q5m, 0.0))[:, 0:2], hip_vel)  # eq. (48)
    rear_rates = _right_pseudo_inverse_solve(jac_toe(ca.vertcat(q7m, q8m, q9m)), hip_vel)
    return q_m, ca.vertcat(hip_vel, x_m[6], front_rates, 0.0, rear_rates)


def next_step_frame(q_next, dq_next, l_s):
    """A state given in the next step's frame, seen from this step's frame: legs
    swapped, x shifted by the step length (eqs. 37, 41)."""
    return swap_legs(q_next) + ca.vertcat(l_s, 0, 0, 0, 0, 0, 0, 0, 0), swap_legs(dq_next)


def transition_postures(kin: Kinematics, x_b, l_s) -> TransitionPostures:
    """Eqs. (36)-(50): the three boundary configurations of a periodic step."""
    q_i, dq_i = heel_strike_posture(kin, ca.vertcat(*[x_b[k] for k in X_I]), l_s)
    q_m, dq_m = toe_off_posture(kin, ca.vertcat(*[x_b[k] for k in X_M]), l_s)
    q_f, dq_f = next_step_frame(q_i, dq_i, l_s)  # eqs. (37), (41)
    return TransitionPostures(q_i, dq_i, q_m, dq_m, q_f, dq_f)


def swap_legs(v):
    """Exchange leg 1 and leg 2 in a q-shaped vector (eqs. 37, 41)."""
    return ca.vertcat(*[v[k] for k in SWAP])
