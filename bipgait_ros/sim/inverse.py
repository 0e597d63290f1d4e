"""A second physics engine checks ours: MuJoCo's inverse dynamics on a served gait.

At each sample of the period, ``mj_inverse`` gives the generalised forces that produce
the reference's (qpos, qvel, qacc) on the generated model; subtracting those of the
reference's own contact wrenches (applied at the soles) leaves the joint torques, which
must be the reference's torques, and a root residual (the unactuated x, z, pitch),
which must vanish. Contacts and joint limits are disabled for this: the contact forces
are the reference's, not MuJoCo's.
"""
from __future__ import annotations

import numpy as np

from bipgait_ros.export.ros_convention import JOINT_NAMES, RosPeriod
from bipgait_ros.sim.model import BipedModel
from bipgait_ros.sim.reference import apply_sole_wrenches, mujoco_trajectory


def inverse_torques(biped: BipedModel, period: RosPeriod) -> tuple[np.ndarray, np.ndarray]:
    """(M, 6) joint torques (ROS sign) and (M, 3) root residuals (N, N, N m) that
    MuJoCo's inverse dynamics needs for ``period`` with its contact wrenches."""
    import mujoco

    m = biped.model
    data = mujoco.MjData(m)
    saved = m.opt.disableflags
    m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    try:
        traj = mujoco_trajectory(period)
        soles = [biped.site("l_sole"), biped.site("r_sole")]
        n = traj.t.shape[0]
        torques, residual = np.zeros((n, 6)), np.zeros((n, 3))
        qfrc = np.zeros(m.nv)
        for i in range(n):
            data.qpos[:], data.qvel[:], data.qacc[:] = traj.qpos[i], traj.qvel[i], traj.qacc[i]
            mujoco.mj_inverse(m, data)
            qfrc[:] = 0.0
            apply_sole_wrenches(mujoco, m, data, soles, traj.wrench[i], qfrc)
            net = data.qfrc_inverse - qfrc
            residual[i], torques[i] = net[:3], net[3:]
    finally:
        m.opt.disableflags = saved
    return torques, residual


def inverse_dynamics_agreement(biped: BipedModel, period: RosPeriod) -> dict:
    """How well MuJoCo's inverse dynamics reproduces the reference's torques.

    ``max_abs_torque_error_Nm`` over the period (all joints) and per joint, the worst
    root residual (forces N, pitch moment N m) and, for scale, the largest reference
    torque.
    """
    torques, residual = inverse_torques(biped, period)
    err = np.abs(torques - np.asarray(period.effort))
    return {
        "samples": int(err.shape[0]),
        "max_abs_torque_error_Nm": float(err.max()),
        "per_joint_max_abs_error_Nm": dict(zip(JOINT_NAMES, map(float, err.max(axis=0)))),
        "max_root_residual": {"x_N": float(np.abs(residual[:, 0]).max()),
                              "z_N": float(np.abs(residual[:, 1]).max()),
                              "pitch_Nm": float(np.abs(residual[:, 2]).max())},
        "max_abs_reference_torque_Nm": float(np.abs(period.effort).max()),
    }
