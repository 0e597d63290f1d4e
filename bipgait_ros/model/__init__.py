"""The planar 7-link biped: constant data (:class:`RobotParams`) and its physics."""
from bipgait_ros.model.robot import RobotParams, load_robot

__all__ = ["RobotParams", "load_robot"]
