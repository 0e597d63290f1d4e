"""A solved periodic step, densely sampled: what every exporter and the ROS layer read.

Paper coordinates (MODEL.md): x forward, y up, absolute angles counter-clockwise from
+x. One step runs from configuration (i) (front heel touches, t = 0) through (m)
(rear toe leaves, t = t_ds) to (f) (t = t_ds + t_ss), which is (i) with the legs
swapped and the world shifted by ``step_length``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bipgait_ros.model.robot import RobotParams

DOUBLE_SUPPORT = 0
SINGLE_SUPPORT = 1

Q_NAMES = tuple(f"q{i}" for i in range(1, 10))
TORQUE_NAMES = ("u4", "u5", "u6", "u7", "u8", "u9")
# Ground reaction forces on each foot at its heel (A) or toe (B) point, world axes.
# DS: F_F on leg 1's heel, F_R on leg 2's toe. SS: leg 1's heel carries
# (tangential, F_A6y), its toe (0, F_B6y); leg 2 is in the air.
FORCE_NAMES = (
    "f1_heel_x", "f1_heel_y", "f1_toe_x", "f1_toe_y",
    "f2_heel_x", "f2_heel_y", "f2_toe_x", "f2_toe_y",
)


@dataclass(frozen=True)
class GaitCycle:
    """One optimal step on a uniform grid including both ends.

    Arrays: ``t`` (N,), ``phase`` (N,) in {DOUBLE_SUPPORT, SINGLE_SUPPORT},
    ``q``/``dq``/``ddq`` (N, 9), ``u`` (N, 6) = (u4..u9), ``forces`` (N, 8) in
    FORCE_NAMES order. ``figures`` holds the gait.json figures, ``verification`` the
    worst violation per constraint family on this grid.
    """

    robot: RobotParams
    speed: float
    step_length: float
    t_ds: float
    t_ss: float
    t: np.ndarray
    phase: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    u: np.ndarray
    forces: np.ndarray
    figures: dict = field(default_factory=dict)
    verification: dict = field(default_factory=dict)

    @property
    def step_time(self) -> float:
        return self.t_ds + self.t_ss
