"""Library answers -> ROS messages. The only place that knows both."""
from __future__ import annotations

import math

from trajectory_msgs.msg import JointTrajectory

from bipgait_ros.export.ros_convention import fill_message, joint_trajectory_msg
from bipgait_ros.service.answer import GaitAnswer


def trajectory_message(trajectory) -> JointTrajectory:
    """A JointTrajectory with one point per sample of ``trajectory`` (a RosPeriod; the
    node passes ``GaitAnswer.trajectory``), in export.ros_convention's layout."""
    return fill_message(JointTrajectory(), joint_trajectory_msg(trajectory))


def fill_get_gait_response(answer: GaitAnswer, response, trajectory=None):
    """Copy ``answer`` into a ``GetGait.Response`` (or ``ComputeGait.Result``).

    ``trajectory``: a prebuilt JointTrajectory of ``answer.trajectory`` (the node caches
    them); built here when None and the answer has one.
    """
    response.success = bool(answer.success)
    response.message = answer.message
    response.from_cache = bool(answer.from_cache)
    response.warm_started = bool(answer.warm_started)
    response.bag_path = answer.bag_path
    response.speed = float(answer.speed) if answer.speed is not None else math.nan
    for name, value in answer.figures.items():
        if name != "speed" and hasattr(response, name):
            setattr(response, name, float(value))
    response.peak_torque_joints = list(answer.peak_torque)
    response.peak_torque = [float(v) for v in answer.peak_torque.values()]
    if answer.success and answer.trajectory is not None:
        response.trajectory = (trajectory if trajectory is not None
                               else trajectory_message(answer.trajectory))
    return response
