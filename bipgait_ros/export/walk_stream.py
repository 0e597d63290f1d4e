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
from bipgait_ros.export.bag import BagWriter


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


class WalkRecording:
    """A walk's bag written while the walk streams (a 50-minute walk's bag took 9 minutes
    when written at its end, blocking the node's shutdown).

    :meth:`write` appends the samples at walk times k / ``rate_hz`` up to ``until`` (a
    stream time already published), sampled exactly as the stream's :class:`WalkSampler`
    samples them (same step conversion, same times) and stamped ``stamp0_ns`` + walk time; :meth:`close` writes the rest up to the last sample streamed and the metadata,
    and moves the bag into place under its final name. Until then the bag is a hidden
    ``.partial`` directory (``export.bag.BagWriter``). A walk has no JointTrajectory (its
    stream latches none): the bag holds none."""

    def __init__(self, parent_dir, name: str, *, robot, rate_hz: float, stamp0_ns: int, namespace: str):
        self.rate_hz, self.stamp0_ns = float(rate_hz), int(stamp0_ns)
        self.bag = BagWriter(parent_dir, name, robot=robot, rate_hz=rate_hz, start_time_ns=stamp0_ns,
                             namespace=namespace)
        self._sampler = WalkSampler(_Finished([], []))
        self.k = 0  # the next sample to write

    def write(self, steps, starts, until: float) -> None:
        """Samples k / rate <= ``until`` not written yet, of the committed ``steps``."""
        k_end = int(np.floor(until * self.rate_hz + 1e-6))
        if k_end < self.k:
            return
        times = np.arange(self.k, k_end + 1, dtype=float) / self.rate_hz
        self._sampler.engine = _Finished(steps, starts)
        batch = self._sampler.sample(times)
        self.bag.write_samples(batch, [self.stamp0_ns + int(round(float(t) * 1e9)) for t in times])
        self.k = k_end + 1

    def close(self, steps, starts, t_last: float, name: str, custom_data: dict):
        """Write up to ``t_last`` (the last sample streamed), finish as ``name``; its path."""
        self.write(steps, starts, t_last)
        t_end = (self.k - 1) / self.rate_hz
        distance = float(sum(s.step_length for s in steps))
        return self.bag.close({
            "bipgait.generator": "bipgait_ros.export.walk_stream",
            "bipgait.speed_m_s": repr(distance / t_end if t_end > 0 else 0.0),
            "bipgait.step_length_m": repr(distance / len(steps)),
            "bipgait.step_time_s": repr(0.5 * t_end),  # RosPeriod's convention: the walk is one period
            "bipgait.stream_rate_hz": repr(self.rate_hz),
            "bipgait.n_periods": "1",
            **custom_data,
        }, name=name)

    def abort(self) -> None:
        self.bag.abort()
