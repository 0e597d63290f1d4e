"""Planar kinematics of the 7-link biped in the paper's coordinates (MODEL.md).

q = (q1..q9): q1, q2 hip H; q3 trunk; q4, q5, q6 thigh, shin, foot of leg 1; q7, q8, q9
of leg 2. Every angle is absolute, counter-clockwise from +x; a foot's angle is that of
its sole line, heel A to toe B.

The functions are written once on CasADi's operators, so they accept plain floats,
numpy values, ``SX`` and ``MX`` alike: the same code is evaluated numerically and
differentiated exactly (section 3 of the paper builds everything on these points).
"""
from __future__ import annotations

import casadi as ca

from bipgait_ros.model.robot import RobotParams

LEG_INDICES = {1: (3, 4, 5), 2: (6, 7, 8)}
"""0-based indices of (thigh, shin, foot) angles of each leg in q."""

LINKS = ("trunk", "thigh1", "shin1", "foot1", "thigh2", "shin2", "foot2")
"""Link names in the order of their angles q3..q9."""


def unit(theta):
    """e(theta) = (cos theta, sin theta)."""
    return ca.vertcat(ca.cos(theta), ca.sin(theta))


def in_frame(theta, a, b):
    """Point (a, b) of a link frame at angle theta: a e(theta) + b e(theta + pi/2)."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(a * c - b * s, a * s + b * c)


class Kinematics:
    """Positions of every named point of the biped, from q (and nothing else)."""

    def __init__(self, robot: RobotParams):
        self.robot = robot
        fg = robot.foot_geometry
        # Heel A and toe B relative to the ankle, in the foot frame (x along the sole).
        self.heel_in_foot = (-fg.heel_back, -fg.ankle_height)
        self.toe_in_foot = (fg.toe_forward, -fg.ankle_height)

    # -- joints and contact points ------------------------------------------------
    @staticmethod
    def hip(q):
        return ca.vertcat(q[0], q[1])

    def knee(self, q, leg: int):
        thigh, _, _ = LEG_INDICES[leg]
        return self.hip(q) + self.robot.thigh.length * unit(q[thigh])

    def ankle(self, q, leg: int):
        _, shin, _ = LEG_INDICES[leg]
        return self.knee(q, leg) + self.robot.shin.length * unit(q[shin])

    def heel(self, q, leg: int):
        """Heel point A of a foot (A6 for leg 1, A9 for leg 2)."""
        foot = LEG_INDICES[leg][2]
        return self.ankle(q, leg) + in_frame(q[foot], *self.heel_in_foot)

    def toe(self, q, leg: int):
        """Toe point B of a foot (B6 for leg 1, B9 for leg 2)."""
        foot = LEG_INDICES[leg][2]
        return self.ankle(q, leg) + in_frame(q[foot], *self.toe_in_foot)

    def sole_origin(self, q, leg: int):
        """The point on the sole under the ankle (origin of the ROS sole frame)."""
        foot = LEG_INDICES[leg][2]
        return self.ankle(q, leg) + in_frame(q[foot], 0.0, -self.robot.foot_geometry.ankle_height)

    def com(self, q, link: str):
        """Centre of mass of a link, from its proximal joint and Table I's (a, b)."""
        r = self.robot
        if link == "trunk":
            return self.hip(q) + in_frame(q[2], *r.trunk.com)
        leg = int(link[-1])
        thigh, shin, foot = LEG_INDICES[leg]
        kind = link[:-1]
        if kind == "thigh":
            return self.hip(q) + in_frame(q[thigh], *r.thigh.com)
        if kind == "shin":
            return self.knee(q, leg) + in_frame(q[shin], *r.shin.com)
        if kind == "foot":
            return self.ankle(q, leg) + in_frame(q[foot], *r.foot.com)
        raise KeyError(f"unknown link {link!r}; links are {LINKS}")

    # -- closure (eq. 10) and stance relations (eq. 39) ------------------------------
    def closure_rear(self, q, rear_toe_ground):
        """phi_R(q) = B9 - B9' (eq. 10): rear toe away from its ground point."""
        return self.toe(q, 2) - rear_toe_ground

    def closure_front(self, q, front_heel_ground):
        """phi_F(q) = A6 - A6' (eq. 10): front heel away from its ground point."""
        return self.heel(q, 1) - front_heel_ground

    def hip_from_heel(self, heel_point, thigh, shin, foot):
        """Hip position of a leg pivoting on its heel (eq. 39, heel form)."""
        ankle = heel_point - in_frame(foot, *self.heel_in_foot)
        return self.hip_from_ankle(ankle, thigh, shin)

    def hip_from_toe(self, toe_point, thigh, shin, foot):
        """Hip position of a leg pivoting on its toe."""
        ankle = toe_point - in_frame(foot, *self.toe_in_foot)
        return self.hip_from_ankle(ankle, thigh, shin)

    def hip_from_ankle(self, ankle_point, thigh, shin):
        """Hip from a leg's ankle: H = O - l_shin e(shin) - l_thigh e(thigh) (eq. 39)."""
        r = self.robot
        return ankle_point - r.shin.length * unit(shin) - r.thigh.length * unit(thigh)

    def ankle_from_toe(self, toe_point, foot):
        return toe_point - in_frame(foot, *self.toe_in_foot)

    def ankle_from_heel(self, heel_point, foot):
        return heel_point - in_frame(foot, *self.heel_in_foot)

    def leg_ik(self, hip_point, ankle_point):
        """(thigh, shin) angles placing the ankle given the hip (eq. 38), knee forward.

        The knee lies ahead of the hip-ankle line, so the relative knee angle
        shin - thigh is negative (no counter-flexion, eq. 33). The hip-ankle distance
        must not exceed l_thigh + l_shin; it is clamped just inside so that the
        expression stays differentiable (the optimiser's joint bounds keep the knee
        away from full extension).
        """
        r = self.robot
        l1, l2 = r.thigh.length, r.shin.length
        d = ankle_point - hip_point
        dist2 = ca.fmin(ca.sumsqr(d), (l1 + l2) ** 2 * (1.0 - 1e-9))
        dist = ca.sqrt(dist2)
        direction = ca.atan2(d[1], d[0])
        cos_hip = (l1 * l1 + dist2 - l2 * l2) / (2.0 * l1 * dist)
        cos_knee = (l1 * l1 + l2 * l2 - dist2) / (2.0 * l1 * l2)
        thigh = direction + ca.acos(cos_hip)
        # relative knee angle = -(pi - interior knee angle): no atan2 wrap for the shin
        shin = thigh - (ca.pi - ca.acos(cos_knee))
        return thigh, shin


def relative_joint_angles(q):
    """(hip, knee, ankle) of leg 1 then leg 2, zero at upright stance (MODEL.md).

    hip = q_thigh - q3 + pi, knee = q_shin - q_thigh, ankle = q_foot - q_shin - pi/2.
    """
    out = []
    for leg in (1, 2):
        thigh, shin, foot = LEG_INDICES[leg]
        out += [q[thigh] - q[2] + ca.pi, q[shin] - q[thigh], q[foot] - q[shin] - ca.pi / 2]
    return ca.vertcat(*out)
