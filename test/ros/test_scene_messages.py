"""The streamer's TF and marker messages (SceneMessages, updated in place) carry exactly
what export/scene.py's builders give for the same sample (equal messages: rclpy's CDR
leaves alignment padding uninitialised, so bytes are no test), over more than one looped
period, TF at every tick, markers at the bags' stride. No node, no DDS."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "export"))


@pytest.mark.parametrize("rate_hz", [200.0, 333.0])
def test_in_place_tf_and_markers_equal_the_builders(rate_hz):
    from synthetic_gait import make_cycle
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray

    from bipgait_ros.export import ros_convention as rc
    from bipgait_ros.export.scene import marker_stride
    from bipgait_ros.ros.scene_messages import SceneMessages, latched

    period = rc.ros_period_from_cycle(make_cycle())
    msgs = SceneMessages(period, rate_hz)
    assert msgs.stride == marker_stride(rate_hz)
    start_ns = 1_700_000_000_123_456_789
    ks = np.arange(0, int(2.5 * period.period * rate_hz), 3)
    batch = rc.sample(period, ks / rate_hz, loop=True)
    msgs.load(batch)
    published = {"/tf": 0, "markers": 0}
    for i, k in enumerate(ks):
        stamp = start_ns + int(round(float(batch.t[i]) * 1e9))
        for suffix, got in msgs.tick(int(k), i, stamp):
            published[suffix] += 1
            if suffix == "/tf":
                want = rc.fill_message(TFMessage(), msgs.scene.tf_msg(batch, i, stamp))
            else:
                want = rc.fill_message(MarkerArray(), msgs.scene.markers_msg(batch, i, stamp))
            assert got == want, (suffix, k)
    assert published["/tf"] == len(ks)
    assert published["markers"] == sum(1 for k in ks if k % msgs.stride == 0) > 3
    fixed = latched(period.robot)
    assert "<robot name=\"BIP\">" in fixed["robot_description"].data
    assert len(fixed["/tf_static"].transforms) == 6
