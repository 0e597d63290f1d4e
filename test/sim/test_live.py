"""LiveTracker (what bipgait_sim runs): samples of a stream drive the same closed loop."""
from __future__ import annotations

import numpy as np

from bipgait_ros.export.ros_convention import ros_period_from_cycle, sample
from bipgait_ros.sim.live import LiveTracker, ReferenceSample


def _samples(period, times):
    s = sample(period, times)
    return [ReferenceSample(t=float(s.t[i]), position=s.position[i], velocity=s.velocity[i],
                            effort=s.effort[i], base_pose=s.base_pose[i],
                            base_twist=s.base_twist[i][[0, 2, 4]],
                            contact=(bool(s.l_contact[i]), bool(s.r_contact[i])))
            for i in range(len(times))]


def test_a_streamed_period_is_tracked_and_a_new_gait_restarts(cycle_04):
    period = ros_period_from_cycle(cycle_04)
    tracker = LiveTracker(cycle_04.robot)
    refs = _samples(period, np.arange(int(period.period * 200)) / 200.0)  # one period, 200 Hz
    states = [tracker.track(r) for r in refs]
    assert tracker.restarts == 1 and tracker.fell_at is None
    assert tracker.steps == (len(refs) - 1) * 10  # 0.5 ms steps between 5 ms samples
    err = max(np.abs(s.position[0] - r.position).max() for s, r in zip(states, refs))
    assert err < 0.15
    assert abs(states[-1].t[0] - refs[-1].t) < 1e-9
    # the soles carry the weight (sole frame, about the sole origin), on average
    fz = np.mean([s.l_wrench[0, 2] + s.r_wrench[0, 2] for s in states[40:]])
    assert abs(fz / cycle_04.robot.weight - 1.0) < 0.1
    # the stream switches to another gait on the same tick grid: a jump, a restart
    mid = _samples(period, [refs[-1].t + 0.005 + 0.3 * period.period])[0]
    jump = ReferenceSample(**{**mid.__dict__, "t": refs[-1].t + 0.005})
    tracker.track(jump)
    assert tracker.restarts == 2
    # a hole in the stream (samples skipped): a restart too
    tracker.track(ReferenceSample(**{**jump.__dict__, "t": jump.t + 0.2}))
    assert tracker.restarts == 3
