"""Dynamics of the biped, written once as energies and differentiated by CasADi.

* Flying 9-DOF model (paper eq. 12): M(q) ddq + C(q, dq) + G(q) = D u + J^T F.
* Double support (DS, eqs. 13-16): u* = (u, F_R, F_F) from (q, dq, ddq) by the
  right pseudo-inverse of A = (D, J_R^T, J_F^T), or the torque-optimal point of the
  one-dimensional solution line.
* Single support (SS, eqs. 19-29): the reduced model in q* = (q3, q4, q5, q7, q8, q9)
  with the stance foot flat and fixed (its heel at the origin), giving u and the
  stance-foot forces F_O6, F_AB6x, F_A6y, F_B6y.

Only the kinetic and potential energies of the links are hand-written
(:meth:`BipedDynamics.energies`); mass matrix, Coriolis and gravity terms come from
:func:`lagrange_terms` and every model's B = M ddq + C + G from :func:`lagrange_bias`,
both by differentiating the energies, so there is one copy of the dynamics. Like
Pinocchio's ``Model``, a :class:`BipedDynamics` is built once and holds CasADi
``Function`` objects that accept numbers or symbols.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from bipgait_ros.model.kinematics import LINKS, Kinematics, in_frame, relative_joint_angles
from bipgait_ros.model.robot import RobotParams

SS_COORDS = (2, 3, 4, 6, 7, 8)
"""0-based indices in q of the SS reduced coordinates q* = (q3, q4, q5, q7, q8, q9) (eq. 19)."""


def lagrange_terms(kinetic, potential, q, dq):
    """M, C, G of L = T - V for T = 1/2 dq^T M(q) dq (Euler-Lagrange, exact).

    C(q, dq) = d/dt(dT/d dq) - M ddq - dT/dq = (d(M dq)/dq) dq - dT/dq,
    G(q) = dV/dq.
    """
    mass = ca.hessian(kinetic, dq)[0]
    momentum = ca.mtimes(mass, dq)
    coriolis = ca.mtimes(ca.jacobian(momentum, q), dq) - ca.gradient(kinetic, q)
    gravity = ca.gradient(potential, q)
    return mass, coriolis, gravity


def lagrange_bias(kinetic, potential, q, dq, ddq):
    """B = M ddq + C + G = d/dt(dT/d dq) - dT/dq + dV/dq (Euler-Lagrange), exactly.

    The same B as :func:`lagrange_terms` gives, taken as directional derivatives of the
    momentum dT/d dq along (dq, ddq) rather than through the full matrices M and
    d(M dq)/dq: about a fifth fewer operations in every point function.
    """
    momentum = ca.gradient(kinetic, dq)
    return (ca.jtimes(momentum, q, dq) + ca.jtimes(momentum, dq, ddq)
            - ca.gradient(kinetic, q) + ca.gradient(potential, q))


def input_matrix() -> np.ndarray:
    """D (9 x 6, eq. 12): a joint torque acts +u on its child link, -u on its parent.

    u4 hip 1 (trunk q3 -> thigh q4), u5 knee 1 (q4 -> q5), u6 ankle 1 (q5 -> q6),
    u7 hip 2 (q3 -> q7), u8 knee 2 (q7 -> q8), u9 ankle 2 (q8 -> q9).
    """
    pairs = ((2, 3), (3, 4), (4, 5), (2, 6), (6, 7), (7, 8))
    d = np.zeros((9, 6))
    for col, (parent, child) in enumerate(pairs):
        d[parent, col] = -1.0
        d[child, col] = 1.0
    return d


def relative_angle_matrix() -> np.ndarray:
    """R (6 x 9) with relative joint velocities = R dq; note R = D^T."""
    return input_matrix().T


class BipedDynamics:
    """The biped's physics as CasADi functions, built once from :class:`RobotParams`.

    Functions (all CasADi ``Function``; call with numpy arrays or symbols):

    * ``mass(q)``, ``coriolis(q, dq)``, ``gravity(q)``: flying model, eq. (12).
    * ``bias(q, dq, ddq)``: B = M ddq + C + G (eq. 1).
    * ``energy(q, dq)``: (T, V).
    * ``ds_pinv(q, dq, ddq, l_s)``, ``ds_torque_optimal(q, dq, ddq, l_s)``: u* = (u, F_R, F_F).
    * ``ss_reduced(qs, dqs, ddqs)``: (u, F_O6, [F_AB6x, F_A6y, F_B6y]) from q*.
    * ``ss_flying(q, dq, ddq)``: the same forces from the full flying model with the
      stance foot's heel and toe forces as unknowns (a check on the reduced model).
    * ``ss_embedding(qs)``: full q from q* (stance heel at the origin, foot flat).
    """

    def __init__(self, robot: RobotParams):
        self.robot = robot
        self.kin = Kinematics(robot)
        self.D = input_matrix()
        self.W = np.diag(robot.torque_weights)
        q = ca.SX.sym("q", 9)
        dq = ca.SX.sym("dq", 9)
        ddq = ca.SX.sym("ddq", 9)
        self._q, self._dq, self._ddq = q, dq, ddq

        kinetic, potential = self.energies(q, dq, LINKS)
        mass, coriolis, gravity = lagrange_terms(kinetic, potential, q, dq)
        bias = lagrange_bias(kinetic, potential, q, dq, ddq)
        self.mass = ca.Function("mass", [q], [mass])
        self.coriolis = ca.Function("coriolis", [q, dq], [coriolis])
        self.gravity = ca.Function("gravity", [q], [gravity])
        self.bias = ca.Function("bias", [q, dq, ddq], [bias], ["q", "dq", "ddq"], ["B"])
        self.energy = ca.Function("energy", [q, dq], [kinetic, potential], ["q", "dq"], ["T", "V"])

        self._build_double_support(q, dq, ddq, bias)
        self._build_single_support()

    # -- the one hand-written piece of dynamics -----------------------------------
    def energies(self, q, dq, links):
        """Kinetic and potential energy of the given links (Table I data).

        T = sum 1/2 m |v_G|^2 + 1/2 I_G w^2, V = sum m g y_G, with I_G from the
        inertia about the proximal joint (MODEL.md). Velocities are exact time
        derivatives of the CoM positions: v_G = (dG/dq) dq.
        """
        r = self.robot
        kinetic = 0.0
        potential = 0.0
        for name in links:
            link = getattr(r, name.rstrip("12"))
            angle_rate = dq[2 + LINKS.index(name)]
            g_pos = self.kin.com(q, name)
            v = ca.jtimes(g_pos, q, dq)
            kinetic += 0.5 * link.mass * ca.sumsqr(v) + 0.5 * link.inertia_com * angle_rate**2
            potential += link.mass * r.gravity * g_pos[1]
        return kinetic, potential

    # -- double support: eqs. (13)-(16) --------------------------------------------
    def _build_double_support(self, q, dq, ddq, bias):
        l_s = ca.SX.sym("l_s")
        j_rear = ca.jacobian(self.kin.toe(q, 2), q)  # J_R = d phi_R / dq
        j_front = ca.jacobian(self.kin.heel(q, 1), q)  # J_F = d phi_F / dq
        a = ca.horzcat(ca.DM(self.D), j_rear.T, j_front.T)  # eq. (15), 9 x 10
        u_pinv, null = self._ds_min_norm(ca.horzcat(j_rear.T, j_front.T), bias)  # eq. (16)
        # Torque-optimal point of the solution line u* = u_pinv + lambda n, n spanning
        # ker A: argmin_lambda u^T W u with S selecting u, free of n's scale or sign.
        w = ca.DM(self.W)
        null_u = null[0:6]
        u_opt = u_pinv - null * ca.dot(null_u, ca.mtimes(w, u_pinv[0:6])) / ca.dot(null_u, ca.mtimes(w, null_u))
        proj = ca.mtimes(null, null.T) / ca.sumsqr(null)  # I - A^+ A, the projector on ker A
        # Closure functions (eq. 10) for a step of length l_s: rear toe at
        # (l_F - l_s, 0), front heel at the origin.
        l_f = self.robot.foot_geometry.sole_length
        phi_r = self.kin.closure_rear(q, ca.vertcat(l_f - l_s, 0.0))
        phi_f = self.kin.closure_front(q, ca.vertcat(0.0, 0.0))
        self.ds_matrix = ca.Function("ds_matrix", [q], [a])
        self.ds_null = ca.Function("ds_null", [q], [proj])
        self.ds_pinv = ca.Function("ds_pinv", [q, dq, ddq], [u_pinv], ["q", "dq", "ddq"], ["u_star"])
        self.ds_torque_optimal = ca.Function(
            "ds_torque_optimal", [q, dq, ddq], [u_opt], ["q", "dq", "ddq"], ["u_star"]
        )
        self.closure = ca.Function(
            "closure", [q, l_s], [phi_r, phi_f, j_rear, j_front],
            ["q", "l_s"], ["phi_R", "phi_F", "J_R", "J_F"],
        )

    def _ds_min_norm(self, jc, bias):
        """u* = A^T (A A^T)^-1 B of eq. (16) without the symbolic 9 x 9 solve.

        A = (D, J_c) with J_c = (J_R^T, J_F^T). The constant D has full column rank and
        the columns of the constant L below span its left null space, so A x = B splits
        into L^T J_c F = L^T B (3 equations in the 4 contact forces F) and the unique
        torques u = D^+ (B - J_c F). The solution set is thus the line
        x(F_p + lambda m), m spanning ker(L^T J_c), and eq. (16) is its point of minimal
        norm in R^10. Returns (u*, a vector n spanning ker A).
        """
        d = self.D
        # Rows q1, q2 of D are zero, and every torque acts +u on one angle row and -u
        # on another, so the angle rows sum to zero.
        left = np.zeros((9, 3))
        left[0, 0] = left[1, 1] = 1.0
        left[2:, 2] = 1.0
        assert np.allclose(left.T @ d, 0.0) and np.linalg.matrix_rank(d) == 6
        d_pinv = ca.DM(np.linalg.pinv(d))
        g = ca.mtimes(ca.DM(left.T), jc)  # 3 x 4
        rhs = ca.mtimes(ca.DM(left.T), bias)
        f_p = ca.mtimes(g.T, ca.solve(ca.mtimes(g, g.T), rhs))
        # ker g by cofactors: m_j = (-1)^j det(g without column j)
        m = ca.vertcat(*[(-1) ** j * ca.det(g[:, [k for k in range(4) if k != j]]) for j in range(4)])
        x_p = ca.vertcat(ca.mtimes(d_pinv, bias - ca.mtimes(jc, f_p)), f_p)
        null = ca.vertcat(-ca.mtimes(d_pinv, ca.mtimes(jc, m)), m)
        return x_p - null * ca.dot(null, x_p) / ca.sumsqr(null), null

    # -- single support: eqs. (19)-(29) --------------------------------------------
    def ss_embedding_expr(self, qs):
        """Full q from q* with the stance foot (leg 1) flat, its heel at the origin (eq. 39)."""
        hip = self.kin.hip_from_heel(ca.vertcat(0.0, 0.0), qs[1], qs[2], 0.0)
        return ca.vertcat(hip, qs[0], qs[1], qs[2], 0.0, qs[3], qs[4], qs[5])

    def _build_single_support(self):
        r = self.robot
        fg = r.foot_geometry
        qs = ca.SX.sym("qs", 6)
        dqs = ca.SX.sym("dqs", 6)
        ddqs = ca.SX.sym("ddqs", 6)
        q = self.ss_embedding_expr(qs)
        dq = ca.jtimes(q, qs, dqs)
        ddq = ca.jtimes(q, qs, ddqs) + ca.jtimes(dq, qs, dqs)

        # Reduced model: the stance foot is static, so only the other six links move.
        upper = tuple(name for name in LINKS if name != "foot1")
        qf, dqf, ddqf = self._q, self._dq, self._ddq
        kin_u, pot_u = self.energies(qf, dqf, upper)
        energy_upper = ca.Function("energy_upper", [qf, dqf], [kin_u, pot_u])
        kinetic, potential = energy_upper(q, dq)
        bias_s = lagrange_bias(kinetic, potential, qs, dqs, ddqs)
        # Generalised forces of the torques in q*: the virtual work of u on the relative
        # joint angles with q6 fixed gives D* = (rows SS_COORDS of D); it is square
        # and invertible, so u = D*^-1 B* (eq. 26).
        d_star = ca.DM(self.D[list(SS_COORDS), :])
        u = ca.solve(d_star, bias_s)
        # F_O6, the force of the foot on the leg at the ankle (eq. 25): the linear
        # momentum balance of everything above the ankle, i.e. rows q1, q2 of that
        # body's B in flying coordinates.
        bias_upper = ca.Function("bias_upper", [qf, dqf, ddqf], [lagrange_bias(kin_u, pot_u, qf, dqf, ddqf)])
        f_o6 = bias_upper(q, dq, ddq)[0:2]
        # Stance-foot equilibrium (foot static): forces and moment about the heel A,
        # in place of eq. (29) whose u6 sign is opposite to MODEL.md's convention.
        m6g = r.foot.mass * r.gravity
        heel_to_ankle = (fg.heel_back, fg.ankle_height)
        heel_to_com = fg.heel_back + r.foot.com[0]
        l_f = fg.sole_length
        f_ab_x = f_o6[0]  # eq. (20)
        f_b_y = (heel_to_com * m6g + heel_to_ankle[0] * f_o6[1] - heel_to_ankle[1] * f_o6[0] - u[2]) / l_f
        f_a_y = f_o6[1] + m6g - f_b_y  # eq. (21)
        contact = ca.vertcat(f_ab_x, f_a_y, f_b_y)
        self.ss_embedding = ca.Function("ss_embedding", [qs, dqs, ddqs], [q, dq, ddq],
                                        ["qs", "dqs", "ddqs"], ["q", "dq", "ddq"])
        self.ss_reduced = ca.Function(
            "ss_reduced", [qs, dqs, ddqs], [u, f_o6, contact],
            ["qs", "dqs", "ddqs"], ["u", "F_O6", "contact"],
        )

        # The same physics from the flying model: B = D u + J_A^T (F_x, F_Ay) + J_B,y^T F_By.
        j_heel = ca.jacobian(self.kin.heel(qf, 1), qf)
        j_toe_y = ca.jacobian(self.kin.toe(qf, 1)[1], qf)
        a_ss = ca.horzcat(ca.DM(self.D), j_heel.T, j_toe_y.T)  # 9 x 9
        sol = ca.solve(a_ss, self.bias(qf, dqf, ddqf))
        self.ss_flying = ca.Function(
            "ss_flying", [qf, dqf, ddqf], [sol[0:6], sol[6:9]],
            ["q", "dq", "ddq"], ["u", "contact"],
        )


def joint_power_terms(dq, u):
    """|theta_dot_i u_i| of eq. (62) for each joint: relative joint velocity times torque."""
    rel_rate = relative_angle_matrix() @ np.asarray(dq).T
    return np.abs(rel_rate.T * np.asarray(u))


__all__ = [
    "BipedDynamics", "SS_COORDS", "input_matrix", "joint_power_terms", "lagrange_bias", "lagrange_terms",
    "relative_angle_matrix", "relative_joint_angles", "in_frame",
]
