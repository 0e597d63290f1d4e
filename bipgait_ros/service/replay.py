"""What a replay publishes, without ROS: a bag's messages as raw CDR with their topics,
types, offered QoS and recorded times, and the schedule that plays them.

The ROS side (:mod:`bipgait_ros.ros.replay`) publishes each ``data`` unchanged (as
``ros2 bag play`` does), so the replayed messages are the recorded ones, stamps
included; only the send times follow the recording (scaled, optionally looped).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.reader import make_reader

from bipgait_ros.export.bag import bag_files, check_bag


@dataclass(frozen=True)
class RawTopic:
    name: str
    type: str            # pkg/msg/Type
    qos: dict            # the first offered QoS profile (rosbag2 form), or {}


@dataclass(frozen=True)
class RawMessage:
    topic: str
    log_time_ns: int
    data: bytes          # CDR, with its encapsulation header


def read_raw(path) -> tuple[dict[str, RawTopic], list[RawMessage]]:
    """(topics by name, messages in log-time order) of a bag directory or bare .mcap.

    The whole bag is checked first (:func:`~bipgait_ros.export.bag.check_bag`): a
    damaged one raises :class:`~bipgait_ros.export.bag.BagError` naming the file, never
    replays in part as if whole."""
    check_bag(path)
    topics: dict[str, RawTopic] = {}
    messages: list[RawMessage] = []
    for file_path in bag_files(Path(path)):
        with open(file_path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                if channel.topic not in topics:
                    profiles = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "") or "[]")
                    topics[channel.topic] = RawTopic(channel.topic, schema.name,
                                                     (profiles or [{}])[0])
                messages.append(RawMessage(channel.topic, int(message.log_time), bytes(message.data)))
    messages.sort(key=lambda m: m.log_time_ns)
    return topics, messages


def schedule(messages: list[RawMessage], time_scale: float = 1.0) -> list[float]:
    """Send offsets (s from the replay's start) of each message: recorded spacing divided
    by ``time_scale`` (2.0 plays twice as fast)."""
    if not (math.isfinite(time_scale) and time_scale > 0):
        raise ValueError(f"time_scale must be a positive number, got {time_scale!r}")
    if not messages:
        return []
    t0 = messages[0].log_time_ns
    return [(m.log_time_ns - t0) * 1e-9 / time_scale for m in messages]


def loop_length(messages: list[RawMessage], time_scale: float = 1.0) -> float:
    """Duration of one pass when looping: recorded span plus one mean sample interval."""
    if len(messages) < 2:
        return 0.0
    span = (messages[-1].log_time_ns - messages[0].log_time_ns) * 1e-9
    distinct = len({m.log_time_ns for m in messages})
    gap = span / max(distinct - 1, 1)
    return (span + gap) / time_scale
