"""What the node serves, without ROS: request checks, settings, cache, solver workers and
the gait answer (:class:`GaitService`).

The ROS layer (:mod:`bipgait_ros.ros`) only turns messages into these calls and their
results back into messages. Nothing here imports rclpy.
"""
from bipgait_ros.service.answer import GaitAnswer, refusal
from bipgait_ros.service.requests import InvalidRequest, check_speed
from bipgait_ros.service.settings import InvalidSettings, ServiceSettings

__all__ = [
    "GaitAnswer",
    "GaitService",
    "InvalidRequest",
    "InvalidSettings",
    "ServiceSettings",
    "check_speed",
    "refusal",
]


def __getattr__(name):  # GaitService pulls numpy/casadi in: import it on first use
    if name == "GaitService":
        from bipgait_ros.service.gait_service import GaitService

        return GaitService
    raise AttributeError(name)
