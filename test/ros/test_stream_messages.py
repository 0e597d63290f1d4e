"""The streamer's prebuilt messages (StreamMessages, updated in place each tick) carry
exactly what the export builders give for the same sample: byte-identical CDR, over
more than one looped period (base x advancing) and at a rate off the cycle's grid.
No node, no DDS: rclpy's serializer only."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "export"))


@pytest.mark.parametrize("rate_hz", [1000.0, 200.0, 333.0])
def test_in_place_messages_equal_the_builders(rate_hz):
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from synthetic_gait import make_cycle

    from bipgait_ros.export import ros_convention as rc
    from bipgait_ros.ros.streamer import StreamMessages

    period = rc.ros_period_from_cycle(make_cycle())
    msgs = StreamMessages(period)
    start_ns = 1_700_000_000_123_456_789
    ks = np.arange(0, int(2.5 * period.period * rate_hz), 7)  # 2.5 periods
    batch = rc.sample(period, ks / rate_hz, loop=True)
    msgs.load(batch)
    for i in range(len(ks)):
        stamp = start_ns + int(round(float(batch.t[i]) * 1e9))
        msgs.set(i, stamp)
        want = (rc.fill_message(JointState(), rc.joint_state_msg(batch, i, stamp)),
                rc.fill_message(WrenchStamped(), rc.wrench_msg(batch, i, stamp, "l")),
                rc.fill_message(WrenchStamped(), rc.wrench_msg(batch, i, stamp, "r")),
                rc.fill_message(Odometry(), rc.odometry_msg(batch, i, stamp)))
        for got, exp in zip(msgs.messages, want):
            assert serialize_message(got) == serialize_message(exp), (i, type(exp).__name__)
    assert msgs.odometry.pose.pose.position.x > 2.0 * period.step_length  # looped
