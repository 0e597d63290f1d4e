"""A synthetic, hand-made GaitCycle on a 1 kHz grid, with known values to look for.

Not a physical gait: smooth sinusoids with analytic derivatives, constant knee
flexions (leg 1: -0.5 rad, leg 2: -0.2 rad), leg 1's foot flat, leg 2's foot tilted by
0.3 rad, and contact forces set by hand:

* leg 1 heel: (0, 600) N through the whole step,
* leg 1 toe: (0, 300) N in single support only,
* leg 2 toe: (20, 400) N in double support only (leg 2 is in the air in SS),
* leg 2 heel: 0.
"""
from __future__ import annotations

import math

import numpy as np

from bipgait_ros.gait.cycle import DOUBLE_SUPPORT, SINGLE_SUPPORT, GaitCycle
from bipgait_ros.model.robot import load_robot

T_DS = 0.06
T_SS = 0.44
STEP_TIME = T_DS + T_SS
STEP_LENGTH = 0.5
DT = 1e-3
N = int(round(STEP_TIME / DT)) + 1          # 501 samples including both ends
KNEE1 = -0.5                                 # paper q5 - q4
KNEE2 = -0.2                                 # paper q8 - q7
FOOT2 = 0.3                                  # paper q9 (rear foot pivoting on its toe)
F1_HEEL = (0.0, 600.0)
F1_TOE_SS = (0.0, 300.0)
F2_TOE_DS = (20.0, 400.0)
U0 = np.array([11.0, 12.0, 13.0, 21.0, 22.0, 23.0])   # u4..u9 mean values


def _sin_terms(t, amp, w, phase=0.0):
    """(value, first derivative, second derivative) of amp sin(w t + phase)."""
    return (amp * np.sin(w * t + phase), amp * w * np.cos(w * t + phase),
            -amp * w * w * np.sin(w * t + phase))


def make_cycle() -> GaitCycle:
    robot = load_robot()
    t = np.arange(N) * DT
    w = 2.0 * math.pi / STEP_TIME
    v = STEP_LENGTH / STEP_TIME
    q = np.zeros((N, 9))
    dq = np.zeros((N, 9))
    ddq = np.zeros((N, 9))

    def put(col, const, slope, terms):
        q[:, col] = const + slope * t + terms[0]
        dq[:, col] = slope + terms[1]
        ddq[:, col] = terms[2]

    put(0, -0.2, v, _sin_terms(t, 0.01, w))                       # q1 hip x
    put(1, 0.85, 0.0, _sin_terms(t, 0.02, w, math.pi / 2))        # q2 hip y
    put(2, math.pi / 2 - 0.05, 0.0, _sin_terms(t, 0.02, w))       # q3 trunk, leaning forward
    put(3, -math.pi / 2, 0.0, _sin_terms(t, 0.2, w, math.pi / 2))  # q4 thigh 1
    put(4, -math.pi / 2 + KNEE1, 0.0, _sin_terms(t, 0.2, w, math.pi / 2))  # q5 = q4 - 0.5
    put(5, 0.0, 0.0, (0 * t, 0 * t, 0 * t))                       # q6 flat foot
    put(6, -math.pi / 2, 0.0, _sin_terms(t, -0.2, w, math.pi / 2))  # q7 thigh 2
    put(7, -math.pi / 2 + KNEE2, 0.0, _sin_terms(t, -0.2, w, math.pi / 2))  # q8 = q7 - 0.2
    put(8, FOOT2, 0.0, (0 * t, 0 * t, 0 * t))                     # q9 tilted foot

    phase = np.where(t < T_DS - 1e-12, DOUBLE_SUPPORT, SINGLE_SUPPORT)
    u = U0[None, :] * (1.0 + 0.1 * np.sin(w * t))[:, None]
    forces = np.zeros((N, 8))
    ds = phase == DOUBLE_SUPPORT
    forces[:, 0:2] = F1_HEEL
    forces[~ds, 2:4] = F1_TOE_SS
    forces[ds, 6:8] = F2_TOE_DS
    return GaitCycle(
        robot=robot, speed=STEP_LENGTH / STEP_TIME, step_length=STEP_LENGTH,
        t_ds=T_DS, t_ss=T_SS, t=t, phase=phase, q=q, dq=dq, ddq=ddq, u=u, forces=forces,
    )
