"""Foxglove reads the bags: every message decoded by Foxglove's own TypeScript libraries
(@mcap/core, @foxglove/rosmsg, @foxglove/rosmsg2-serialization, pinned in
tools/foxglove/package-lock.json and installed by scripts/setup.sh with npm ci), run by
Node.js; the TF tree, the markers and the URDF are what a 3D panel needs."""
from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from bipgait_ros.export import bag as bagmod
from bipgait_ros.export.scene import MARKER_NAMESPACES, MARKERS_PER_MESSAGE, marker_stride
from bipgait_ros.export.urdf import robot_tree, urdf_xml

REPO = Path(__file__).resolve().parents[2]
TOOL = REPO / "tools" / "foxglove"
NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None, reason="Node.js is not installed")


@pytest.fixture(scope="module")
def foxglove_summary(period, tmp_path_factory):
    if not (TOOL / "node_modules" / "@mcap" / "core").is_dir():
        pytest.fail("tools/foxglove/node_modules is missing: run scripts/setup.sh (npm ci)")
    path = bagmod.write_gait_bag(period, tmp_path_factory.mktemp("fox"), "fox", rate_hz=100.0,
                                 start_time_ns=1_800_000_000_000_000_000, n_periods=2)
    done = subprocess.run([NODE, str(TOOL / "read_bag.mjs"), str(path / "fox_0.mcap")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return json.loads(done.stdout), meta


def test_every_message_decodes(foxglove_summary):
    summary, meta = foxglove_summary
    expected = {t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], t["message_count"])
                for t in meta["topics_with_message_count"]}
    assert set(summary["topics"]) == set(expected) == set(
        bagmod.topic_name(bagmod.DEFAULT_NAMESPACE, s) for s in bagmod.TOPIC_TYPES)
    for name, entry in summary["topics"].items():
        assert (entry["type"], entry["count"]) == expected[name], name
        assert entry["errors"] == 0 and entry["trailing"] == 0, name
        (qos,) = yaml.safe_load(entry["qos"])
        latched = name.rsplit("/", 1)[-1] in {s.lstrip("/") for s in bagmod.LATCHED_TOPICS}
        assert qos["durability"] == ("transient_local" if latched else "volatile"), name


def test_tf_tree_markers_and_urdf(foxglove_summary, period):
    summary, _ = foxglove_summary
    parents = {**summary["tf_static"], **summary["tf"]}
    assert not set(summary["tf_static"]) & set(summary["tf"])
    assert set(parents) | {"odom"} == set(robot_tree(period.robot).frames)
    for frame in parents:
        seen = [frame]
        while seen[-1] != "odom":
            seen.append(parents[seen[-1]])
            assert len(seen) < 10, seen
    n_stream = summary["topics"]["/tf"]["count"]
    assert summary["marker_counts"] == {"min": MARKERS_PER_MESSAGE, "max": MARKERS_PER_MESSAGE,
                                        "n": -(-n_stream // marker_stride(100.0))}
    assert summary["marker_namespaces"] == sorted(MARKER_NAMESPACES)
    assert summary["base_from_tf"] == summary["base_from_odom"]
    assert len(summary["base_from_tf"]) == n_stream
    assert summary["robot_description_sha256"] == hashlib.sha256(
        urdf_xml(period.robot).encode()).hexdigest()
    js = summary["first_joint_state"]
    assert js["position"] == pytest.approx(list(period.position[0]), abs=1e-12)


def test_the_layout_file_names_topics_the_bags_have():
    """docs/foxglove/bipgait_layout.json: a Foxglove layout whose panels read topics that
    every bag (and the node) carries; its 3D panel loads the URDF from the topic."""
    layout = json.loads((REPO / "docs" / "foxglove" / "bipgait_layout.json").read_text())
    topics = {bagmod.topic_name(bagmod.DEFAULT_NAMESPACE, s) for s in bagmod.TOPIC_TYPES}
    used = set()
    for panel_id, config in layout["configById"].items():
        for path in config.get("paths", []):
            used.add(path["value"].split(".", 1)[0])
        if "topicPath" in config:
            used.add(config["topicPath"])
        used |= set(config.get("topics", {}))
        for layer in config.get("layers", {}).values():
            if layer.get("sourceType") == "topic":
                used.add(layer["topic"])
                assert layer["layerId"] == "foxglove.Urdf"
    assert used and used <= topics, used - topics
    assert "/bipgait/robot_description" in used and "/bipgait/markers" in used

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    assert sorted(panels(layout["layout"])) == sorted(layout["configById"])
