"""Streams a gait period as time-indexed references: joint states, foot wrenches, base
odometry (looping, base advancing), and latches the whole period as a JointTrajectory;
or a walk (``export.walk_stream.WalkSampler``: a growing queue of steps, sampled in
the same batches, not looping; :meth:`GaitStreamer.walk`), with callbacks at its step
and phase switches and when it stops streaming (for ``~/walk_state`` and its bag).

A sleep-to-deadline loop in one long-lived thread that owns all stream state (STACK.md:
an rclpy timer at 1 kHz reached only 965-997 Hz; the callers post commands to it, see
:class:`GaitStreamer`): sample k is due at ``start + k / rate`` on the monotonic clock
and stamped ``stream start + k / rate`` (ROS clock), the same spacing as the bag records
(:func:`~bipgait_ros.export.ros_convention.stream_times`). Samples are interpolated in
batches with :func:`~bipgait_ros.export.ros_convention.sample`. The four messages are
built ONCE per stream by the export module's builders (:class:`StreamMessages`); each
tick only copies the sample's varying fields into them (plain floats, no dicts) and
sets the one header stamp they share, so the stream carries exactly the builders'
(the bag's) values at a few microseconds per tick. A tick that is late is published at
once (the stamps stay continuous); samples more than :data:`MAX_LAG_S` overdue are
skipped instead of burst-published (counted in ``skipped``).
QoS as recorded in the bags (``export.bag.topic_qos``).
"""
from __future__ import annotations

import math
import queue
import threading
import time
from concurrent.futures import Future

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from bipgait_ros.export import ros_convention as rc
from bipgait_ros.export.bag import STREAM_TOPICS, topic_qos
from bipgait_ros.ros import scene_messages

BATCH_S = 0.1
"""Seconds of stream interpolated at once (about 0.2 ms of work at 1 kHz)."""
MAX_LAG_S = 0.1
"""A sample overdue by more than this is skipped, not published late."""
OFFER_SWITCHED, OFFER_KEPT, OFFER_WALKING = "switched", "kept", "walking"
"""What :meth:`GaitStreamer.offer` did with the gait offered."""

TYPES = {"joint_states": JointState, "l_foot_wrench": WrenchStamped,
         "r_foot_wrench": WrenchStamped, "base_odom": Odometry, "trajectory": JointTrajectory,
         **scene_messages.TYPES}


def qos_from_profile(profile: dict) -> QoSProfile:
    """rclpy QoS of a rosbag2 offered-QoS dict (reliability, durability, depth)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=int(profile["depth"]),
        reliability=(ReliabilityPolicy.RELIABLE if profile["reliability"] == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if profile["durability"] == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def topic_qos_profile(suffix: str) -> QoSProfile:
    return qos_from_profile(topic_qos(suffix))


class StreamMessages:
    """The JointState, the two WrenchStamped and the Odometry of one stream.

    Built once by the export builders (names, frames, covariances, constant zeros as
    ``export.ros_convention`` makes them); :meth:`load` takes a batch of samples
    (:func:`~bipgait_ros.export.ros_convention.sample`) as Python floats and :meth:`set`
    copies sample i into the messages in place: the same values the builders would give
    for that sample (``joint_state_msg``, ``wrench_msg``, ``odometry_msg``). The four
    headers share one ``Time``, so a stamp is two assignments.
    """

    def __init__(self, period):
        first = rc.sample(period, [0.0], loop=True)
        self.joint_state = rc.fill_message(JointState(), rc.joint_state_msg(first, 0, 0))
        self.l_wrench = rc.fill_message(WrenchStamped(), rc.wrench_msg(first, 0, 0, "l"))
        self.r_wrench = rc.fill_message(WrenchStamped(), rc.wrench_msg(first, 0, 0, "r"))
        self.odometry = rc.fill_message(Odometry(), rc.odometry_msg(first, 0, 0))
        self.stamp = Time()
        for m in self.messages:
            m.header.stamp = self.stamp
        self._lf, self._lt = self.l_wrench.wrench.force, self.l_wrench.wrench.torque
        self._rf, self._rt = self.r_wrench.wrench.force, self.r_wrench.wrench.torque
        pose = self.odometry.pose.pose
        self._pos, self._ori = pose.position, pose.orientation
        self._lin = self.odometry.twist.twist.linear
        self._ang = self.odometry.twist.twist.angular
        self._rows = None

    @property
    def messages(self) -> tuple:
        """In :data:`~bipgait_ros.export.bag.STREAM_TOPICS` order."""
        return (self.joint_state, self.l_wrench, self.r_wrench, self.odometry)

    def load(self, batch) -> None:
        """Take a sampled batch (a RosPeriod from ``rc.sample``)."""
        self._rows = (batch.position.tolist(), batch.velocity.tolist(), batch.effort.tolist(),
                      batch.l_wrench.tolist(), batch.r_wrench.tolist(),
                      batch.base_pose.tolist(), batch.base_twist.tolist())

    def set(self, i: int, stamp_ns: int) -> None:
        """Sample i of the loaded batch, stamped ``stamp_ns`` (ROS clock, ns >= 0)."""
        pos, vel, eff, lw, rw, pose, tw = self._rows
        st = self.stamp
        st.sec, st.nanosec = divmod(stamp_ns, 1_000_000_000)
        js = self.joint_state
        js.position, js.velocity, js.effort = pos[i], vel[i], eff[i]
        w = lw[i]
        f, t = self._lf, self._lt
        f.x, f.y, f.z, t.x, t.y, t.z = w
        w = rw[i]
        f, t = self._rf, self._rt
        f.x, f.y, f.z, t.x, t.y, t.z = w
        x, z, pitch = pose[i]
        p, o = self._pos, self._ori
        p.x, p.z = x, z
        o.y, o.w = math.sin(0.5 * pitch), math.cos(0.5 * pitch)
        w = tw[i]
        a, b = self._lin, self._ang
        a.x, a.y, a.z, b.x, b.y, b.z = w


class StreamGait:
    """What a stream plays: the gait's identity (any hashable, e.g. its cache key), its
    period (looped) and the JointTrajectory latched with it (or None); ``result``: the
    solved cycle behind it (a ``GaitResult``), for a walk that takes the stream over.

    A walk (``export.walk_stream.WalkSampler``) is played the same way: it has the same
    ``key``, ``period``, ``trajectory_msg`` and :meth:`sample`, plus ``events`` (the
    batch rows where its step or phase changes) and ``end_time()``."""

    __slots__ = ("key", "period", "trajectory_msg", "result")
    events = ()

    def __init__(self, key, period, trajectory_msg=None, result=None):
        self.key, self.period, self.trajectory_msg, self.result = key, period, trajectory_msg, result

    def sample(self, times):
        """The looped period at stream times ``times``."""
        return rc.sample(self.period, times, loop=True)

    def end_time(self):
        return None  # a looped period never ends


class _Stream:
    """One gait streamed at one rate: sample k is due at ``due0 + k / rate`` (monotonic
    clock), stamped ``stamp0 + k / rate`` (ns, ROS clock) and taken at period time
    ``t0 + k / rate``. Only the stream thread touches it."""

    def __init__(self, gait: StreamGait, rate_hz: float, due0: float, stamp0_ns: int,
                 t0: float = 0.0):
        self.gait, self.rate_hz = gait, rate_hz
        self.due0, self.stamp0_ns, self.t0 = due0, stamp0_ns, t0
        self.msgs = StreamMessages(gait.period)
        self.scene = scene_messages.SceneMessages(gait.period, rate_hz)
        self.k = 0
        self.kb = self.kb_end = 0   # the loaded batch holds samples kb .. kb_end - 1
        self.stamps: list[int] = []
        self.events: set = set()
        self.batch_n = max(1, int(round(BATCH_S * rate_hz)))

    def due(self, k: int) -> float:
        return self.due0 + k / self.rate_hz

    def stamp_ns(self, k: int) -> int:
        return self.stamp0_ns + int(round(k * 1e9 / self.rate_hz))

    def time(self, k: int) -> float:
        return self.t0 + k / self.rate_hz

    def load(self) -> None:
        """Interpolate the batch of samples from k on."""
        self.kb, self.kb_end = self.k, self.k + self.batch_n
        ks = np.arange(self.kb, self.kb_end)
        batch = self.gait.sample(self.t0 + ks / self.rate_hz)
        self.msgs.load(batch)
        self.scene.load(batch)
        self.stamps = [self.stamp_ns(int(k)) for k in ks]
        self.events = set(self.gait.events)

    def ended(self, k: int) -> bool:
        """Sample k is past the end of a walk that stops."""
        end = self.gait.end_time()
        return end is not None and self.time(k) > end + 0.5 / self.rate_hz


class GaitStreamer:
    """Publishes on ``~/joint_states``, ``~/l_foot_wrench``, ``~/r_foot_wrench``,
    ``~/base_odom``, ``/tf``, ``~/markers`` and (latched) ``~/trajectory``,
    ``~/robot_description``, ``/tf_static`` of ``node`` (``ros/scene_messages.py``).

    One long-lived thread owns every piece of stream state (which gait, which rate, the
    stamp and deadline clocks): :meth:`offer`, :meth:`play`, :meth:`start`,
    :meth:`stop` and :meth:`set_rate` only post a command to it and wait for its reply,
    so whatever the callers' concurrency there is exactly one stream, and a switch
    happens between two ticks. Stamps only increase: a stream that replaces a running
    one continues its tick grid (first stamp = last stamp + 1 / rate, the latched
    trajectory published just before), and one started after a stop begins at the ROS
    clock's now or just after the last stamp published, whichever is later.
    """

    REPLY_TIMEOUT_S = 10.0

    def __init__(self, node, rate_hz: float, prefix: str = "~/"):
        self.node = node
        self.pubs = {s: node.create_publisher(TYPES[s], s if s.startswith("/") else prefix + s,
                                              topic_qos_profile(s))
                     for s in TYPES}
        self._stream_pubs = tuple(self.pubs[s] for s in STREAM_TOPICS)
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self.rate_hz = float(rate_hz)   # written by the stream thread only
        self.key = None                 # the gait streamed now (None: not streaming)
        self.last_stamp_ns: int | None = None
        self.published = 0
        self.skipped = 0
        self.late_max_s = 0.0
        self._offered: StreamGait | None = None
        self.current = None             # what is streamed now (a StreamGait or a walk), or None
        self.stream_time = 0.0          # its time at the next tick (s; read by others as a hint)
        self.stamp_origin_ns = 0        # its stamp at time 0 (stamp = origin + time, ns)
        # Walk callbacks, called in the stream thread (keep them short):
        # on_walk_event(walk, row, walk time, stamp ns): after publishing a batch row of
        # walk.events; on_walk_end(walk, last walk time published, stamp ns at walk time 0)
        # when a walk stops streaming (replaced, stopped, ended at rest, closed).
        self.on_walk_event = None
        self.on_walk_end = None
        self._thread = threading.Thread(target=self._run, name="bipgait-stream", daemon=True)
        self._thread.start()

    # ----------------------------------------------------------------- commands
    @property
    def streaming(self) -> bool:
        return self.key is not None

    def describe(self, robot) -> None:
        """Latch ``robot``'s URDF on ``~/robot_description`` and its fixed frames on
        ``/tf_static`` (transient local, as robot_state_publisher does)."""
        for suffix, msg in scene_messages.latched(robot).items():
            self.pubs[suffix].publish(msg)

    def offer(self, gait: StreamGait, stream: bool = True, restart: bool = False) -> str:
        """Make ``gait`` the one :meth:`start` plays; with ``stream``, also stream it now
        unless it is already streaming or a walk is (``restart``: from its start even
        then). OFFER_SWITCHED if the stream switched to it, OFFER_WALKING if it was to
        stream but a walk streams on, else OFFER_KEPT."""
        return self._call("offer", gait, stream, restart)

    def play(self, period, trajectory_msg=None, rate_hz: float | None = None, key=None) -> bool:
        """Stream ``period`` from its start (at ``rate_hz`` if given), latching
        ``trajectory_msg``."""
        if rate_hz is not None:
            self.set_rate(rate_hz)
        return self.offer(StreamGait(key, period, trajectory_msg), stream=True, restart=True) == OFFER_SWITCHED

    def start(self) -> StreamGait | None:
        """(Re)start the last offered gait from its start; the gait, or None if none."""
        return self._call("start")

    def stop(self) -> bool:
        """Stop streaming; True if it was streaming."""
        return self._call("stop")

    def set_rate(self, rate_hz: float) -> None:
        """Stream at ``rate_hz`` from the next tick on (the gait continues where it is)."""
        rate_hz = float(rate_hz)
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"stream rate must be a positive number, got {rate_hz!r}")
        self._call("rate", rate_hz)

    def walk(self, make) -> object:
        """Stream a walk from now on: ``make(t, current)`` (called in the stream thread
        with the stream time of the next tick, 0 if not streaming, and what is streamed
        now) returns (the walk sampler, the walk time to play it from); the tick grid
        and the stamps continue."""
        return self._call("walk", make)

    def close(self) -> None:
        """Stop streaming and end the thread."""
        if self._thread.is_alive():
            self._call("quit")
            self._thread.join(timeout=2.0)

    def _call(self, *command):
        reply: Future = Future()
        if not self._thread.is_alive():
            raise RuntimeError("the stream thread has ended")
        self._commands.put((command, reply))
        return reply.result(timeout=self.REPLY_TIMEOUT_S)

    # ----------------------------------------------------------------- the thread
    def _run(self) -> None:
        stream: _Stream | None = None
        commands = self._commands
        monotonic, sleep = time.monotonic, time.sleep
        while True:
            if stream is None:
                item = commands.get()
            else:
                item = None
                delay = stream.due(stream.k) - monotonic()
                if delay > 0.003:  # a long wait: wake for a command, sleep the last ms
                    try:
                        item = commands.get(timeout=delay - 0.002)
                    except queue.Empty:
                        pass
                elif not commands.empty():
                    item = commands.get()
            if item is not None:
                (name, *args), reply = item
                try:
                    stream, result = self._apply(stream, name, args)
                except BaseException as exc:  # noqa: BLE001 - the caller gets it
                    reply.set_exception(exc)
                else:
                    reply.set_result(result)
                if name == "quit":
                    return
                continue
            try:
                if stream.ended(stream.k):
                    self._end_walk(stream)
                    stream = None
                    self.key = self.current = None
                    continue
                self._tick(stream, monotonic, sleep)
            except Exception as exc:  # noqa: BLE001 - e.g. the context shut down under us
                if self.node.context.ok():
                    self.node.get_logger().error(f"streaming stopped: {exc!r}")
                self._end_walk(stream)
                stream = None
                self.key = self.current = None

    def _apply(self, stream, name, args):
        """Carry out one command; (the stream now, the reply)."""
        if name == "offer":
            gait, play, restart = args
            self._offered = gait
            if not play or (stream is not None and not restart and stream.gait.key == gait.key
                            and gait.key is not None):
                return stream, OFFER_KEPT
            if stream is not None and not restart and not isinstance(stream.gait, StreamGait):
                return stream, OFFER_WALKING  # a walk changes speed by its own steps, never by a jump
            return self._begin(stream, gait, 0.0), OFFER_SWITCHED
        if name == "start":
            if self._offered is None:
                return stream, None
            return self._begin(stream, self._offered, 0.0), self._offered
        if name == "rate":
            (rate_hz,) = args
            if rate_hz == self.rate_hz:
                return stream, None
            self.rate_hz = rate_hz
            if stream is None:
                return None, None
            # the same gait from the period time of the next tick on, at the new rate
            return self._begin(stream, stream.gait, stream.time(stream.k), latch=False), None
        if name == "walk":
            (make,) = args
            t = stream.time(stream.k) if stream is not None else 0.0
            walk, t0 = make(t, stream.gait if stream is not None else None)
            return self._begin(stream, walk, t0, latch=False), walk
        if name in ("stop", "quit"):
            self._end_walk(stream)
            self.key = self.current = None
            return None, stream is not None
        raise ValueError(f"unknown stream command {name!r}")

    def _begin(self, current: _Stream | None, gait: StreamGait, t0: float,
               latch: bool = True) -> _Stream:
        """A stream of ``gait`` from period time ``t0`` whose first stamp follows every
        stamp published so far."""
        step_ns = int(round(1e9 / self.rate_hz))
        now_ns = self.node.get_clock().now().nanoseconds
        if current is not None and self.last_stamp_ns is not None and current.k > 0:
            # continue the running tick grid: one tick after the last one published
            due0 = current.due(current.k - 1) + 1.0 / self.rate_hz
            stamp0 = self.last_stamp_ns + step_ns
        else:
            due0 = time.monotonic()
            stamp0 = now_ns if self.last_stamp_ns is None else max(now_ns,
                                                                  self.last_stamp_ns + step_ns)
        stream = _Stream(gait, self.rate_hz, due0, stamp0, t0)
        self.stamp_origin_ns = stamp0 - int(round(t0 * 1e9))
        self.stream_time = t0
        if current is not None and current.gait is not gait:
            self._end_walk(current)
        self.current = gait
        if latch and gait.trajectory_msg is not None:
            self.pubs["trajectory"].publish(gait.trajectory_msg)
        self.key = gait.key if gait.key is not None else id(gait)
        self.published = 0
        self.skipped = 0
        self.late_max_s = 0.0
        return stream

    def _end_walk(self, stream: _Stream | None) -> None:
        """Tell on_walk_end that ``stream``'s walk stops streaming (not for a looped gait)."""
        if stream is None or isinstance(stream.gait, StreamGait) or self.on_walk_end is None or stream.k == 0:
            return
        last = stream.k - 1
        try:
            self.on_walk_end(stream.gait, stream.time(last),
                             stream.stamp_ns(last) - int(round(stream.time(last) * 1e9)))
        except Exception as exc:  # noqa: BLE001 - a recording must not stop the stream
            self.node.get_logger().error(f"ending the walk (its bag, its last walk state) failed: {exc!r}")

    def _tick(self, stream: _Stream, monotonic, sleep) -> None:
        """Publish sample ``stream.k`` at its deadline (or skip it if long overdue)."""
        k = stream.k
        if k >= stream.kb_end:
            stream.load()
        delay = stream.due(k) - monotonic()
        if delay > 0:
            sleep(delay)
        else:
            self.late_max_s = max(self.late_max_s, -delay)
            if -delay > MAX_LAG_S:  # skip the stale samples, resume with the one due now
                n = int(-delay * stream.rate_hz)
                self.skipped += n
                stream.k += n
                return
        i = k - stream.kb
        stream.msgs.set(i, stream.stamps[i])
        for pub, msg in zip(self._stream_pubs, stream.msgs.messages):
            pub.publish(msg)
        for suffix, msg in stream.scene.tick(k, i, stream.stamps[i]):
            self.pubs[suffix].publish(msg)
        self.last_stamp_ns = stream.stamps[i]
        self.published += 1
        stream.k = k + 1
        if i in stream.events and self.on_walk_event is not None:
            self.on_walk_event(stream.gait, i, stream.time(k), stream.stamps[i])
        self.stream_time = stream.time(k + 1)  # after the event: a change reported now is stamped later
