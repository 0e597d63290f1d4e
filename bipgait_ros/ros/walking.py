"""The node's walking interfaces (issue 10): ``~/cmd_vel``, ``~/set_speed``, ``~/walk_state``,
and the recording of every walk streamed.

A thin layer over :class:`~bipgait_ros.gait.walk_engine.WalkEngine` (the rules),
:class:`~bipgait_ros.service.walk_steps.WalkStepSource` (cycles from the GaitService,
routes solved in a worker process) and :class:`~bipgait_ros.export.walk_stream.WalkSampler`
(the walk in ROS quantities), played by the node's one
:class:`~bipgait_ros.ros.streamer.GaitStreamer`:

* a speed command while a GetGait gait is streamed takes that stream over: its looped
  period is the walk of its cycle repeated, so the walk continues it sample for sample
  (same tick grid, same base x) and the change follows as a route of steps;
* a speed from rest waits for its start step, then starts a stream of the new walk;
* ``~/walk_state`` at every step and phase switch of the stream (from the stream
  thread, with the stamp of the sample) and at every change of plan;
* every walk streamed is recorded while it streams, as a rosbag2 bag
  ``<bag_dir>/walk_<UTC>_<N>_<steps>steps`` of the walk from its time 0 up to the last
  sample streamed, stamped as streamed (``export.walk_stream.WalkRecording``: the
  samples written in a thread of their own at every step and phase switch, the bag
  finished when the walk stops streaming: replaced by a GetGait stream,
  ``~/stop_stream``, ended at rest, node shut down), which ``bipgait replay`` plays.
"""
from __future__ import annotations

import math
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bipgait_interfaces.msg import PlannedStep as PlannedStepMsg
from bipgait_interfaces.msg import WalkState
from bipgait_interfaces.srv import SetSpeed
from bipgait_ros.export.walk_stream import WalkRecording, WalkSampler
from bipgait_ros.gait.cycle import DOUBLE_SUPPORT
from bipgait_ros.gait.walk_engine import EngineState, SpeedRequest, WalkEngine
from bipgait_ros.ros.client import SERVICE_QOS
from bipgait_ros.ros.streamer import StreamGait
from bipgait_ros.service.walk_steps import WalkStepSource

WALK_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Reliable; the last 20 kept for late subscribers (a few steps' switches)."""
HORIZON_S = 0.15
"""The next step is committed this long before a step boundary: more than the stream's
0.1 s batch, so a route ready by then starts at that boundary."""
STREAM_START_TIMEOUT_S = 5.0
"""How long a ~/set_speed answer from rest waits at most for its walk's stream to begin
(it takes a tick or two), so that its start_stamp is that stream's."""
CMD_VEL_TOLERANCE = 1e-9
"""|component| above which a Twist's components other than linear.x count as given."""


def _time(ns: int) -> Time:
    sec, nanosec = divmod(max(int(ns), 0), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def planned_msgs(planned) -> list:
    return [PlannedStepMsg(index=p.index, kind=p.kind, from_speed=float(p.from_speed), to_speed=float(p.to_speed),
                           start_time=float(p.start_time), duration=float(p.duration),
                           step_length=float(p.step_length), committed=p.committed) for p in planned]


class WalkInterface:
    """Wires the walk engine to ``node`` (a GaitNode) and its streamer."""

    def __init__(self, node, group):
        self.node = node
        settings = node.settings
        self.streamer = node.streamer
        self.source = WalkStepSource(node.service, settings.walk_max_speed_change)
        self.engine = WalkEngine(self.source, HORIZON_S, settings.walk_solve_timeout_s, self._on_change)
        self.sampler: WalkSampler | None = None
        self._lock = threading.RLock()
        self._jobs = ThreadPoolExecutor(1, thread_name_prefix="bipgait-walk-jobs")
        self._bag_jobs = ThreadPoolExecutor(1, thread_name_prefix="bipgait-walk-bag")  # in stream order
        self._recordings: dict = {}  # walk sampler -> its WalkRecording (bag thread only)
        self.bags: list[str] = []
        self._recorded = 0
        self._streamed = None     # the engine's walk the stream plays (once its stream has begun)
        self._stream_waiters: list[Future] = []
        self.state_pub = node.create_publisher(WalkState, "~/walk_state", WALK_STATE_QOS)
        self.set_speed_srv = node.create_service(SetSpeed, "~/set_speed", self._on_set_speed,
                                                 qos_profile=SERVICE_QOS, callback_group=group)
        self.cmd_vel_sub = node.create_subscription(Twist, "~/cmd_vel", self._on_cmd_vel, 10,
                                                    callback_group=group)
        self.timer = node.create_timer(1.0, lambda: self.engine.advance(self.engine.time), callback_group=group)
        self.streamer.on_walk_event = self._on_walk_event
        self.streamer.on_walk_end = self._on_walk_end
        if settings.walk_worker_at_start or settings.walk_prewarm_speeds:
            self.source.start()
        self._prewarm(settings.walk_prewarm_speeds)

    # ----------------------------------------------------------------- commands
    def command(self, speed: float):
        """Give the engine a speed command (taking a GetGait stream over first)."""
        with self._lock:
            try:
                self.source.check_speed(speed)
            except ValueError:
                pass  # the engine refuses it with the reason
            else:
                self._take_over()
            return self.engine.command(SpeedRequest(speed, self.engine.time))

    def _take_over(self) -> None:
        """If a GetGait gait streams (a looped period), continue it as a walk. The walk of
        its cycle up to now and the sampler's conversions are built here, so that the
        stream thread only tops the walk up to the tick it switches at."""
        current = self.streamer.current
        if not isinstance(current, StreamGait) or current.result is None:
            return
        step = self.source.adopt(float(current.result.cycle.speed), current.result)
        self.engine.begin(step, self.streamer.stream_time)
        sampler = WalkSampler(self.engine, key=("walk", time.monotonic_ns()))
        sampler.prepare(step)

        def make(t, streamed):
            if streamed is not current:
                raise RuntimeError("the stream changed while a walk took it over")
            self.engine.advance(t)
            self.sampler = sampler
            return sampler, t

        try:
            self.streamer.walk(make)
        except RuntimeError as exc:
            self.engine.reset(f"not taken over: {exc}")
        else:
            self._streaming(self.engine.walk)
            self._begin_recording(sampler)

    def _new_sampler(self) -> WalkSampler:
        self.sampler = WalkSampler(self.engine, key=("walk", time.monotonic_ns()))
        return self.sampler

    async def _on_set_speed(self, request, response):
        try:
            future = self.command(request.speed)
            if not future.done():
                await self.node._until(future)
            answer = future.result()
            if answer.accepted and self.engine.walk.steps and self._streamed is not self.engine.walk:
                # a walk from rest: its stream begins (in the jobs thread) just after this
                # answer; its start_stamp is that stream's
                await self.node._until(self._walk_streamed(), timeout_s=STREAM_START_TIMEOUT_S)
        except Exception as exc:  # noqa: BLE001 - keep serving whatever a request does
            self.node.get_logger().error(f"set_speed {request.speed}: {exc!r}")
            response.accepted, response.reason = False, f"internal error: {exc}"
            return response
        response.accepted, response.reason = answer.accepted, answer.reason
        response.speed = float(answer.speed)
        response.start_step, response.start_time = int(answer.start_step), float(answer.start_time)
        if answer.accepted and self.streamer.current is not None and math.isfinite(answer.start_time):
            response.start_stamp = _time(self.streamer.stamp_origin_ns + int(round(answer.start_time * 1e9)))
        response.planned_steps = planned_msgs(answer.planned)
        self.node.get_logger().info(f"set_speed {request.speed} -> accepted={answer.accepted}: {answer.reason}")
        return response

    def _on_cmd_vel(self, msg: Twist) -> None:
        others = {"linear.y": msg.linear.y, "linear.z": msg.linear.z, "angular.x": msg.angular.x,
                  "angular.y": msg.angular.y, "angular.z": msg.angular.z}
        given = {k: v for k, v in others.items() if not abs(v) <= CMD_VEL_TOLERANCE}
        if given:
            reason = (f"cmd_vel refused: this sagittal walker takes only linear.x (m/s); got "
                      + ", ".join(f"{k} = {v:g}" for k, v in given.items()) + "; send them as 0")
            self.node.get_logger().warning(reason, throttle_duration_sec=1.0)  # cmd_vel may come at 50 Hz
            self.publish_state(event=reason)
            return
        self.command(msg.linear.x).add_done_callback(lambda f: self._cmd_vel_answered(msg.linear.x, f))

    def _cmd_vel_answered(self, speed: float, future) -> None:
        if future.exception() is None and not future.result().accepted:
            self.node.get_logger().warning(f"cmd_vel {speed}: {future.result().reason}", throttle_duration_sec=1.0)

    # ----------------------------------------------------------------- state
    def _on_change(self, event: str) -> None:
        """The plan changed (any thread). A walk from rest starts its stream here."""
        self.publish_state(event=event)
        if self.sampler is None and self.engine.walk.steps:
            self._jobs.submit(self._start_stream)

    def _start_stream(self) -> None:
        with self._lock:
            if self.sampler is not None or not self.engine.walk.steps or self.engine.time > 0.0:
                return  # streaming already, or not a fresh walk from rest
            sampler = self.streamer.walk(lambda t, streamed: (self._new_sampler(), 0.0))
            self._streaming(self.engine.walk)
            self._begin_recording(sampler)

    def _streaming(self, walk) -> None:
        """The stream now plays ``walk`` (its stamp origin is set): release the answers
        waiting for it."""
        with self._lock:
            self._streamed = walk
            waiters, self._stream_waiters = self._stream_waiters, []
        for f in waiters:
            f.set_result(None)

    def _walk_streamed(self) -> Future:
        """A future done once the stream plays the engine's current walk."""
        done: Future = Future()
        with self._lock:
            if self._streamed is self.engine.walk:
                done.set_result(None)
            else:
                self._stream_waiters.append(done)
        return done

    def publish_state(self, event: str = "", row: int | None = None, t: float | None = None,
                      stamp_ns: int | None = None) -> None:
        if not self.node.context.ok():
            return  # shut down (SIGINT): the walk ending with the node has no one to tell
        engine = self.engine
        streaming = self.streamer.current is not None  # a walk, or the looped gait it continues
        # a change of plan with nothing streamed: at rest, whatever the walk about to start
        # (its first sample's switch follows, stamped by the stream)
        at_rest = t is None and not streaming
        if t is None:  # a change of plan: describe the stream's present (the engine runs a batch ahead)
            t = self.streamer.stream_time if streaming else engine.time
        k = -1 if at_rest else engine.step_index(t)
        steps, starts = engine.snapshot()
        msg = WalkState(state=EngineState.IDLE.value if at_rest else engine.state(t).value,
                        current_speed=0.0 if at_rest else engine.current_speed(t),
                        target_speed=float(engine.target), step_index=k if 0 <= k < len(steps) else -1,
                        walk_time=float(t), event=event or engine.last_event)
        if 0 <= k < len(steps):
            step = steps[k]
            local = t - starts[k]
            msg.step_kind = step.kind
            i = min(int(np.searchsorted(step.t - step.t[0], local, side="right")) - 1, len(step.phase) - 1)
            msg.phase = "DS" if int(step.phase[max(i, 0)]) == DOUBLE_SUPPORT else "SS"
            msg.time_into_step = float(local)
        if stamp_ns is None:
            stamp_ns = (self.streamer.stamp_origin_ns + int(round(t * 1e9)) if streaming
                        else self.node.get_clock().now().nanoseconds)
        msg.stamp = _time(stamp_ns)
        msg.planned_steps = planned_msgs(engine.planned(t))
        self.state_pub.publish(msg)

    def _on_walk_event(self, sampler, row: int, t: float, stamp_ns: int) -> None:
        """Stream thread: a step or phase switch was just published."""
        if sampler is not self.sampler:
            return
        self._bag_jobs.submit(self._write, sampler, *sampler.engine.snapshot(), t)
        self.publish_state(row=row, t=t, stamp_ns=stamp_ns)

    # ----------------------------------------------------------------- recording
    def _begin_recording(self, sampler) -> None:
        """A walk stream began: open its bag (the stamps: the stream's at walk time 0)."""
        self._bag_jobs.submit(self._open, sampler, self.streamer.stamp_origin_ns, self.streamer.rate_hz)

    def _on_walk_end(self, sampler, t_last: float, stamp0_ns: int) -> None:
        """Stream thread: ``sampler``'s walk stops streaming: finish its bag, and forget
        the walk unless it ended at rest."""
        steps, starts = sampler.engine.snapshot() if sampler is self.sampler else ([], [])
        k_last = max((i for i, s in enumerate(starts) if s <= t_last), default=-1)
        self._bag_jobs.submit(self._finish, sampler, steps[: k_last + 1], starts[: k_last + 1], t_last)
        if sampler is self.sampler:
            self.sampler = None
            if not self.engine.ended:  # now, before a command can begin a new walk
                self.engine.reset("the walk stream stopped: idle, at rest")
            elif t_last >= self.engine.duration - 0.5 / self.streamer.rate_hz:
                # it ran to the end of its stop step: say so, stamped just after its last sample
                t = max(t_last, self.engine.duration)
                self.publish_state(event=f"at rest: the walk of {len(steps)} steps ended with its stop step",
                                   t=t, stamp_ns=stamp0_ns + int(round(t * 1e9)))

    # the bag thread: a walk's recording, in stream order
    def _open(self, sampler, stamp0_ns: int, rate_hz: float) -> None:
        steps, _ = sampler.engine.snapshot()
        now = time.time()
        self._recorded += 1  # walks can start within one millisecond of each other
        name = time.strftime("walk_%Y%m%dT%H%M%S", time.gmtime(now)) + f"{int(now * 1000) % 1000:03d}_{self._recorded}"
        try:
            bag_dir = self.node.settings.resolved_bag_dir()
            bag_dir.mkdir(parents=True, exist_ok=True)
            self._recordings[sampler] = (name, WalkRecording(bag_dir, name, robot=steps[0].robot, rate_hz=rate_hz,
                                                             stamp0_ns=stamp0_ns,
                                                             namespace=self.node.get_fully_qualified_name()))
        except (OSError, ValueError) as exc:
            self.node.get_logger().error(f"the walk will not be recorded: {exc}")

    def _write(self, sampler, steps, starts, until: float) -> None:
        if sampler not in self._recordings:
            return
        try:
            self._recordings[sampler][1].write(steps, starts, until)
        except (OSError, ValueError) as exc:
            self.node.get_logger().error(f"recording the walk stopped: {exc}")
            self._recordings.pop(sampler)[1].abort()

    def _finish(self, sampler, steps, starts, t_last: float) -> str:
        name, recording = self._recordings.pop(sampler, (None, None))
        if recording is None:
            return ""
        if not steps:
            recording.abort()  # a walk the engine forgot before its stream ended
            return ""
        try:
            path = recording.close(steps, starts, t_last, f"{name}_{len(steps)}steps",
                                   {"bipgait.walk_steps": str(len(steps)),
                                    "bipgait.walk_kinds": " ".join(s.kind for s in steps)})
        except (OSError, ValueError) as exc:
            self.node.get_logger().error(f"the walk of {len(steps)} steps was not recorded: {exc}")
            return ""
        self.bags.append(str(path))
        self.node.get_logger().info(f"walk of {len(steps)} steps ({t_last:.2f} s) recorded in {path}")
        return str(path)

    # ----------------------------------------------------------------- start-up, shutdown
    def _prewarm(self, speeds) -> None:
        """Solve (or read) the transitions from each speed to its neighbours on the grid."""
        r = 0.1
        for v in speeds:
            for w in (round(v - r, 6), round(v + r, 6)):
                try:
                    self.source.check_speed(w)
                except ValueError:
                    continue
                future = self.source.route(v, w)
                future.add_done_callback(lambda f, v=v, w=w: self.node.get_logger().info(
                    f"prewarm transition {v:.2f} -> {w:.2f} m/s: "
                    + ("ready" if f.exception() is None else f"failed: {f.exception()}")))

    def close(self) -> None:
        self.streamer.on_walk_event = None
        self._jobs.shutdown(wait=True)
        self._bag_jobs.shutdown(wait=True)  # the last walk's bag finished
        self.source.close()

