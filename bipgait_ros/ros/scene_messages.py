"""The TF and marker messages of a stream, as the streamer publishes them.

Like the streamer's ``StreamMessages``: built ONCE per stream by the export builders
(:class:`bipgait_ros.export.scene.Scene`), then updated in place per tick, so that the
stream carries the builders' (the bags') values without building messages at the
stream rate:

* ``/tf`` every tick: the base transform (translation, pitch) and the six joint
  pitches are copied from the sample (a few microseconds);
* ``~/markers`` every :func:`~bipgait_ros.export.scene.marker_stride` ticks (about
  :data:`~bipgait_ros.export.scene.MARKER_RATE_HZ`), the ticks the bags record them at:
  the builder's content copied into the message built once;
* ``~/robot_description`` and ``/tf_static``: latched once (:meth:`latched`).
"""
from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from bipgait_ros.export import ros_convention as rc
from bipgait_ros.export.scene import Scene, marker_stride, robot_description_msg

TYPES = {"robot_description": String, "markers": MarkerArray, "/tf": TFMessage,
         "/tf_static": TFMessage}
"""Topic suffix (absolute for tf2's topics) -> message class."""


def latched(robot) -> dict:
    """``robot_description`` and ``/tf_static`` messages of ``robot`` (stamp 0: static)."""
    scene = Scene(robot)
    return {"robot_description": rc.fill_message(String(), robot_description_msg(robot)),
            "/tf_static": rc.fill_message(TFMessage(), scene.tf_static_msg(0))}


class SceneMessages:
    """``/tf`` and ``~/markers`` of one stream of ``period`` at ``rate_hz``."""

    def __init__(self, period, rate_hz: float):
        self.scene = Scene(period.robot)
        self.stride = marker_stride(rate_hz)
        first = rc.sample(period, [0.0], loop=True)
        self.tf = rc.fill_message(TFMessage(), self.scene.tf_msg(first, 0, 0))
        self.markers = rc.fill_message(MarkerArray(), self.scene.markers_msg(first, 0, 0))
        self.stamp = Time()
        for tf in self.tf.transforms:
            tf.header.stamp = self.stamp
        base, *joints = self.tf.transforms
        self._base_t, self._base_r = base.transform.translation, base.transform.rotation
        index = {name: k for k, name in enumerate(period.joint_names)}
        self._joints = [(index[j.name], tf.transform.rotation)
                        for j, tf in zip(self.scene.moving, joints)]
        self._batch = None
        self._rows = None

    def load(self, batch) -> None:
        """Take a sampled batch (a RosPeriod from ``rc.sample``), as StreamMessages does."""
        self._batch = batch
        self._rows = (batch.base_pose.tolist(), batch.position.tolist())

    def set_tf(self, i: int, stamp_ns: int) -> TFMessage:
        """``/tf`` of sample i of the loaded batch: :meth:`Scene.tf_msg`'s values."""
        poses, positions = self._rows
        st = self.stamp
        st.sec, st.nanosec = divmod(stamp_ns, 1_000_000_000)
        x, z, pitch = poses[i]
        t, r = self._base_t, self._base_r
        t.x, t.z = x, z
        r.y, r.w = math.sin(0.5 * pitch), math.cos(0.5 * pitch)
        row = positions[i]
        for k, rot in self._joints:
            angle = row[k]
            rot.y, rot.w = math.sin(0.5 * angle), math.cos(0.5 * angle)
        return self.tf

    def set_markers(self, i: int, stamp_ns: int) -> MarkerArray:
        """``~/markers`` of sample i: :meth:`Scene.markers_msg` copied into the message."""
        content = self.scene.markers_msg(self._batch, i, stamp_ns)["markers"]
        stamp = rc.time_msg(stamp_ns)
        for marker, data in zip(self.markers.markers, content):
            marker.header.stamp.sec, marker.header.stamp.nanosec = stamp["sec"], stamp["nanosec"]
            marker.action = data["action"]
            pos = marker.pose.position
            p = data["pose"]["position"]
            pos.x, pos.y, pos.z = p["x"], p["y"], p["z"]
            s = data["scale"]
            marker.scale.x, marker.scale.y, marker.scale.z = s["x"], s["y"], s["z"]
            points = data["points"]
            if len(marker.points) != len(points):
                marker.points = [Point() for _ in points]
            for point, q in zip(marker.points, points):
                point.x, point.y, point.z = q["x"], q["y"], q["z"]
        return self.markers

    def tick(self, k: int, i: int, stamp_ns: int):
        """(suffix, message) pairs to publish for stream sample k (sample i of the batch)."""
        out = [("/tf", self.set_tf(i, stamp_ns))]
        if k % self.stride == 0:
            out.append(("markers", self.set_markers(i, stamp_ns)))
        return out
