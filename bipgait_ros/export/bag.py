"""rosbag2 recordings of a gait, written and read without rclpy.

Layout (ROS.md "Recordings", STACK.md "Recordings")::

    <parent>/<name>/metadata.yaml      rosbag2 metadata, version 9 (Jazzy)
    <parent>/<name>/<name>_0.mcap      MCAP, profile "ros2", schema encoding "ros2msg",
                                       message encoding "cdr"

Topics (``namespace`` defaults to ``/bipgait``, the node's private namespace):

=========================  ==================================  ==========================
topic                      type                                offered QoS
=========================  ==================================  ==========================
``~/joint_states``         sensor_msgs/msg/JointState          reliable, volatile, 10
``~/l_foot_wrench``        geometry_msgs/msg/WrenchStamped     reliable, volatile, 10
``~/r_foot_wrench``        geometry_msgs/msg/WrenchStamped     reliable, volatile, 10
``~/base_odom``            nav_msgs/msg/Odometry               reliable, volatile, 10
``~/trajectory``           trajectory_msgs/msg/JointTrajectory reliable, transient_local, 1
``~/robot_description``    std_msgs/msg/String                 reliable, transient_local, 1
``~/markers``              visualization_msgs/msg/MarkerArray  reliable, volatile, 10
``/tf``                    tf2_msgs/msg/TFMessage              reliable, volatile, 10
``/tf_static``             tf2_msgs/msg/TFMessage              reliable, transient_local, 1
=========================  ==================================  ==========================

``/tf`` and ``/tf_static`` are absolute (tf2's names, whatever the namespace). The
visual topics (export/scene.py, export/urdf.py) let a 3D view (Foxglove, RViz) show
the robot from the bag alone: the URDF of the period's robot, its TF tree (odom ->
base_link from the base pose, the joints, the fixed soles) and the markers.

The streamed topics hold one message per stream sample t_k = k / rate over
[0, n_periods P) (half-open, so a looped replay is seamless), ``~/markers`` one per
``scene.marker_stride(rate)`` samples (about 25 Hz); ``~/trajectory`` holds
one message, the whole period (one point per sample of the ``trajectory`` period
passed, by default the period's own grid), stamped at the start time, and so do the
other latched topics (``~/robot_description``, ``/tf_static``). Every message's
log time (and publish time) equals its header stamp: start_time_ns + round(t_k 1e9).

What the MCAP file carries, as rosbag2's own MCAP storage plugin writes it:

* one Schema per type, named ``pkg/msg/Type``, encoding ``ros2msg``, whose text is the
  type's ``.msg`` file followed, for each nested type once (depth first, in order of
  appearance), by a line of 80 ``=``, a line ``MSG: pkg/Type`` and that type's
  ``.msg`` text. The ``.msg`` files are read from the installed ROS interface
  packages (``<prefix>/share/<pkg>/msg/``, prefixes from AMENT_PREFIX_PATH and
  sys.prefix), never copied by hand;
* one Channel per topic, message encoding ``cdr``, with channel metadata
  ``offered_qos_profiles`` (the QoS list as a YAML string) and ``topic_type_hash``
  (the RIHS01 hash from the interface package's ``.json`` file, if installed);
* a Metadata record ``rosbag2`` whose ``serialized_metadata`` is the same YAML as
  ``metadata.yaml`` (without its top-level key): Jazzy's MCAP plugin reads the metadata
  version from it to decode the channels' QoS strings, and assumes version 8 without it.

``metadata.yaml`` and the channels describe each topic identically (name, type
spelling, ``cdr``, QoS): the ``rosbags`` reader silently drops a topic whose
descriptions differ.

Writing is atomic: the bag is built in a hidden temporary directory in the same
parent, every file and the directory are fsync'ed, and the directory is renamed into
place. On any failure the temporary directory is removed and nothing exists under the
final name. Bag names are server-chosen identifiers and are validated
(:func:`validate_bag_name`).

Messages are encoded by ``mcap_ros2``'s CDR encoder, which writes exactly the payload
(rclpy's serializer pads buffers, which ``rosbags`` rejects).
"""
from __future__ import annotations

import fcntl
import io
import json
import os
import re
import shutil
import struct
import sys
import tempfile
import time
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

import yaml
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import CompressionType
from mcap.writer import MCAP0_MAGIC
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as _McapRos2Writer

from bipgait_ros.export.ros_convention import (
    RosPeriod,
    joint_state_msg,
    joint_trajectory_msg,
    odometry_msg,
    sample,
    stream_times,
    wrench_msg,
)
from bipgait_ros.export.scene import Scene, marker_stride, robot_description_msg
from bipgait_ros.model.robot import RobotParams

DEFAULT_NAMESPACE = "/bipgait"
DEFAULT_RATE_HZ = 200.0
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
SEPARATOR = "=" * 80

# topic suffix -> message type, in the order the bag lists them.
TOPIC_TYPES = {
    "joint_states": "sensor_msgs/msg/JointState",
    "l_foot_wrench": "geometry_msgs/msg/WrenchStamped",
    "r_foot_wrench": "geometry_msgs/msg/WrenchStamped",
    "base_odom": "nav_msgs/msg/Odometry",
    "trajectory": "trajectory_msgs/msg/JointTrajectory",
    "robot_description": "std_msgs/msg/String",
    "markers": "visualization_msgs/msg/MarkerArray",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}
STREAM_TOPICS = ("joint_states", "l_foot_wrench", "r_foot_wrench", "base_odom")
SCENE_TOPICS = ("/tf", "markers")
"""Streamed too: /tf with every sample, markers with every scene.marker_stride-th."""
LATCHED_TOPICS = ("trajectory", "robot_description", "/tf_static")

# RMW_DURATION_INFINITE as rosbag2 (Jazzy) records it for the default QoS durations.
_INFINITE = {"sec": 9223372036, "nsec": 854775807}

_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
_BAG_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")


class BagMessage(NamedTuple):
    """One message of a bag: topic, log time (ns since the epoch), decoded message
    (a ``types.SimpleNamespace`` tree from mcap_ros2, fields as in the .msg)."""

    topic: str
    log_time_ns: int
    msg: object


# --------------------------------------------------------------------------- QoS
def qos_profile(*, durability: str = "volatile", depth: int = 10,
                reliability: str = "reliable") -> dict:
    """One offered QoS profile in rosbag2's version-9 form (string policies)."""
    return {
        "history": "keep_last",
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(_INFINITE),
        "lifespan": dict(_INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


STREAM_QOS = qos_profile(durability="volatile", depth=10)
LATCHED_QOS = qos_profile(durability="transient_local", depth=1)


def topic_qos(suffix: str) -> dict:
    """The QoS the node offers on topic ``suffix`` (recorded as offered_qos_profiles)."""
    return dict(LATCHED_QOS if suffix in LATCHED_TOPICS else STREAM_QOS)


# --------------------------------------------------------------------------- .msg files
def interface_prefixes() -> list[Path]:
    """Install prefixes searched for ``share/<pkg>/msg/*.msg``: AMENT_PREFIX_PATH entries,
    then sys.prefix (the venv the ROS wheels are installed in)."""
    seen, out = set(), []
    for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]:
        if entry and entry not in seen:
            seen.add(entry)
            out.append(Path(entry))
    return out


def _split_type(type_name: str) -> tuple[str, str]:
    """'pkg/msg/Name' or 'pkg/Name' -> ('pkg', 'Name')."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f"not a ROS message type name: {type_name!r}")


def find_msg_file(type_name: str, suffix: str = ".msg") -> Path:
    """Path of the installed ``.msg`` (or ``.json``) file of a message type."""
    pkg, name = _split_type(type_name)
    tried = []
    for prefix in interface_prefixes():
        path = prefix / "share" / pkg / "msg" / (name + suffix)
        if path.is_file():
            return path
        tried.append(str(path))
    raise FileNotFoundError(
        f"message definition for {pkg}/msg/{name} not found; install its interface "
        f"package (e.g. ros-jazzy-common-interfaces) or set AMENT_PREFIX_PATH. Tried: "
        + ", ".join(tried)
    )


@lru_cache(maxsize=None)
def _msg_text(pkg: str, name: str) -> str:
    return find_msg_file(f"{pkg}/{name}").read_text(encoding="utf-8")


def msg_dependencies(text: str, pkg: str) -> list[str]:
    """Nested message types of a .msg text, as 'pkg/Name', in order of appearance."""
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        token = line.split()[0]
        base = re.match(r"[A-Za-z0-9_/]+", token)
        if base is None:
            continue
        ftype = base.group(0)
        if ftype in _PRIMITIVES:
            continue
        if "/" in ftype:
            dpkg, dname = _split_type(ftype)
        else:
            dpkg, dname = pkg, ftype
        dep = f"{dpkg}/{dname}"
        if dep not in deps:
            deps.append(dep)
    return deps


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The full ros2msg schema text of a type, as rosbag2 stores it in MCAP (see the
    module docstring): the .msg, then every nested type once, depth first."""
    pkg, name = _split_type(type_name)
    seen: set[str] = set()

    def expand(dpkg: str, dname: str) -> str:
        text = _msg_text(dpkg, dname)
        out = text
        for dep in msg_dependencies(text, dpkg):
            if dep in seen:
                continue
            seen.add(dep)
            out += "\n" + SEPARATOR + "\nMSG: " + dep + "\n" + expand(*dep.split("/"))
        return out

    return expand(pkg, name)


@lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """RIHS01 type hash from the interface package's .json, or '' if not installed."""
    pkg, name = _split_type(type_name)
    try:
        data = json.loads(find_msg_file(type_name, ".json").read_text(encoding="utf-8"))
    except (FileNotFoundError, ValueError):
        return ""
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == f"{pkg}/msg/{name}":
            return str(entry.get("hash_string", ""))
    return ""


# --------------------------------------------------------------------------- names
def validate_bag_name(name: str) -> str:
    """Accept only a plain identifier: letters, digits, '_', '-', '.', starting with a
    letter or digit, no '..', at most 128 characters. Raise ValueError otherwise."""
    if not isinstance(name, str) or not _BAG_NAME.fullmatch(name) or ".." in name:
        raise ValueError(
            f"invalid bag name {name!r}: use 1-128 characters from [A-Za-z0-9_.-], "
            "starting with a letter or digit, without '..' or path separators"
        )
    return name


def topic_name(namespace: str, suffix: str) -> str:
    """``<namespace>/<suffix>``; an absolute suffix (``/tf``) stays as it is."""
    if suffix.startswith("/"):
        return suffix
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{suffix}"


# --------------------------------------------------------------------------- writing
class _BagWriter(_McapRos2Writer):
    """mcap_ros2's Writer plus channels that carry rosbag2's channel metadata.

    mcap-ros2-support 0.6.0 registers a channel on a topic's first message, without
    metadata; rosbag2 and rosbags need ``offered_qos_profiles`` there. We register the
    channel ourselves through the same underlying mcap writer and hand its id to the
    mcap_ros2 writer's topic map (its attributes ``_writer`` and ``_channel_ids``).
    """

    def register_topic(self, topic: str, schema, metadata: dict) -> int:
        if not hasattr(self, "_writer") or not isinstance(getattr(self, "_channel_ids", None), dict):
            raise RuntimeError("unsupported mcap_ros2 Writer internals; pin mcap-ros2-support 0.6.0")
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=schema.id, metadata=metadata
        )
        self._channel_ids[topic] = channel_id
        return channel_id


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _metadata(name: str, topics: list[dict], counts: dict, t_first: int, t_last: int,
              custom_data: dict) -> dict:
    file_name = f"{name}_0.mcap"
    total = sum(counts.values())
    duration = max(0, t_last - t_first)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": t_first},
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": tp["name"],
                    "type": tp["type"],
                    "serialization_format": "cdr",
                    "offered_qos_profiles": [tp["qos"]],
                    "type_description_hash": tp["hash"],
                },
                "message_count": counts[tp["name"]],
            }
            for tp in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": t_first},
                "duration": {"nanoseconds": duration},
                "message_count": total,
            }
        ],
        "custom_data": {str(k): str(v) for k, v in custom_data.items()},
        "ros_distro": ROS_DISTRO,
    }


def _dump_yaml(data) -> str:
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=False)


class BagWriter:
    """A rosbag2 MCAP bag written as its samples come: ``<parent_dir>/<name>`` once
    :meth:`close` d, until then a hidden, flock'ed ``.partial`` directory beside it
    (:func:`remove_abandoned_bags` leaves it alone while its writer lives and removes it
    after; a writer killed mid-bag leaves an MCAP that :func:`recover_bag` reads).

    Opening writes the latched topics (``trajectory_msg`` if given, robot_description,
    /tf_static) at ``start_time_ns``; :meth:`write_samples` appends stream samples (joint
    states, foot wrenches, odometry, /tf, every ``marker_stride``-th markers);
    :meth:`close` writes the metadata (counts, times, ``custom_data``) and moves the bag
    into place, :meth:`abort` removes it. One bag's messages in stamp order, one writer
    thread.
    """

    def __init__(self, parent_dir: str | os.PathLike, name: str, *, robot: RobotParams, rate_hz: float,
                 start_time_ns: int, namespace: str = DEFAULT_NAMESPACE, compress: bool = False,
                 trajectory_msg: dict | None = None):
        self.parent, self.name = Path(parent_dir), validate_bag_name(name)
        if not self.parent.is_dir():
            raise FileNotFoundError(f"bag parent directory {self.parent} does not exist")
        _check_free(self.parent / name)
        self.start_time_ns = int(start_time_ns)
        if self.start_time_ns < 0:
            raise ValueError("start_time_ns must be >= 0")
        self.scene = Scene(robot)
        self.topics = [
            {"suffix": s, "name": topic_name(namespace, s), "type": TOPIC_TYPES[s],
             "qos": topic_qos(s), "hash": type_description_hash(TOPIC_TYPES[s])}
            for s in TOPIC_TYPES
        ]
        self._by_suffix = {tp["suffix"]: tp for tp in self.topics}
        self.counts = {tp["name"]: 0 for tp in self.topics}
        self.stride = marker_stride(rate_hz)
        self.samples = 0
        self.t_first = self.t_last = self.start_time_ns
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=PARTIAL_SUFFIX, dir=self.parent))
        self._lock = _hold(self._tmp)
        self._file = None
        try:
            self._file = open(self._tmp / f"{name}_0.mcap", "wb")
            self._writer = _BagWriter(self._file,
                                      compression=CompressionType.ZSTD if compress else CompressionType.NONE)
            self._schemas = {}
            for tp in self.topics:
                if tp["type"] not in self._schemas:
                    self._schemas[tp["type"]] = self._writer.register_msgdef(tp["type"],
                                                                             message_definition(tp["type"]))
                self._writer.register_topic(tp["name"], self._schemas[tp["type"]],
                                            {"offered_qos_profiles": _dump_yaml([tp["qos"]]),
                                             "topic_type_hash": tp["hash"]})
            if trajectory_msg is not None:
                self.put("trajectory", trajectory_msg, self.start_time_ns)
            self.put("robot_description", robot_description_msg(robot), self.start_time_ns)
            self.put("/tf_static", self.scene.tf_static_msg(self.start_time_ns), self.start_time_ns)
        except BaseException:
            self.abort()
            raise

    def put(self, suffix: str, msg: dict, stamp: int) -> None:
        """One message on topic ``suffix`` (its sequence number: the topic's count)."""
        tp = self._by_suffix[suffix]
        self._writer.write_message(tp["name"], self._schemas[tp["type"]], msg, log_time=stamp,
                                   publish_time=stamp, sequence=self.counts[tp["name"]])
        self.counts[tp["name"]] += 1
        self.t_first, self.t_last = min(self.t_first, stamp), max(self.t_last, stamp)

    def write_samples(self, stream: RosPeriod, stamps) -> None:
        """Samples ``i`` of ``stream`` (a RosPeriod on the sample times) stamped ``stamps[i]``."""
        for i, stamp in enumerate(stamps):
            self.put("joint_states", joint_state_msg(stream, i, stamp), stamp)
            self.put("l_foot_wrench", wrench_msg(stream, i, stamp, "l"), stamp)
            self.put("r_foot_wrench", wrench_msg(stream, i, stamp, "r"), stamp)
            self.put("base_odom", odometry_msg(stream, i, stamp), stamp)
            self.put("/tf", self.scene.tf_msg(stream, i, stamp), stamp)
            if self.samples % self.stride == 0:
                self.put("markers", self.scene.markers_msg(stream, i, stamp), stamp)
            self.samples += 1

    def close(self, custom_data: dict | None = None, name: str | None = None) -> Path:
        """Finish the bag, under ``name`` (default the name it was opened with); its path."""
        name = validate_bag_name(name) if name is not None else self.name
        try:
            meta = _metadata(name, self.topics, self.counts, self.t_first, self.t_last, custom_data or {})
            self._writer.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(meta)})
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            if name != self.name:
                os.rename(self._tmp / f"{self.name}_0.mcap", self._tmp / f"{name}_0.mcap")
            _move_into_place(self._tmp, self.parent / name, meta)
        except BaseException:
            self.abort()
            raise
        finally:
            os.close(self._lock)
        return self.parent / name

    def abort(self) -> None:
        """Remove the unfinished bag."""
        if self._file is not None and not self._file.closed:
            self._file.close()
        shutil.rmtree(self._tmp, ignore_errors=True)


def write_gait_bag(
    period: RosPeriod,
    parent_dir: str | os.PathLike,
    name: str,
    *,
    rate_hz: float = DEFAULT_RATE_HZ,
    start_time_ns: int | None = None,
    n_periods: int = 1,
    namespace: str = DEFAULT_NAMESPACE,
    custom_data: dict | None = None,
    compress: bool = False,
    trajectory: RosPeriod | None = None,
    robot: RobotParams | None = None,
    loop: bool = True,
) -> Path:
    """Record ``n_periods`` periods of the gait, streamed at ``rate_hz``, as a rosbag2 bag
    ``<parent_dir>/<name>`` and return its path.

    ``start_time_ns``: stamp of the first sample (ns since the epoch; default now).
    Stream samples are interpolated from ``period`` (:func:`ros_convention.sample`,
    linear) with the base x advancing 2 step lengths per period. ``custom_data``
    (string -> string) goes into metadata.yaml's ``custom_data`` after the gait's own
    entries. ``compress`` uses zstd MCAP chunks (default: uncompressed, rosbag2's
    default). ``trajectory``: the period the one ``trajectory`` message carries, one
    point per sample (default ``period`` itself; the server passes
    :func:`ros_convention.trajectory_period`, the same as its answers' trajectory).
    ``robot``: the robot drawn by robot_description, TF and markers (default the
    period's own, ``period.robot``).
    ``loop=False`` for a walk (:func:`ros_convention.ros_period_from_walk`): one pass,
    both ends included, no repetition.
    Raises ValueError for a bad name or arguments, FileExistsError when the
    bag exists already; leaves nothing behind on failure.
    """
    robot = robot if robot is not None else period.robot
    if robot is None:
        raise ValueError("the period carries no robot (make it with ros_period_from_cycle) "
                         "and none was given: robot_description, TF and markers need it")
    start_time_ns = time.time_ns() if start_time_ns is None else int(start_time_ns)
    times = stream_times(period, rate_hz, n_periods, include_end=not loop)
    stream = sample(period, times, loop=loop)
    stamps = [start_time_ns + int(round(float(t) * 1e9)) for t in times]
    bag = BagWriter(parent_dir, name, robot=robot, rate_hz=rate_hz, start_time_ns=start_time_ns,
                    namespace=namespace, compress=compress,
                    trajectory_msg=joint_trajectory_msg(trajectory if trajectory is not None else period,
                                                        stamp_ns=start_time_ns))
    try:
        bag.write_samples(stream, stamps)
    except BaseException:
        bag.abort()
        raise
    return bag.close({
        "bipgait.generator": "bipgait_ros.export.bag",
        "bipgait.speed_m_s": repr(period.speed),
        "bipgait.step_length_m": repr(period.step_length),
        "bipgait.step_time_s": repr(period.step_time),
        "bipgait.stream_rate_hz": repr(float(rate_hz)),
        "bipgait.n_periods": str(int(n_periods)),
        **(custom_data or {}),
    })


@contextmanager
def _bag_dir(parent: Path, name: str, meta: dict):
    """Build the bag ``parent/name`` atomically: yields a hidden temporary directory
    (flock'ed, so :func:`remove_abandoned_bags` leaves a live writer alone) for the
    MCAP file; then writes metadata.yaml, fsyncs and renames it into place. On any
    failure the temporary directory is removed and nothing exists under the name."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=PARTIAL_SUFFIX, dir=parent))
    lock = _hold(tmp)
    try:
        yield tmp
        _move_into_place(tmp, parent / name, meta)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        os.close(lock)


def _check_free(final: Path) -> None:
    if final.exists() or final.is_symlink():
        raise FileExistsError(f"bag {final} exists already; not overwriting")


def _move_into_place(tmp: Path, final: Path, meta: dict) -> None:
    """Write ``tmp``'s metadata.yaml, fsync, rename it to ``final`` (atomic)."""
    with open(tmp / "metadata.yaml", "w", encoding="utf-8") as f:
        f.write(_dump_yaml({"rosbag2_bagfile_information": meta}))
        f.flush()
        os.fsync(f.fileno())
    os.chmod(tmp, 0o755)
    _fsync_path(tmp)
    if final.exists() or final.is_symlink():
        raise FileExistsError(f"bag {final} appeared while writing; not overwriting")
    os.rename(tmp, final)
    _fsync_path(final.parent)


# --------------------------------------------------------------------------- left-overs
PARTIAL_SUFFIX = ".partial"


def _hold(path: Path) -> int:
    """An fd holding an exclusive flock on ``path`` (file or directory) until closed;
    the kernel drops it when the holder dies, even by SIGKILL."""
    fd = os.open(path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def held(path: Path) -> bool:
    """Whether a live process holds ``path``'s flock (see :func:`_hold`)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def remove_abandoned(directory, pattern: str) -> list[Path]:
    """Remove the temporary files or directories matching ``pattern`` in ``directory``
    that no live writer holds (left by a writer that was killed); returns them."""
    removed = []
    try:
        candidates = sorted(Path(directory).glob(pattern))
    except OSError:
        return removed
    for path in candidates:
        if held(path):
            continue
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        except OSError:
            continue
        removed.append(path)
    return removed


def remove_abandoned_bags(parent) -> list[Path]:
    """Half-written bags (``.<name>.*.partial``) of writers that died, in ``parent``."""
    return remove_abandoned(parent, f".*{PARTIAL_SUFFIX}")


# --------------------------------------------------------------------------- reading
class BagError(ValueError):
    """A bag that cannot be read as whole; ``str()`` is one line naming the file and
    what is wrong with it."""


def bag_files(path: str | os.PathLike) -> list[Path]:
    """The MCAP files of a bag directory (from its metadata.yaml) or a bare .mcap file.

    Raises :class:`BagError` for a metadata.yaml that is not rosbag2 metadata or names
    no readable MCAP file, FileNotFoundError for a path that is not a bag."""
    path = Path(path)
    if path.is_dir():
        meta_path = path / "metadata.yaml"
        if not meta_path.is_file():
            raise FileNotFoundError(f"{path} is not a rosbag2 bag: no metadata.yaml")
        info = _bag_info(meta_path)
        files = []
        for rel in info["relative_file_paths"]:
            if not isinstance(rel, str) or Path(rel).name != rel or rel in (".", ".."):
                raise BagError(f"{meta_path}: relative_file_paths holds {rel!r}, not a file "
                               "name in the bag directory")
            file_path = path / rel
            if not file_path.is_file():
                raise BagError(f"{meta_path}: names {rel}, which is not in {path}")
            files.append(file_path)
        return files
    if path.suffix == ".mcap" and path.is_file():
        return [path]
    raise FileNotFoundError(f"{path} is neither a rosbag2 directory nor an .mcap file")


def _bag_info(meta_path: Path) -> dict:
    """The ``rosbag2_bagfile_information`` of a metadata.yaml, checked for what we read."""
    try:
        data = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        what = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BagError(f"{meta_path}: not readable YAML ({what})") from None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{meta_path}: not rosbag2 metadata (no rosbag2_bagfile_information)")
    if info.get("storage_identifier") != "mcap":
        raise BagError(f"{meta_path}: storage {info.get('storage_identifier')!r} is not mcap")
    files = info.get("relative_file_paths")
    if not isinstance(files, list) or not files:
        raise BagError(f"{meta_path}: relative_file_paths is missing or empty")
    count = info.get("message_count")
    if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 0):
        raise BagError(f"{meta_path}: message_count {count!r} is not a count")
    return info


def _scan_mcap(file_path: Path):
    """(records read in order, error or None): every record up to the first damage,
    the records of whole chunks CRC-checked and those of an uncompressed chunk cut
    short as far as they are whole. A clean file ends with its footer and magic."""
    try:
        data = Path(file_path).read_bytes()
    except OSError as exc:
        return [], exc
    if data[:len(MCAP0_MAGIC)] != MCAP0_MAGIC:
        return [], BagError("not an MCAP file (no MCAP magic at the start)")
    records, cut = _walk(data, len(MCAP0_MAGIC), whole=_read_record)
    if isinstance(cut, Exception):
        return records, cut
    if cut is not None:
        opcode, start = cut
        if opcode == Opcode.CHUNK:
            records += _partial_chunk(data[start + 9:])
        return records, EOFError(f"cut short in a record at byte {start} of {len(data)}")
    if not (records and isinstance(records[-1], Footer)):
        return records, EOFError("no footer")
    return records, None


def _walk(buf: bytes, pos: int, whole):
    """Parse the records of ``buf`` from ``pos`` until a footer, the end, or a record
    cut short: (records, None | (opcode, offset) of the cut record | the error)."""
    records = []
    while pos < len(buf):
        if pos + 9 > len(buf):
            return records, (None, pos)
        opcode, length = buf[pos], int.from_bytes(buf[pos + 1:pos + 9], "little")
        end = pos + 9 + length
        if end > len(buf):
            return records, (opcode, pos)
        try:
            got = whole(buf[pos:end])
        except (McapError, CRCValidationError, struct.error, ValueError, EOFError) as exc:
            return records, exc
        records += got
        pos = end
        if opcode == Opcode.FOOTER:
            if buf[pos:pos + len(MCAP0_MAGIC)] != MCAP0_MAGIC:
                return records, EOFError("no MCAP magic after the footer")
            break
    return records, None


def _read_record(raw: bytes) -> list:
    """The record in ``raw`` (a chunk: its records, CRC-checked)."""
    out = []
    try:
        for record in StreamReader(io.BytesIO(raw), skip_magic=True, validate_crcs=True).records:
            out.append(record)
    except EndOfFile:
        pass
    return out


def _partial_chunk(body: bytes) -> list:
    """The whole records at the start of an uncompressed chunk cut short."""
    try:
        comp_len = int.from_bytes(body[28:32], "little")
        compression = body[32:32 + comp_len].decode()
        start = 32 + comp_len + 8
    except (UnicodeDecodeError, IndexError):
        return []
    if compression or len(body) < start:
        return []  # a compressed chunk cut short cannot be decoded
    records, _ = _walk(body[start:], 0, whole=_read_record)
    return records


def _describe(error) -> str:
    if isinstance(error, EOFError):
        return f"truncated ({error})"
    if isinstance(error, BagError):
        return str(error)
    return f"damaged ({type(error).__name__}: {error})"


def check_bag(path: str | os.PathLike) -> int:
    """Read a whole bag (directory or bare .mcap) and return its number of messages;
    raise :class:`BagError` naming the file and the damage if any part of it cannot be
    read (truncated, bad CRC, garbage metadata) or it holds fewer messages than its
    metadata.yaml says. Whatever serves or replays a bag checks it first."""
    path = Path(path)
    files = bag_files(path)
    total = 0
    for file_path in files:
        records, error = _scan_mcap(file_path)
        if error is not None:
            raise BagError(f"{file_path}: {_describe(error)}; `bipgait bag recover {path}` "
                           "writes what is readable")
        total += sum(isinstance(r, Message) for r in records)
    if path.is_dir():
        expected = _bag_info(path / "metadata.yaml").get("message_count")
        if expected is not None and expected != total:
            raise BagError(f"{path / 'metadata.yaml'}: says {expected} messages, the MCAP "
                           f"files hold {total}; `bipgait bag recover {path}` re-indexes it")
    return total


def recover_bag(path: str | os.PathLike, out: str | os.PathLike | None = None) -> tuple[Path, int, str]:
    """Write what is readable of a damaged bag, up to the damage, as a new whole bag
    (re-indexed MCAP, metadata.yaml recounted), like ``mcap recover`` and
    ``ros2 bag reindex``. ``out``: the new bag directory (default ``<bag>_recovered``
    beside it; must not exist). Returns (out, messages kept, what was wrong or '').
    Messages of a chunk cut short are lost with it; the schemas, channels (topic, QoS)
    and the bag's custom_data are kept."""
    path = Path(path)
    if path.is_dir():
        mcaps = sorted(path.glob("*.mcap"))
        try:
            mcaps = bag_files(path)
        except BagError:
            pass  # garbage metadata.yaml: recover the MCAP files themselves
        if not mcaps:
            raise BagError(f"{path}: no .mcap file to recover")
    elif path.suffix == ".mcap" and path.is_file():
        mcaps = [path]
    else:
        raise FileNotFoundError(f"{path} is neither a rosbag2 directory nor an .mcap file")
    base = path if path.is_dir() else path.with_suffix("")
    out = Path(out) if out is not None else base.with_name(base.name + "_recovered")
    validate_bag_name(out.name)
    if out.exists():
        raise FileExistsError(f"{out} exists already; not overwriting")
    schemas, channels, messages, metadata, damage = {}, {}, [], {}, []
    for file_path in mcaps:
        records, error = _scan_mcap(file_path)
        if error is not None:
            damage.append(f"{file_path.name}: {_describe(error)}")
        for r in records:
            if isinstance(r, Schema):
                schemas.setdefault(r.id, r)
            elif isinstance(r, Channel):
                channels.setdefault(r.id, r)
            elif isinstance(r, Message) and r.channel_id in channels:
                messages.append(r)
            elif isinstance(r, Metadata):
                metadata.setdefault(r.name, r.metadata)
    messages.sort(key=lambda m: m.log_time)
    counts = {c.topic: 0 for c in channels.values()}
    for m in messages:
        counts[channels[m.channel_id].topic] += 1
    custom = _old_custom_data(path, metadata)
    topics = [{"name": c.topic, "type": schemas[c.schema_id].name if c.schema_id in schemas else "",
               "qos": (yaml.safe_load(c.metadata.get("offered_qos_profiles", "") or "[]") or [{}])[0],
               "hash": c.metadata.get("topic_type_hash", "")} for c in channels.values()]
    t_first = messages[0].log_time if messages else 0
    t_last = messages[-1].log_time if messages else 0
    meta = _metadata(out.name, topics, counts, t_first, t_last, custom)
    with _bag_dir(out.parent, out.name, meta) as tmp:
        with open(tmp / f"{out.name}_0.mcap", "wb") as f:
            writer = McapWriter(f, compression=CompressionType.NONE)
            writer.start(profile="ros2", library="bipgait_ros.export.bag recover")
            schema_ids = {sid: writer.register_schema(sc.name, sc.encoding, sc.data)
                          for sid, sc in schemas.items()}
            channel_ids = {cid: writer.register_channel(ch.topic, ch.message_encoding,
                                                        schema_ids.get(ch.schema_id, 0), ch.metadata)
                           for cid, ch in channels.items()}
            for m in messages:
                writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time,
                                   m.sequence)
            writer.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(meta)})
            writer.finish()
            f.flush()
            os.fsync(f.fileno())
    return out, len(messages), "; ".join(damage)


def _old_custom_data(path: Path, metadata: dict) -> dict:
    """custom_data of the damaged bag: from its metadata.yaml, else from the copy in
    its MCAP's ``rosbag2`` metadata record; {} if neither reads."""
    sources = []
    if path.is_dir():
        try:
            sources.append(_bag_info(path / "metadata.yaml"))
        except (BagError, OSError):
            pass
    try:
        sources.append(yaml.safe_load(metadata.get("rosbag2", {}).get("serialized_metadata", "")))
    except yaml.YAMLError:
        pass
    for info in sources:
        if isinstance(info, dict) and isinstance(info.get("custom_data"), dict):
            return {str(k): str(v) for k, v in info["custom_data"].items()}
    return {}


def read_bag(path: str | os.PathLike, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Yield every message of a bag (directory or bare .mcap) in log-time order as
    :class:`BagMessage` (topic, log_time_ns, decoded message), decoded by mcap_ros2 from
    the schemas stored in the bag. ``topics`` restricts to those topic names."""
    wanted = None if topics is None else set(topics)
    for file_path in bag_files(path):
        with open(file_path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=None if wanted is None else sorted(wanted), log_time_order=True
            ):
                yield BagMessage(channel.topic, int(message.log_time), decoded)


__all__ = [
    "BagMessage", "DEFAULT_NAMESPACE", "DEFAULT_RATE_HZ", "TOPIC_TYPES", "STREAM_TOPICS", "SCENE_TOPICS",
    "LATCHED_TOPICS", "STREAM_QOS", "LATCHED_QOS", "qos_profile", "topic_qos",
    "interface_prefixes", "find_msg_file", "msg_dependencies", "message_definition",
    "type_description_hash", "validate_bag_name", "topic_name", "write_gait_bag",
    "bag_files", "read_bag", "BagError", "check_bag", "recover_bag", "held",
    "remove_abandoned", "remove_abandoned_bags", "PARTIAL_SUFFIX",
]
