"""The ``bipgait`` node: serves optimal gaits, streams and records them.

Interfaces (ROS.md): ``~/get_gait`` (GetGait), ``~/compute_gait`` (ComputeGait action,
feedback twice a second, cancellation), ``~/start_stream`` / ``~/stop_stream``
(std_srvs/Trigger), the streamed ``~/joint_states``, ``~/l_foot_wrench``,
``~/r_foot_wrench``, ``~/base_odom`` and the latched ``~/trajectory``; walking
(``ros/walking.py``): ``~/cmd_vel``, ``~/set_speed``, ``~/walk_state``.

Like the rclpy examples' minimal nodes, the class only wires ROS to
:class:`bipgait_ros.service.gait_service.GaitService`, which holds the checks, the cache,
the solver processes and the recordings. Callbacks run on a MultiThreadedExecutor in
one reentrant group and never wait for a solve: ``~/get_gait`` and ``~/compute_gait``
are coroutines that await the service's answer (``GaitService.request`` returns a
future; rclpy resumes the coroutine when the node wakes the executor on completion),
so executor threads stay free for cached answers, cancels and parameters however many
solves are queued. The services (and the action's) take requests through
:data:`~bipgait_ros.ros.client.SERVICE_QOS` (a 1000-deep queue, as the client).

Run: ``bipgait_node [--ros-args --params-file config/bipgait_node.yaml]``.
"""
from __future__ import annotations

import dataclasses
import logging
import sys
import threading
import time

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future as RosFuture
from std_srvs.srv import Trigger

from bipgait_interfaces.action import ComputeGait
from bipgait_interfaces.srv import GetGait
from bipgait_ros.ros.messages import fill_get_gait_response, trajectory_message
from bipgait_ros.ros.client import SERVICE_QOS
from bipgait_ros.ros.streamer import OFFER_WALKING, GaitStreamer, StreamGait
from bipgait_ros.ros.walking import WalkInterface
from bipgait_ros.gait.pipeline import GaitResult
from bipgait_ros.service import InvalidSettings, ServiceSettings
from bipgait_ros.service.gait_service import GaitService

NODE_NAME = "bipgait"
EXECUTOR_THREADS = 8
"""Executor threads. No callback waits for a solve (they await it, see GaitNode._until),
so these only serialise answers concurrently."""
SWITCH_INTERVAL_S = 0.001
"""Python's thread switch interval in the node (default 5 ms): a tick of the stream thread
needs the interpreter several times; with the walk bag written meanwhile, 5 ms each
made the stream's p99 lateness 16 ms, 7 ms with 1 ms (bench_walk_stream_timing.py)."""
FEEDBACK_PERIOD_S = 0.5

PARAMETER_HELP = {
    "min_speed": "slowest speed served, m/s",
    "max_speed": "fastest speed served, m/s",
    "robot_file": 'robot YAML file; "" = the packaged config/bip.yaml',
    "cache_dir": 'solved gaits; "" = $XDG_CACHE_HOME/bipgait_ros',
    "bag_dir": 'rosbag2 recordings; "" = <cache_dir>/bags',
    "stream_rate_hz": "rate of the streamed references and of the recorded bags, Hz",
    "trajectory_rate_hz": "points per second of the served JointTrajectory (response, "
                          "latched ~/trajectory, bags), 0 < rate <= 1000 Hz",
    "knots_ds": "spline knots of the double-support phase",
    "knots_ss": "spline knots of the single-support phase",
    "max_iter": "IPOPT iteration limit",
    "formulation": '"quality" (the gait-quality constraints below) or "paper" (section 4 of the paper)',
    "swing_clearance": '"profile" (heel and toe above clearance_height) or "obstacle" (eq. 35)',
    "clearance_height": "swing heel and toe clearance outside the lift-off/touch-down windows, m",
    "clearance_window": "share of single support at lift-off and at touch-down where the clearance ramps",
    "clearance_backoff": "m added to the clearance in the NLP",
    "contact_backoff": "N spared in unilaterality, friction and the normal-force bound",
    "min_double_support": "shortest double support, s",
    "max_normal_force": "peak total normal ground force, in weights (0 = no bound)",
    "solver_workers": "solver processes (each solves one speed at a time)",
    "prewarm_speeds": "speeds solved in the background at start-up, m/s",
    "walk_worker_at_start": "start the walk's worker process with the node (false: with the first "
                            "speed command, which then waits seconds for it)",
    "walk_prewarm_speeds": "speeds whose transitions to the 0.1 m/s neighbours are solved "
                           "(or read from <cache_dir>/steps) at start-up, m/s",
    "walk_max_speed_change": "largest speed change one transition step is asked to make; "
                             "larger changes are chained, m/s",
    "walk_solve_timeout_s": "a speed command whose steps are not solved by then is dropped "
                            "(the walk keeps its gait), s",
    "stream_on_success": "start streaming a gait as soon as a request served it",
    "bag_periods": "gait periods recorded in each bag",
    "max_queued_solves": "new speeds solved or waiting for a solver at once; more are "
                         "refused (busy) until one finishes; cached gaits are always served",
}


class GaitNode(Node):
    """Declares the parameters and wires the interfaces to a GaitService."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        defaults = ServiceSettings()
        for name in ServiceSettings.names():
            descriptor = ParameterDescriptor(description=PARAMETER_HELP.get(name, ""),
                                             read_only=name in ServiceSettings.READ_ONLY)
            if name in ("prewarm_speeds", "walk_prewarm_speeds"):  # an empty list has no type
                descriptor.type = ParameterType.PARAMETER_DOUBLE_ARRAY
                self.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, descriptor)
            else:
                self.declare_parameter(name, getattr(defaults, name), descriptor)
        self.settings = self._read_settings().check()
        self.service = GaitService(self.settings, log=self._log)
        self.robot = self.service.robot
        self.add_on_set_parameters_callback(self._on_set_parameters)
        group = ReentrantCallbackGroup()
        self._trajectories: dict[int, object] = {}
        self._traj_lock = threading.Lock()
        self.streamer = GaitStreamer(self, self.settings.stream_rate_hz)
        self.streamer.describe(self.robot)
        self.get_gait_srv = self.create_service(GetGait, "~/get_gait", self._on_get_gait,
                                                qos_profile=SERVICE_QOS, callback_group=group)
        self.start_stream_srv = self.create_service(Trigger, "~/start_stream",
                                                    self._on_start_stream, qos_profile=SERVICE_QOS,
                                                    callback_group=group)
        self.stop_stream_srv = self.create_service(Trigger, "~/stop_stream",
                                                   self._on_stop_stream, qos_profile=SERVICE_QOS,
                                                   callback_group=group)
        self.action_server = ActionServer(
            self, ComputeGait, "~/compute_gait", execute_callback=self._execute_compute_gait,
            goal_callback=lambda goal: GoalResponse.ACCEPT,
            cancel_callback=lambda goal_handle: CancelResponse.ACCEPT,
            goal_service_qos_profile=SERVICE_QOS, result_service_qos_profile=SERVICE_QOS,
            cancel_service_qos_profile=SERVICE_QOS, callback_group=group)
        self.walking = WalkInterface(self, group)
        self.service.start_prewarm()
        service = self.resolve_service_name(self.get_gait_srv.srv_name)
        self.get_logger().info(
            f"robot {self.robot.name} from {self.settings.resolved_robot_file()}; cache "
            f"{self.service.cache_dir} ({len(self.service.cached_speeds())} gaits), bags "
            f"{self.service.bag_dir}; serving {service} for speeds {self.settings.min_speed} "
            f"to {self.settings.max_speed} m/s")

    # ----------------------------------------------------------------- parameters
    def _read_settings(self, overrides=()) -> ServiceSettings:
        values = {}
        for n in ServiceSettings.names():
            try:
                values[n] = self.get_parameter(n).value
            except ParameterUninitializedException:
                values[n] = getattr(ServiceSettings(), n)
        values.update({p.name: p.value for p in overrides if p.name in values})
        for name in ("prewarm_speeds", "walk_prewarm_speeds"):
            values[name] = tuple(float(v) for v in values[name] or ())
        return ServiceSettings(**values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        try:
            settings = self._read_settings(params).check()
            if hasattr(self, "service"):
                self.service.update_settings(settings)
        except (InvalidSettings, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if hasattr(self, "streamer") and settings.stream_rate_hz != self.settings.stream_rate_hz:
            self.streamer.set_rate(settings.stream_rate_hz)
        self.settings = settings
        return SetParametersResult(successful=True)

    def _log(self, level: int, message: str) -> None:
        # one call site per severity: rclpy refuses a call site whose severity changes
        logger = self.get_logger()
        if level >= logging.ERROR:
            logger.error(message)
        elif level >= logging.WARNING:
            logger.warning(message)
        elif level >= logging.INFO:
            logger.info(message)
        else:
            logger.debug(message)

    # ----------------------------------------------------------------- answers
    def _trajectory_of(self, answer):
        """The answer's JointTrajectory (``answer.trajectory``: the period at
        ``trajectory_rate_hz``), built once per gait and rate."""
        mm = answer.key.mm_per_s
        with self._traj_lock:
            cached = self._trajectories.get(mm)
            if cached is not None and cached[0] is answer.trajectory:
                return cached[1]
        msg = trajectory_message(answer.trajectory)
        with self._traj_lock:
            self._trajectories[mm] = (answer.trajectory, msg)
        return msg

    def _served(self, answer):
        """Fill-in shared by the service and the action: (the answer, its trajectory), and
        the stream (never replacing a walk: the answer says so)."""
        if not answer.success:
            return answer, None
        traj = self._trajectory_of(answer)
        settings = self.settings
        entry = self.service.entry(answer.speed)
        result = GaitResult(entry.solution, entry.cycle) if entry is not None else None
        gait = StreamGait((answer.key, settings.trajectory_rate_hz), answer.period, traj, result)
        if self.streamer.offer(gait, stream=settings.stream_on_success) == OFFER_WALKING:
            answer = dataclasses.replace(answer, message=answer.message + (
                "; not streamed: a walk is streaming (its speed changes through ~/set_speed or "
                "~/cmd_vel, by transition steps)"))
        return answer, traj

    def _until(self, future, timeout_s: float | None = None) -> RosFuture:
        """An rclpy future done when the concurrent ``future`` is (or ``timeout_s`` has
        passed): awaiting it hands the executor thread back until then. The executor
        is woken on completion, so the awaiting callback resumes at once."""
        ros_future = RosFuture()
        lock = threading.Lock()

        def complete(_=None):
            with lock:
                if ros_future.done():
                    return
                ros_future.set_result(None)
            executor = self.executor
            if executor is not None:
                executor.wake()

        future.add_done_callback(complete)
        if timeout_s is not None and not future.done():
            timer = threading.Timer(timeout_s, complete)
            timer.daemon = True
            timer.start()
        return ros_future

    async def _on_get_gait(self, request, response):
        try:
            req = self.service.request(request.speed, request.recompute)
            if not req.future.done():
                await self._until(req.future)
            answer = req.future.result()
            answer, traj = self._served(answer)
        except Exception as exc:  # keep serving whatever a request does
            self.get_logger().error(f"get_gait at speed {request.speed}: {exc!r}")
            response.success = False
            response.message = f"internal error while computing the gait: {exc}"
            return response
        self.get_logger().info(
            f"get_gait speed={request.speed} -> success={answer.success}: {answer.message}")
        return fill_get_gait_response(answer, response, traj)

    async def _execute_compute_gait(self, goal_handle):
        request = goal_handle.request
        result = ComputeGait.Result()
        started = time.monotonic()
        progress = [None]
        try:
            req = self.service.request(request.speed, request.recompute,
                                       on_progress=lambda p: progress.__setitem__(0, p))
            while not req.future.done():
                await self._until(req.future, FEEDBACK_PERIOD_S)
                if req.future.done():
                    break
                if goal_handle.is_cancel_requested:
                    req.cancel()
                    break
                p = progress[0]
                fb = ComputeGait.Feedback(stage="solving" if p else "queued",
                                          elapsed_s=time.monotonic() - started)
                if p is not None:
                    fb.iteration, fb.cost = int(p.iteration), float(p.cost)
                    fb.constraint_violation = float(p.constraint_violation)
                goal_handle.publish_feedback(fb)
            answer = req.future.result()
        except Exception as exc:  # noqa: BLE001 - keep serving whatever a goal does
            self.get_logger().error(f"compute_gait at {request.speed}: {exc!r}")
            result.success = False
            result.message = f"internal error while computing the gait: {exc}"
            goal_handle.abort()
            return result
        try:
            answer, traj = self._served(answer)
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"compute_gait streaming: {exc!r}")
            traj = None
        fill_get_gait_response(answer, result, traj)
        self.get_logger().info(
            f"compute_gait speed={request.speed} -> success={answer.success}: {answer.message}")
        if answer.success:
            goal_handle.succeed()
        elif answer.reason == "cancelled" and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result

    # ----------------------------------------------------------------- streaming
    def _on_start_stream(self, request, response):
        gait = self.streamer.start()
        if gait is None:
            response.success = False
            response.message = "no gait served yet: request one with ~/get_gait or ~/compute_gait"
            return response
        response.success = True
        response.message = (f"streaming the gait at {gait.key[0].speed:.3f} m/s at "
                            f"{self.streamer.rate_hz:g} Hz")
        return response

    def _on_stop_stream(self, request, response):
        was = self.streamer.stop()
        response.success = True
        response.message = "stream stopped" if was else "was not streaming"
        return response

    def destroy_node(self):
        self.streamer.close()
        self.walking.close()
        self.service.close()
        return super().destroy_node()


def main(args=None) -> int:
    """Console script ``bipgait_node``. Exits 0 on SIGINT/SIGTERM, 2 on bad settings."""
    rclpy.init(args=args)  # keeps rclpy's own SIGINT/SIGTERM handlers
    # the stream thread waits for the interpreter at most this long while another thread
    # (the walk bag's writer) runs Python (docs/WALKING.md, bench_walk_stream_timing.py)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    node = None
    executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS)
    try:
        try:
            node = GaitNode()
        except (ParameterException, ValueError, OSError) as exc:  # bad settings/robot file
            rclpy.logging.get_logger(NODE_NAME).fatal(f"cannot start: {exc}")
            return 2
        executor.add_node(node)
        while rclpy.ok():
            try:
                executor.spin_once(timeout_sec=0.2)
            except RCLError:
                if rclpy.ok():
                    raise
                break  # SIGINT/SIGTERM shut the context down while a wait set was made
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        executor.shutdown(timeout_sec=2.0)
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
