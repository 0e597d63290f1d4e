"""A one-shot ROS client of ``/bipgait/get_gait`` (behind ``bipgait request``)."""
from __future__ import annotations

import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bipgait_interfaces.srv import GetGait

DEFAULT_SERVICE = "/bipgait/get_gait"

SERVICE_QUEUE_DEPTH = 1000
SERVICE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SERVICE_QUEUE_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""QoS of the node's services (``~/get_gait``, ``~/start_stream``, ``~/stop_stream``, the
``~/compute_gait`` action's goal, result and cancel services) and of this client: rclpy's
service default (reliable, volatile) with a queue of 1000 requests instead of 10. DDS
keeps that many unread requests on the node's side (and responses on a client's), so a
burst of requests from many clients (or many from one) is never overwritten before the
executor takes it; with the default 10, the 11th unread request of a burst was lost."""


class NoAnswer(RuntimeError):
    """The service did not appear or did not answer in time."""


def call_once(srv_type, service: str, request, timeout: float = 30.0, args: list[str] | None = None,
              node_name: str = "bipgait_request"):
    """Call ``service`` (of type ``srv_type``) once with ``request`` and return the response.

    ``timeout`` (s) bounds waiting for the service plus its answer. Raises
    :class:`NoAnswer` when it runs out. Initialises and shuts down rclpy itself
    unless it is already initialised.
    """
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init(args=args)
    node = Node(node_name)
    try:
        client = node.create_client(srv_type, service, qos_profile=SERVICE_QOS)
        deadline = time.monotonic() + timeout
        if not client.wait_for_service(timeout_sec=timeout):
            raise NoAnswer(
                f"service {service} did not appear within {timeout:g} s "
                "(is bipgait_node running, with the same ROS_DOMAIN_ID and "
                "ROS_AUTOMATIC_DISCOVERY_RANGE?)")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(
            node, future, timeout_sec=max(0.0, deadline - time.monotonic()))
        if not future.done():
            client.remove_pending_request(future)
            raise NoAnswer(f"service {service} did not answer within {timeout:g} s")
        return future.result()
    finally:
        node.destroy_node()
        if own_context:
            rclpy.try_shutdown()


def request_gait(
    speed: float,
    recompute: bool = False,
    timeout: float = 30.0,
    service: str = DEFAULT_SERVICE,
    args: list[str] | None = None,
):
    """Call the GetGait ``service`` once and return its ``GetGait.Response`` (:func:`call_once`)."""
    return call_once(GetGait, service, GetGait.Request(speed=float(speed), recompute=recompute), timeout, args)


def set_speed(speed: float, timeout: float = 600.0, service: str = "/bipgait/set_speed",
              args: list[str] | None = None):
    """Call the SetSpeed ``service`` once and return its ``SetSpeed.Response`` (:func:`call_once`)."""
    from bipgait_interfaces.srv import SetSpeed

    return call_once(SetSpeed, service, SetSpeed.Request(speed=float(speed)), timeout, args, "bipgait_set_speed")


def format_set_speed(response) -> str:
    """A SetSpeed response as ``field: value`` lines, one line per planned step."""
    lines = [f"accepted: {str(response.accepted).lower()}", f"reason: {response.reason}"]
    if response.accepted:
        lines += [f"speed: {response.speed:.6g}", f"start_step: {response.start_step}",
                  f"start_time: {response.start_time:.6f}",
                  f"start_stamp: {response.start_stamp.sec}.{response.start_stamp.nanosec:09d}"]
    for p in response.planned_steps:
        lines.append(f"planned: step {p.index} {p.kind} {p.from_speed:g} -> {p.to_speed:g} m/s, starts "
                     f"{p.start_time:.3f} s, lasts {p.duration:.3f} s, {'committed' if p.committed else 'being solved'}")
    return "\n".join(lines)


def format_response(response) -> str:
    """The response as ``field: value`` lines, for people (and grep)."""
    lines = [
        f"success: {str(response.success).lower()}",
        f"message: {response.message}",
    ]
    if response.success:
        for name in ("from_cache", "warm_started"):
            lines.append(f"{name}: {str(getattr(response, name)).lower()}")
        lines.append(f"bag_path: {response.bag_path}")
        for name in ("speed", "step_length", "step_time", "t_ds", "t_ss", "ds_share", "j",
                     "j_ds", "j_ss", "j_normalized", "energy_per_step", "mean_power",
                     "energy_per_meter", "peak_normal_force_ratio", "max_violation",
                     "solve_time_s"):
            lines.append(f"{name}: {getattr(response, name):.6g}")
        for joint, torque in zip(response.peak_torque_joints, response.peak_torque):
            lines.append(f"peak_torque.{joint}: {torque:.6g}")
        traj = response.trajectory
        lines.append(f"trajectory: {len(traj.points)} points of {list(traj.joint_names)}")
    return "\n".join(lines)
