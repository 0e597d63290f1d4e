"""A cold-start initial guess built from the requested speed alone.

A kinematically consistent walk, not an optimal one: the hip moves at the requested
speed at a constant height the legs can reach at every switch, the trunk is upright,
the front foot rolls flat about its heel and the rear foot rises on its toe during
double support, and in single support the swing ankle follows a smooth lifted path
from toe-off to heel touch while both legs are placed by inverse kinematics. Every
phase's knot values are sampled from it; x_B is read off it at (i) and (m).

Free choices (``GuessShape``) expose the guess's effect on which local optimum the
solver finds: step length, double-support share, swing lift and foot angles.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from bipgait_ros.gait.nlp import GaitNLP


@dataclass(frozen=True)
class GuessShape:
    step_length: float | None = None   # default: grows gently with speed
    ds_share: float = 0.12
    swing_lift: float = 0.05           # m, ankle lift at mid-swing
    heel_touch_angle: float = 0.25     # q6i, toe up at heel touch
    toe_off_angle: float = -0.35       # q9m, heel up at toe-off
    leg_reach: float = 0.79            # hip-ankle distance at the switches (max 0.82)

    def resolved_step_length(self, speed: float) -> float:
        if self.step_length is not None:
            return float(self.step_length)
        return float(np.clip(0.45 + 0.08 * speed, 0.3, 0.8))


def _num(x) -> np.ndarray:
    return np.array(ca.DM(x), dtype=float).ravel()


def smoothstep(s):
    """0 at s = 0, 1 at s = 1, flat at both."""
    return 3.0 * s**2 - 2.0 * s**3


def initial_guess(nlp: GaitNLP, speed: float, shape: GuessShape = GuessShape()) -> np.ndarray:
    """The decision vector w of a plausible walk at ``speed``."""
    kin = nlp.dyn.kin
    r = nlp.robot
    l_f = r.foot_geometry.sole_length
    l_s = shape.resolved_step_length(speed)
    step_time = l_s / speed
    t_ds = shape.ds_share * step_time
    t_ss = step_time - t_ds
    q6i, q9m = shape.heel_touch_angle, shape.toe_off_angle
    front_heel = np.zeros(2)
    rear_toe = np.array([l_f - l_s, 0.0])
    stance_ankle = _num(kin.ankle_from_heel(front_heel, 0.0))
    front_ankle_i = _num(kin.ankle_from_heel(front_heel, q6i))
    rear_ankle_i = _num(kin.ankle_from_toe(rear_toe, 0.0))
    rear_ankle_m = _num(kin.ankle_from_toe(rear_toe, q9m))
    swing_ankle_f = _num(kin.ankle_from_heel(np.array([l_s, 0.0]), q6i))

    # Hip path: x at constant speed, centred between the feet at (i); a constant height
    # that keeps every loaded leg within reach at (i) and (m).
    x_i = 0.5 * (front_ankle_i[0] + rear_ankle_i[0])
    x_m = x_i + speed * t_ds
    reach = shape.leg_reach
    height = min(
        a[1] + np.sqrt(max(reach**2 - (x - a[0]) ** 2, 0.05))
        for x, a in ((x_i, front_ankle_i), (x_i, rear_ankle_i), (x_m, stance_ankle), (x_m, rear_ankle_m))
    )

    def hip(t):
        return np.array([x_i + speed * t, height])

    def legs(hip_point, ankle_point):
        return tuple(float(a) for a in kin.leg_ik(hip_point, ankle_point))

    def ds_coords(tau):
        s = smoothstep(tau)
        q6 = q6i * (1.0 - s)
        q9 = q9m * s
        q4, q5 = legs(hip(tau * t_ds), _num(kin.ankle_from_heel(front_heel, q6)))
        return np.array([np.pi / 2, q4, q5, q6, q9])

    def ss_coords(tau):
        s = smoothstep(tau)
        h = hip(t_ds + tau * t_ss)
        q4, q5 = legs(h, stance_ankle)
        swing_ankle = rear_ankle_m + (swing_ankle_f - rear_ankle_m) * s
        swing_ankle[1] += shape.swing_lift * np.sin(np.pi * tau)
        q7, q8 = legs(h, swing_ankle)
        q9 = q9m + (q6i - q9m) * s
        return np.array([np.pi / 2, q4, q5, q7, q8, q9])

    w = np.zeros(nlp.n_w)
    w[0], w[1] = t_ds, t_ss
    at_i, at_m = ds_coords(0.0), ds_coords(1.0)
    x_b = [at_i[0], at_i[1], at_i[2], q6i, at_m[0], at_m[1], at_m[2], q9m,
           speed, 0.0, 0.0, speed, 0.0, 0.0]
    w[nlp.slices["x_b"]] = x_b
    ds_knots = [ds_coords(t) for t in nlp.spline_ds.knots[1:-1]]
    if nlp.options.closure == "penalty":  # all of q is splined: place it exactly
        ds_knots = [_num(nlp.phases.ds_configuration(c, l_s)) for c in ds_knots]
    ss_knots = [ss_coords(t) for t in nlp.spline_ss.knots[1:-1]]
    w[nlp.slices["ds_knots"]] = np.concatenate(ds_knots)
    w[nlp.slices["ss_knots"]] = np.concatenate(ss_knots)
    return nlp.within_bounds(w)
