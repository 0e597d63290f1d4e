"""rosbag2 bags: written by bipgait_ros.export.bag, read back by the independent
``rosbags`` library and by our own mcap_ros2 reader."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability

from bipgait_ros.export import bag as bagmod
from bipgait_ros.export import ros_convention as rc

from synthetic_gait import STEP_LENGTH  # noqa: E402

START_NS = 1_700_000_000_123_456_789
RATE = 200.0
N_PERIODS = 2
NAME = "gait_v1p000_test"
TOPICS = {
    "/bipgait/joint_states": "sensor_msgs/msg/JointState",
    "/bipgait/l_foot_wrench": "geometry_msgs/msg/WrenchStamped",
    "/bipgait/r_foot_wrench": "geometry_msgs/msg/WrenchStamped",
    "/bipgait/base_odom": "nav_msgs/msg/Odometry",
    "/bipgait/trajectory": "trajectory_msgs/msg/JointTrajectory",
    "/bipgait/robot_description": "std_msgs/msg/String",
    "/bipgait/markers": "visualization_msgs/msg/MarkerArray",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}
LATCHED = ("/bipgait/trajectory", "/bipgait/robot_description", "/tf_static")


def expected_count(topic: str, n_stream: int, rate: float = RATE) -> int:
    """One message per stream sample; markers with every marker_stride-th; latched once."""
    from bipgait_ros.export.scene import marker_stride

    if topic in LATCHED:
        return 1
    if topic.endswith("/markers"):
        return -(-n_stream // marker_stride(rate))
    return n_stream


def expected_total(n_stream: int) -> int:
    return sum(expected_count(t, n_stream) for t in TOPICS)


@pytest.fixture(scope="module")
def bag_path(period, tmp_path_factory) -> Path:
    parent = tmp_path_factory.mktemp("bags")
    path = bagmod.write_gait_bag(period, parent, NAME, rate_hz=RATE, start_time_ns=START_NS,
                                 n_periods=N_PERIODS)
    return path


def expected_index(k: int, period) -> tuple[int, int]:
    """(period number, sample index in the period) of stream sample k: 200 Hz on a 1 kHz
    grid of 1000 intervals per period."""
    per_period = period.n_samples - 1
    g = 5 * k
    return g // per_period, g % per_period


def test_layout_and_metadata_yaml(bag_path, period):
    assert bag_path.name == NAME
    assert sorted(p.name for p in bag_path.iterdir()) == sorted(["metadata.yaml", f"{NAME}_0.mcap"])
    # No temporary directory left next to it.
    assert [p.name for p in bag_path.parent.iterdir()] == [NAME]
    info = yaml.safe_load((bag_path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == [f"{NAME}_0.mcap"]
    n_stream = int(N_PERIODS * period.period * RATE)
    assert info["message_count"] == expected_total(n_stream)
    assert info["starting_time"]["nanoseconds_since_epoch"] == START_NS
    last = START_NS + round((n_stream - 1) / RATE * 1e9)
    assert info["duration"]["nanoseconds"] == last - START_NS
    assert info["ros_distro"] == "jazzy"
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {k: v["topic_metadata"]["type"] for k, v in topics.items()} == TOPICS
    for name, t in topics.items():
        md = t["topic_metadata"]
        assert md["serialization_format"] == "cdr"
        assert md["type_description_hash"].startswith("RIHS01_")
        (qos,) = md["offered_qos_profiles"]
        want = "transient_local" if name in LATCHED else "volatile"
        assert qos["durability"] == want and qos["reliability"] == "reliable"
        assert t["message_count"] == expected_count(name, n_stream)
    assert info["files"][0]["message_count"] == info["message_count"]
    assert info["custom_data"]["bipgait.step_length_m"] == repr(STEP_LENGTH)


def test_mcap_profile_schemas_and_channels(bag_path):
    with open(bag_path / f"{NAME}_0.mcap", "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        meta = list(reader.iter_metadata())
    assert header.profile == "ros2"
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == set(TOPICS.values())
    for s in schemas.values():
        assert s.encoding == "ros2msg"
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert schemas[TOPICS[ch.topic]].id == ch.schema_id
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos[0]["durability"] == (
            "transient_local" if ch.topic in LATCHED else "volatile")
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
    # The schema text: the installed .msg, then each nested type once, depth first.
    text = schemas["geometry_msgs/msg/WrenchStamped"].data.decode()
    wrench_msg_file = bagmod.find_msg_file("geometry_msgs/msg/WrenchStamped")
    assert text.startswith(wrench_msg_file.read_text())
    msg_lines = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert msg_lines == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time",
                         "MSG: geometry_msgs/Wrench", "MSG: geometry_msgs/Vector3"]
    assert text.count("=" * 80 + "\nMSG: ") == 4
    assert "=" * 81 not in text
    # The rosbag2 metadata record that Jazzy's MCAP plugin reads the version from.
    (rec,) = [m for m in meta if m.name == "rosbag2"]
    assert yaml.safe_load(rec.metadata["serialized_metadata"])["version"] == 9


def _rosbags_messages(path):
    with AnyReader([Path(path)]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        msgs = [(c.topic, ts, reader.deserialize(raw, c.msgtype))
                for c, ts, raw in reader.messages(connections=reader.connections)]
    return counts, types, qos, msgs


def test_rosbags_reads_topics_counts_stamps_and_values(bag_path, period):
    counts, types, qos, msgs = _rosbags_messages(bag_path)
    n_stream = int(N_PERIODS * period.period * RATE)
    assert types == TOPICS
    assert counts == {t: expected_count(t, n_stream) for t in TOPICS}
    for t in LATCHED:
        assert qos[t][0].durability == QosDurability.TRANSIENT_LOCAL
    assert qos["/bipgait/joint_states"][0].durability == QosDurability.VOLATILE
    assert qos["/tf"][0].durability == QosDurability.VOLATILE
    assert len(msgs) == expected_total(n_stream)

    by_topic: dict[str, list] = {t: [] for t in TOPICS}
    for topic, ts, msg in msgs:
        # Log time = header stamp, for every message (TF and markers: every stamp in it).
        stamps = ([msg.header.stamp] if hasattr(msg, "header") else
                  [tf.header.stamp for tf in getattr(msg, "transforms", [])]
                  + [m.header.stamp for m in getattr(msg, "markers", [])])
        assert stamps or topic == "/bipgait/robot_description"
        for stamp in stamps:
            assert ts == stamp.sec * 1_000_000_000 + stamp.nanosec
        by_topic[topic].append((ts, msg))
    for topic in TOPICS:
        stamps = [ts for ts, _ in by_topic[topic]]
        assert stamps == sorted(stamps)

    for k in (0, 1, 37, 199, 200, 263, n_stream - 1):
        p, j = expected_index(k, period)
        stamp = START_NS + round(k / RATE * 1e9)
        ts, js = by_topic["/bipgait/joint_states"][k]
        assert ts == stamp
        assert list(js.name) == list(rc.JOINT_NAMES)
        assert np.allclose(js.position, period.position[j], atol=1e-12)
        assert np.allclose(js.velocity, period.velocity[j], atol=1e-12)
        assert np.allclose(js.effort, period.effort[j], atol=1e-12)
        _, lw = by_topic["/bipgait/l_foot_wrench"][k]
        _, rw = by_topic["/bipgait/r_foot_wrench"][k]
        assert lw.header.frame_id == "l_sole" and rw.header.frame_id == "r_sole"
        got = [rw.wrench.force.x, rw.wrench.force.y, rw.wrench.force.z,
               rw.wrench.torque.x, rw.wrench.torque.y, rw.wrench.torque.z]
        assert np.allclose(got, period.r_wrench[j], atol=1e-9)
        assert lw.wrench.force.z == pytest.approx(period.l_wrench[j, 2])
        _, od = by_topic["/bipgait/base_odom"][k]
        assert od.header.frame_id == "odom" and od.child_frame_id == "base_link"
        # Base x advances two step lengths per period.
        assert od.pose.pose.position.x == pytest.approx(
            period.base_pose[j, 0] + 2 * STEP_LENGTH * p, abs=1e-12)
        assert od.pose.pose.position.z == pytest.approx(period.base_pose[j, 1], abs=1e-12)
        assert od.pose.pose.orientation.y == pytest.approx(np.sin(period.base_pose[j, 2] / 2))
        assert od.twist.twist.linear.x == pytest.approx(period.base_twist[j, 0])
        assert od.twist.twist.angular.y == pytest.approx(period.base_twist[j, 4])

    ((ts, traj),) = by_topic["/bipgait/trajectory"]
    assert ts == START_NS
    assert list(traj.joint_names) == list(rc.JOINT_NAMES)
    assert len(traj.points) == period.n_samples
    last = traj.points[-1]
    assert (last.time_from_start.sec, last.time_from_start.nanosec) == (1, 0)
    mid = traj.points[400]
    assert np.allclose(mid.positions, period.position[400])
    assert np.allclose(mid.velocities, period.velocity[400])
    assert np.allclose(mid.accelerations, period.acceleration[400])
    assert np.allclose(mid.effort, period.effort[400])


def test_rosbags_reads_the_bare_mcap_too(bag_path, period):
    counts, types, _, msgs = _rosbags_messages(bag_path / f"{NAME}_0.mcap")
    assert types == TOPICS
    assert sum(counts.values()) == len(msgs) == expected_total(int(N_PERIODS * period.period * RATE))


def test_read_bag_returns_the_same_messages(bag_path):
    _, _, _, theirs = _rosbags_messages(bag_path)
    ours = list(bagmod.read_bag(bag_path))
    assert len(ours) == len(theirs)
    assert [(m.topic, m.log_time_ns) for m in ours] == [(t, ts) for t, ts, _ in theirs]
    for m, (_, _, ref) in zip(ours, theirs):
        if m.topic == "/bipgait/joint_states":
            assert list(m.msg.position) == list(ref.position)
            assert list(m.msg.effort) == list(ref.effort)
        elif m.topic.endswith("wrench"):
            assert m.msg.wrench.torque.y == ref.wrench.torque.y
            assert m.msg.header.frame_id == ref.header.frame_id
        elif m.topic.endswith("odom"):
            assert m.msg.pose.pose.position.x == ref.pose.pose.position.x
        elif m.topic in ("/tf", "/tf_static"):
            assert ([t.child_frame_id for t in m.msg.transforms]
                    == [t.child_frame_id for t in ref.transforms])
        elif m.topic.endswith("markers"):
            assert len(m.msg.markers) == len(ref.markers)
        elif m.topic.endswith("robot_description"):
            assert m.msg.data == ref.data
        else:
            assert len(m.msg.points) == len(ref.points)
            assert list(m.msg.points[7].positions) == list(ref.points[7].positions)
    only = list(bagmod.read_bag(bag_path, topics=["/bipgait/trajectory"]))
    assert [m.topic for m in only] == ["/bipgait/trajectory"]


def test_non_divisor_rate_and_namespace(period, tmp_path):
    path = bagmod.write_gait_bag(period, tmp_path, "odd_rate", rate_hz=333.0,
                                 start_time_ns=10, n_periods=1, namespace="/walker")
    counts, types, _, msgs = _rosbags_messages(path)
    n = int(np.ceil(period.period * 333.0 - 1e-6))
    assert counts["/walker/joint_states"] == n
    js = [m for t, _, m in msgs if t == "/walker/joint_states"]
    k = 5
    t_k = k / 333.0
    assert js[k].header.stamp.nanosec == 10 + round(t_k * 1e9)
    expected = [np.interp(t_k, period.t, period.position[:, c]) for c in range(6)]
    assert np.allclose(js[k].position, expected)


@pytest.mark.parametrize("bad", [
    "../evil", "a/b", "/abs", "", ".hidden", "a..b", "..", "x" * 200, "name with space",
    "tab\tname", "nul\0", "ümlaut", None, 42,
])
def test_bad_names_are_refused_and_leave_nothing(period, tmp_path, bad):
    with pytest.raises(ValueError, match="invalid bag name"):
        bagmod.write_gait_bag(period, tmp_path, bad, start_time_ns=0)
    assert list(tmp_path.iterdir()) == []
    assert list(tmp_path.parent.glob("evil*")) == []


def test_failure_mid_write_leaves_no_bag(period, tmp_path, monkeypatch):
    calls = {"n": 0}
    original = bagmod._BagWriter.write_message

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 50:
            raise RuntimeError("disk on fire")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(bagmod._BagWriter, "write_message", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        bagmod.write_gait_bag(period, tmp_path, "broken", start_time_ns=0)
    assert calls["n"] == 50
    assert list(tmp_path.iterdir()) == []          # no bag, no temporary directory


def test_failure_at_rename_leaves_no_bag(period, tmp_path, monkeypatch):
    def failing_rename(src, dst):
        raise OSError("rename refused")

    monkeypatch.setattr(os, "rename", failing_rename)
    with pytest.raises(OSError, match="rename refused"):
        bagmod.write_gait_bag(period, tmp_path, "late_failure", start_time_ns=0)
    assert list(tmp_path.iterdir()) == []


def test_existing_bag_is_not_overwritten(period, tmp_path):
    first = bagmod.write_gait_bag(period, tmp_path, "once", start_time_ns=0, rate_hz=50.0)
    before = {p.name: p.read_bytes() for p in first.iterdir()}
    with pytest.raises(FileExistsError):
        bagmod.write_gait_bag(period, tmp_path, "once", start_time_ns=99, rate_hz=50.0)
    assert {p.name: p.read_bytes() for p in first.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["once"]


def test_missing_msg_file_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match="not found"):
        bagmod.find_msg_file("no_such_pkg/msg/Nothing")


def test_library_layer_does_not_import_rclpy():
    import subprocess
    import sys

    code = ("import sys, bipgait_ros.export, bipgait_ros.export.bag, "
            "bipgait_ros.export.ros_convention; "
            "assert 'rclpy' not in sys.modules, 'rclpy imported'")
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2]) + os.pathsep + env.get(
        "PYTHONPATH", "")
    subprocess.run([sys.executable, "-c", code], check=True, env=env)


def test_bag_shows_the_robot_alone(bag_path, period):
    """robot_description is the period's URDF; /tf_static + /tf compose the whole tree of
    the URDF at every sample, with base_link where the odometry puts it; every markers
    message has the full layout."""
    from bipgait_ros.export.scene import MARKERS_PER_MESSAGE
    from bipgait_ros.export.urdf import robot_tree, urdf_xml

    _, _, _, msgs = _rosbags_messages(bag_path)
    by_topic: dict[str, list] = {}
    for topic, _ts, msg in msgs:
        by_topic.setdefault(topic, []).append(msg)
    (desc,) = by_topic["/bipgait/robot_description"]
    assert desc.data == urdf_xml(period.robot)
    (static,) = by_topic["/tf_static"]
    parents = {t.child_frame_id: t.header.frame_id for t in static.transforms}
    frames = set(robot_tree(period.robot).frames)
    from bipgait_ros.export.scene import marker_stride

    assert len(by_topic["/bipgait/markers"]) == -(-len(by_topic["/tf"]) // marker_stride(RATE))
    for markers in by_topic["/bipgait/markers"]:
        assert len(markers.markers) == MARKERS_PER_MESSAGE
    for tf, odom in zip(by_topic["/tf"], by_topic["/bipgait/base_odom"]):
        tree = dict(parents)
        tree.update({t.child_frame_id: t.header.frame_id for t in tf.transforms})
        assert set(tree) | {"odom"} == frames
        for frame in tree:                       # every frame reaches odom
            seen = frame
            while seen != "odom":
                seen = tree[seen]
        (base,) = [t for t in tf.transforms if t.child_frame_id == "base_link"]
        assert base.transform.translation.x == odom.pose.pose.position.x
        assert base.transform.translation.z == odom.pose.pose.position.z
        assert base.transform.rotation.y == odom.pose.pose.orientation.y
