"""The ``bipgait`` node: serves optimal gaits at ``~/get_gait``.

Like the rclpy examples' minimal nodes, the class only wires ROS to library calls
(:mod:`bipgait_ros.service`); the checks and the maths live there.

Run: ``bipgait_node [--ros-args --params-file config/bipgait_node.yaml]``.
"""
from __future__ import annotations

import sys

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from bipgait_interfaces.srv import GetGait
from bipgait_ros.ros.messages import fill_get_gait_response
from bipgait_ros.service import InvalidSettings, ServiceSettings, answer_gait_request
from bipgait_ros.service.settings import load_robot_for

NODE_NAME = "bipgait"

PARAMETER_HELP = {
    "min_speed": "slowest speed served, m/s",
    "max_speed": "fastest speed served, m/s",
    "robot_file": 'robot YAML file; "" = the packaged config/bip.yaml',
    "cache_dir": 'solved gaits; "" = $XDG_CACHE_HOME/bipgait_ros',
    "bag_dir": 'rosbag2 recordings; "" = <cache_dir>/bags',
    "stream_rate_hz": "rate of the streamed references, Hz",
    "knots_ds": "spline knots of the double-support phase",
    "knots_ss": "spline knots of the single-support phase",
}


class GaitNode(Node):
    """Declares the parameters and offers ``~/get_gait``."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        defaults = ServiceSettings()
        for name in ServiceSettings.names():
            self.declare_parameter(
                name, getattr(defaults, name),
                ParameterDescriptor(description=PARAMETER_HELP.get(name, "")))
        self.settings = self._read_settings().check()
        robot = load_robot_for(self.settings)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_gait_srv = self.create_service(GetGait, "~/get_gait", self._on_get_gait)
        service = self.resolve_service_name(self.get_gait_srv.srv_name)
        self.get_logger().info(
            f"robot {robot.name} from {self.settings.resolved_robot_file()}; serving "
            f"{service} for speeds {self.settings.min_speed} to {self.settings.max_speed} m/s")

    def _read_settings(self, overrides=()) -> ServiceSettings:
        values = {n: self.get_parameter(n).value for n in ServiceSettings.names()}
        values.update({p.name: p.value for p in overrides if p.name in values})
        return ServiceSettings(**values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        try:
            self.settings = self._read_settings(params).check()
        except InvalidSettings as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_get_gait(self, request, response):
        try:
            answer = answer_gait_request(request.speed, request.recompute, self.settings)
        except Exception as exc:  # keep serving whatever a solve does
            self.get_logger().error(f"get_gait at speed {request.speed}: {exc!r}")
            response.success = False
            response.message = f"internal error while computing the gait: {exc}"
            return response
        self.get_logger().info(
            f"get_gait speed={request.speed} -> success={answer.success}: {answer.message}")
        return fill_get_gait_response(answer, response)


def main(args=None) -> int:
    """Console script ``bipgait_node``. Exits 0 on SIGINT/SIGTERM, 2 on bad settings."""
    rclpy.init(args=args)  # keeps rclpy's own SIGINT/SIGTERM handlers
    node = None
    executor = SingleThreadedExecutor()
    try:
        try:
            node = GaitNode()
        except (ParameterException, ValueError, OSError) as exc:  # bad settings/robot file
            rclpy.logging.get_logger(NODE_NAME).fatal(f"cannot start: {exc}")
            return 2
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
