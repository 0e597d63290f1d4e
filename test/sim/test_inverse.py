"""MuJoCo's inverse dynamics on the served gait gives the gait's torques."""
from __future__ import annotations

from dataclasses import replace

from bipgait_ros.export.ros_convention import ros_period_from_cycle
from bipgait_ros.sim.inverse import inverse_dynamics_agreement
from bipgait_ros.sim.model import build


def test_mj_inverse_reproduces_the_reference_torques(cycle_04):
    period = ros_period_from_cycle(cycle_04)
    agree = inverse_dynamics_agreement(build(cycle_04.robot), period)
    assert agree["samples"] == period.n_samples
    assert agree["max_abs_reference_torque_Nm"] > 100.0
    assert agree["max_abs_torque_error_Nm"] < 1e-6, agree
    assert max(agree["max_root_residual"].values()) < 1e-6, agree


def test_the_check_sees_a_model_that_differs(cycle_04):
    """A heavier link in MuJoCo only must fail the check. With the root at the trunk,
    the joint torques depend on the legs' links (and the contact forces) alone; the
    trunk shows in the root residual (the unactuated x, z, pitch), hence both figures."""
    robot = cycle_04.robot
    period = ros_period_from_cycle(cycle_04)
    trunk = replace(robot, trunk=replace(robot.trunk, mass=robot.trunk.mass + 2.0,
                                         inertia_joint=robot.trunk.inertia_joint + 0.3))
    agree = inverse_dynamics_agreement(build(trunk), period)
    assert agree["max_root_residual"]["z_N"] > 2.0 * 9.81 * 0.9
    thigh = replace(robot, thigh=replace(robot.thigh, mass=robot.thigh.mass + 1.0,
                                         inertia_joint=robot.thigh.inertia_joint + 0.03))
    agree = inverse_dynamics_agreement(build(thigh), period)
    assert agree["max_abs_torque_error_Nm"] > 1.0
    assert agree["max_root_residual"]["z_N"] > 9.81 * 0.9
