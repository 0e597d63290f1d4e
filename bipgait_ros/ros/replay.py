"""Replays a bag onto its recorded topics at recorded timing (``bipgait replay BAG``).

The messages are published as recorded (raw CDR, header stamps unchanged), each topic
with its recorded type and offered QoS (so ``trajectory`` is latched again), at the
recorded spacing divided by ``rate`` (sleep-to-deadline), optionally looped.
Also a node on its own: ``python -m bipgait_ros.ros.replay --ros-args -p bag:=PATH
[-p loop:=true] [-p rate:=1.0]``.
"""
from __future__ import annotations

import importlib
import math
import sys
import threading
import time

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from bipgait_ros.ros.streamer import qos_from_profile
from bipgait_ros.service.replay import loop_length, read_raw, schedule


def message_class(type_name: str):
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class BagReplayer:
    """Publishes a bag's messages from ``node`` in a thread of its own."""

    def __init__(self, node: Node, bag, rate: float = 1.0, loop: bool = False):
        self.node = node
        self.topics, self.messages = read_raw(bag)
        self.offsets = schedule(self.messages, rate)
        self.pass_s = loop_length(self.messages, rate)
        self.loop = loop
        self.pubs = {}
        for name, topic in self.topics.items():
            qos = qos_from_profile(topic.qos) if topic.qos else 10
            self.pubs[name] = node.create_publisher(message_class(topic.type), name, qos)
        self.published = 0
        self.passes = 0
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bipgait-replay", daemon=True)

    def start(self, delay_s: float = 0.0) -> None:
        self._delay = delay_s
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        if self._stop.wait(self._delay):
            return
        t0 = time.monotonic()
        while not self._stop.is_set():
            for msg, off in zip(self.messages, self.offsets):
                delay = t0 + off - time.monotonic()
                if delay > 0.05:
                    if self._stop.wait(delay):
                        return
                elif delay > 0:
                    time.sleep(delay)
                self.pubs[msg.topic].publish(msg.data)
                self.published += 1
            self.passes += 1
            if not self.loop or self.pass_s <= 0:
                break
            t0 += self.pass_s
        self.done.set()


class ReplayNode(Node):
    def __init__(self, bag: str | None = None, rate: float | None = None, loop: bool | None = None,
                 delay_s: float = 1.0):
        super().__init__("bipgait_replay")
        bag = self.declare_parameter("bag", bag or "").value
        rate = self.declare_parameter("rate", 1.0 if rate is None else float(rate)).value
        loop = self.declare_parameter("loop", bool(loop)).value
        if not bag:
            raise ValueError("no bag given (parameter bag)")
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate {rate!r} must be a finite number > 0")
        self.replayer = BagReplayer(self, bag, rate=rate, loop=loop)
        self.get_logger().info(
            f"replaying {bag}: {len(self.replayer.messages)} messages on "
            f"{len(self.replayer.topics)} topics, rate x{rate:g}{', looped' if loop else ''}")
        # give subscribers a moment to match before the first message
        self.replayer.start(delay_s)


def run(bag: str, rate: float = 1.0, loop: bool = False, delay_s: float = 1.0,
        args=None) -> int:
    """Replay until done (or SIGINT/SIGTERM when looping); 0 when done, 2 for a bag or
    parameter that cannot be replayed (logged)."""
    return _spin_replay(lambda: ReplayNode(bag, rate, loop, delay_s), args, drain=True)


def _spin_replay(make_node, args, drain: bool = False) -> int:
    """Spin a ReplayNode until its replay is done or the context shuts down."""
    rclpy.init(args=args)
    node = None
    executor = SingleThreadedExecutor()
    try:
        try:
            node = make_node()
        except (ValueError, OSError, ParameterException) as exc:  # bad bag, parameter
            rclpy.logging.get_logger("bipgait_replay").fatal(f"cannot replay: {exc}")
            return 2
        executor.add_node(node)
        while rclpy.ok() and not node.replayer.done.is_set():
            executor.spin_once(timeout_sec=0.2)
        if drain and rclpy.ok():
            time.sleep(0.5)  # let reliable/latched traffic drain
            node.get_logger().info(f"replayed {node.replayer.published} messages")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.replayer.stop()
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return 0


def main(args=None) -> int:
    """Node mode: ``python -m bipgait_ros.ros.replay --ros-args -p bag:=...``."""
    return _spin_replay(ReplayNode, args)


if __name__ == "__main__":
    sys.exit(main())
