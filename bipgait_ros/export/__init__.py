"""Exports of a solved gait, without rclpy: ROS conventions and rosbag2 recordings.

* :mod:`bipgait_ros.export.ros_convention`: the one paper -> ROS conversion
  (REP-103 axes, joint names, frames, message contents as plain dicts).
* :mod:`bipgait_ros.export.bag`: rosbag2 (MCAP) bag writer and reader.

The bag names are imported lazily, so that using the conversion alone does not import
the MCAP libraries.
"""
from bipgait_ros.export.ros_convention import (
    JOINT_NAMES,
    RosPeriod,
    joint_state_msg,
    joint_trajectory_msg,
    odometry_msg,
    resample,
    ros_period_from_cycle,
    sample,
    stream_times,
    wrench_msg,
)

_BAG_NAMES = ("write_gait_bag", "read_bag", "validate_bag_name", "BagMessage",
              "message_definition")

__all__ = [
    "JOINT_NAMES", "RosPeriod", "ros_period_from_cycle", "sample", "resample",
    "stream_times", "joint_state_msg", "wrench_msg", "odometry_msg",
    "joint_trajectory_msg", *_BAG_NAMES,
]


def __getattr__(name):
    if name in _BAG_NAMES:
        from bipgait_ros.export import bag

        return getattr(bag, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
