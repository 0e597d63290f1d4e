"""What the node serves, without ROS: request checks, settings and the gait answer.

The ROS layer (:mod:`bipgait_ros.ros`) only turns messages into these calls and their
results back into messages. Nothing here imports rclpy.
"""
from bipgait_ros.service.answer import GaitAnswer, answer_gait_request, solve_gait
from bipgait_ros.service.requests import InvalidRequest, check_speed
from bipgait_ros.service.settings import InvalidSettings, ServiceSettings

__all__ = [
    "GaitAnswer",
    "InvalidRequest",
    "InvalidSettings",
    "ServiceSettings",
    "answer_gait_request",
    "check_speed",
    "solve_gait",
]
