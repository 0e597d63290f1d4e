"""The tracking controller a BIP controller stack starts with.

tau = tau_ref + Kp (q_ref - q) + Kd (dq_ref - dq) per joint, plus an optional trunk
correction on the stance hips, saturated at the robot file's torque limits. Joint
quantities in ROS/MuJoCo sign (docs/ROS_CONVENTIONS.md), in ``JOINT_NAMES`` order.

The joint PD runs inside MuJoCo, as a drive's inner loop does: the model's actuators
are affine servos (force = ctrl - Kp q - Kd dq, clamped; :mod:`.model`), the controller
sets their gains once and, each step, ctrl = tau_ref + Kp q_ref + Kd dq_ref (+ trunk
term). The force is the same PD law, but the implicit integrator takes the damping
into account, so high gains and coarse steps stay stable.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from bipgait_ros.sim.model import SimSettingsError

DEFAULT_KP = (3000.0, 3000.0, 1000.0)
"""Default joint stiffness (hip, knee, ankle), N m/rad; see docs/SIMULATION.md."""
DEFAULT_KD = (60.0, 60.0, 10.0)
"""Default joint damping (hip, knee, ankle), N m s/rad."""
DEFAULT_TRUNK = (8000.0, 400.0)
"""Default trunk correction (N m/rad, N m s/rad): joint PD alone leaves the trunk's
absolute pitch to drift (0.26 rad at 0.4 m/s) and falls with every other Kp tried."""


def _per_joint(name: str, value) -> tuple[float, float, float]:
    """A gain given as one number (all joints) or three (hip, knee, ankle)."""
    vals = (value,) * 3 if isinstance(value, (int, float)) else tuple(value)
    if len(vals) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0
                                 for v in vals):
        raise SimSettingsError(f"{name} must be one non-negative number or three (hip, knee, "
                               f"ankle), got {value!r}")
    return tuple(float(v) for v in vals)


@dataclass(frozen=True)
class TrackingGains:
    """Joint PD gains (hip, knee, ankle; the same for both legs) and the trunk correction.

    ``trunk_kp``/``trunk_kd`` (N m/rad, N m s/rad): torque added to the stance hip(s) to
    hold the trunk's pitch on the reference (0 = off); the stance leg is the reference's
    (its contact flags), split equally in double support.
    """

    kp: tuple[float, float, float] = DEFAULT_KP
    kd: tuple[float, float, float] = DEFAULT_KD
    trunk_kp: float = DEFAULT_TRUNK[0]
    trunk_kd: float = DEFAULT_TRUNK[1]

    def __post_init__(self):
        object.__setattr__(self, "kp", _per_joint("kp", self.kp))
        object.__setattr__(self, "kd", _per_joint("kd", self.kd))
        for name in ("trunk_kp", "trunk_kd"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise SimSettingsError(f"{name} must be a non-negative number, got {v!r}")

    def scaled(self, kp_scale) -> "TrackingGains":
        """Kp times ``kp_scale`` (one number, or three: hip, knee, ankle) and Kd times its
        square root, so that each joint keeps its damping ratio Kd / (2 sqrt(Kp I)) for
        whatever inertia I it moves; the trunk correction is left as it is. The rule of
        every gain sweep in docs/SIMULATION.md and of ``bipgait simulate --gain-scale``."""
        s = _per_joint("kp_scale", kp_scale)
        return replace(self, kp=tuple(k * x for k, x in zip(self.kp, s)),
                       kd=tuple(k * math.sqrt(x) for k, x in zip(self.kd, s)))

    def as_dict(self) -> dict:
        return asdict(self)


class TrackingController:
    """Feedforward + joint PD (+ trunk correction), saturated. One call per time step.

    Sets the servo gains of ``biped``'s actuators (the model is the controller's from
    then on: one controller per model).
    """

    def __init__(self, gains: TrackingGains, biped):
        self.gains = gains
        self.kp = np.array(gains.kp * 2)
        self.kd = np.array(gains.kd * 2)
        self.limits = biped.torque_limits()
        m = biped.model
        m.actuator_biasprm[:, :3] = np.column_stack([np.zeros(6), -self.kp, -self.kd])

    def command(self, qpos, qvel, ref_qpos, ref_qvel, ref_ctrl, ref_contact):
        """(commanded torque before saturation (6,), the actuators' ctrl (6,)).

        ``qpos``/``qvel`` (9,) the robot's state; ``ref_*`` the reference's MuJoCo
        vectors at the same instant; ``ref_contact`` (2,) its (left, right) contacts.
        MuJoCo applies the commanded torque clamped to the limits.
        """
        extra = self.trunk_torques(qpos, qvel, ref_qpos, ref_qvel, ref_contact)
        ctrl = ref_ctrl + self.kp * ref_qpos[3:] + self.kd * ref_qvel[3:] + extra
        return ctrl - self.kp * qpos[3:] - self.kd * qvel[3:], ctrl

    def trunk_torques(self, qpos, qvel, ref_qpos, ref_qvel, ref_contact) -> np.ndarray:
        """(6,) the trunk correction's hip torques (zero when off)."""
        tau = np.zeros(6)
        g = self.gains
        if g.trunk_kp or g.trunk_kd:
            stance = np.asarray(ref_contact, dtype=float)
            if stance.sum() > 0:
                # A hip torque acts +tau on the thigh and -tau on the trunk (about +y).
                m = g.trunk_kp * (ref_qpos[2] - qpos[2]) + g.trunk_kd * (ref_qvel[2] - qvel[2])
                share = stance / stance.sum()
                tau[0] -= share[0] * m   # l_hip_pitch
                tau[3] -= share[1] * m   # r_hip_pitch
        return tau
