"""A growing walk as a stream samples it (no ROS): the walk engine's steps in ROS quantities.

:class:`WalkSampler` is what the streamer plays instead of a looped period when the node
walks (issue 10). Before each batch it asks the engine to commit the steps the batch
needs (``WalkEngine.advance``), then samples each time in the step streamed then: step k
converted by :func:`~bipgait_ros.export.ros_convention.ros_step_period` (legs alternating,
base x advanced by the lengths of the steps before), on the step's own time, linearly
interpolated as :func:`~bipgait_ros.export.ros_convention.sample` does. At a junction
the later step's first sample is used (equal to the earlier step's last, within the
verification tolerances that ``Walk.append`` checked). Stream times are the walk's
times, so stamps (stream start + walk time) increase across every junction and the
odometry is continuous. A repeated cycle (a GetGait stream taken over) converts one
step object once per leg parity, whatever the number of steps.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from bipgait_ros.export import ros_convention as rc


class WalkSampler:
    """Samples of ``engine.walk`` at stream times (``gait.walk_engine.WalkEngine``).

    ``key``: the stream's identity (the streamer compares it); ``trajectory_msg``: a
    latched JointTrajectory or None (a walk latches none: it has no period)."""

    def __init__(self, engine, key=None):
        self.engine = engine
        self.key = key
        self.trajectory_msg = None
        self._parts: dict = {}      # (id(step), parity) -> RosPeriod at x offset 0
        self._offsets: list[float] = []
        self._last = (None, None)   # (step index, phase) of the last sample of the last batch
        self.events: list[int] = []  # batch rows where the step or the phase changes
        self.indices = np.zeros(0, dtype=int)  # walk step index of each row of the last batch

    def _part(self, k: int, step) -> rc.RosPeriod:
        key = (id(step), k % 2)
        if key not in self._parts:
            self._parts[key] = (rc.ros_step_period(step, k), step)  # keep the step alive with its id
        return self._parts[key][0]

    def prepare(self, step) -> None:
        """Convert ``step`` for both legs now (e.g. a cycle to be repeated), not in a batch."""
        self._part(0, step)
        self._part(1, step)

    @property
    def period(self) -> rc.RosPeriod:
        """The first step, in ROS quantities (what the stream's messages are built from)."""
        return self._part(0, self.engine.walk.steps[0])

    def end_time(self) -> float | None:
        """Walk time at which the stream ends: the end of a walk that stops at rest."""
        return self.engine.duration if self.engine.ended else None

    def sample(self, times) -> rc.RosPeriod:
        """The samples at walk times ``times`` (increasing), after committing the steps
        they need; sets :attr:`indices` and :attr:`events`."""
        times = np.asarray(times, dtype=float)
        self.engine.advance(float(times[-1]))
        return self._sample(*self.engine.snapshot(), times)

    def _sample(self, steps, starts, times) -> rc.RosPeriod:
        starts = np.asarray(starts)
        while len(self._offsets) < len(steps):
            k = len(self._offsets)
            self._offsets.append(self._offsets[-1] + steps[k - 1].step_length if k else 0.0)
        ks = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(steps) - 1)
        parts, cuts = [], np.flatnonzero(np.diff(ks)) + 1
        for rows in np.split(np.arange(len(times)), cuts):
            k = int(ks[rows[0]])
            part = rc.sample(self._part(k, steps[k]), times[rows] - starts[k], loop=False)
            pose = part.base_pose.copy()
            pose[:, 0] += self._offsets[k]
            pose.setflags(write=False)
            parts.append(replace(part, base_pose=pose))
        batch = rc.concatenate(parts, times)
        self.indices = ks
        keys = list(zip(ks.tolist(), batch.phase.tolist()))
        self.events = [i for i, key in enumerate(keys) if key != (keys[i - 1] if i else self._last)]
        self._last = keys[-1]
        return batch


class _Finished:
    """A walk's committed steps, as an engine that commits nothing more."""

    def __init__(self, steps, starts):
        self.steps, self.starts = list(steps), list(starts)

    def advance(self, until: float) -> None:
        pass

    def snapshot(self):
        return self.steps, self.starts


def recorded_walk(steps, starts, end_time: float, rate_hz: float) -> rc.RosPeriod:
    """The walk as streamed at ``rate_hz`` from walk time 0 to ``end_time`` (a sample at
    each k / rate, and at ``end_time``), sampled exactly as :class:`WalkSampler` samples
    it (same step conversion, same times), as a RosPeriod on those times: what the node
    records in a walk's bag (``write_gait_bag(loop=False)`` at the same rate takes these
    samples as they are). ``starts``: the steps' start times as the engine has them."""
    k_end = int(np.floor(end_time * rate_hz + 1e-6))
    times = np.arange(k_end + 1, dtype=float) / rate_hz
    if end_time - times[-1] > 1e-9:
        times = np.append(times, end_time)
    batch = WalkSampler(_Finished(steps, starts)).sample(times)
    distance = float(sum(s.step_length for s in steps))
    return replace(batch, step_time=0.5 * float(times[-1]), step_length=distance / len(steps),
                   speed=distance / float(times[-1]))
