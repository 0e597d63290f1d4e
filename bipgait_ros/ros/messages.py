"""Library answers -> ROS messages. The only place that knows both."""
from __future__ import annotations

import math

from bipgait_ros.service.answer import GaitAnswer


def fill_get_gait_response(answer: GaitAnswer, response):
    """Copy ``answer`` into a ``GetGait.Response`` (or ``ComputeGait.Result``)."""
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
    # answer.cycle -> response.trajectory comes with the optimiser (ROS.md: the whole
    # period, positions/velocities/accelerations/effort from the splines).
    return response
