"""Closed-loop tracking of a *streamed* reference, in lockstep with its stamps (no ROS).

The ROS client ``bipgait_sim`` (``bipgait_ros.ros.sim_node``) hands each streamed
reference sample (time, joint positions, velocities, efforts in ROS order, base pose
and twist, contact flags) to :meth:`LiveTracker.track`, which advances the MuJoCo
simulation from the previous sample's time to this one (the reference interpolated
linearly between the two samples, the controller of :mod:`.controller` at every
MuJoCo step) and returns the simulated robot as a one-sample
:class:`~bipgait_ros.export.ros_convention.RosPeriod`, so that the ROS layer publishes
it with the same message builders as the reference stream.

The first sample (and any sample more than ``MAX_GAP_S`` after, or before, the
previous one: a new stream, or a hole in it; or a jump of more than ``MAX_JUMP`` in the
reference: another gait) puts the robot in the reference's state; ``restarts`` counts
them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bipgait_ros.export.ros_convention import RosPeriod, base_twist_in_base
from bipgait_ros.model.robot import RobotParams
from bipgait_ros.sim.controller import TrackingController
from bipgait_ros.sim.model import CONTACT_POINTS, build
from bipgait_ros.sim.simulate import SimSettings, contact_point_forces

MAX_JUMP = 0.2
"""m or rad: a reference that moves a base coordinate or a joint this much between two
consecutive samples is a new gait (the streamer switches gaits on its tick grid, so the
stamps alone do not show it): restart."""
MAX_GAP_S = 0.05
"""A reference sample this long after (or any time before) the last one restarts: the
stream skipped samples (a publisher more than 0.1 s late skips, ros/streamer.py) or
restarted, and interpolating across the hole would track a motion nobody sent."""


@dataclass(frozen=True)
class ReferenceSample:
    """One streamed reference sample, ROS conventions (docs/ROS_CONVENTIONS.md).

    ``base_pose`` (x, z, pitch) and ``base_twist`` (vx, vz, wy) of base_link, the twist
    in base_link as nav_msgs/Odometry carries it; ``contact`` (left, right).
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    base_pose: np.ndarray
    base_twist: np.ndarray
    contact: tuple[bool, bool] = (True, True)

    def mujoco(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(qpos, qvel, ctrl) of this sample; the base rates from the body twist:
        v_world = R v_base (R = R_y(pitch))."""
        x, z, pitch = self.base_pose
        vx, vz, wy = self.base_twist
        c, s = np.cos(pitch), np.sin(pitch)
        qpos = np.concatenate([[x, z, pitch], self.position])
        qvel = np.concatenate([[c * vx + s * vz, -s * vx + c * vz, wy], self.velocity])
        return qpos, qvel, np.asarray(self.effort, dtype=float)


class LiveTracker:
    """A MuJoCo robot driven by reference samples as they arrive."""

    def __init__(self, robot: RobotParams, settings: SimSettings = SimSettings()):
        import mujoco

        self.mujoco = mujoco
        self.settings = settings
        self.biped = build(robot, settings.model)
        self.data = mujoco.MjData(self.biped.model)
        self.controller = TrackingController(settings.gains, self.biped)
        self._geom_point = {g: CONTACT_POINTS.index(p)
                            for g, p in self.biped.contact_geoms().items()}
        self._soles = [self.biped.site("l_sole"), self.biped.site("r_sole")]
        self._forces = np.zeros((4, 3))
        self.last: ReferenceSample | None = None
        self.t = 0.0
        self.tau = np.zeros(6)
        self.restarts = 0
        self.steps = 0
        self.fell_at: float | None = None
        """Time of the first fall since the last reset (SimSettings' criteria), or None."""

    def reset(self, ref: ReferenceSample) -> None:
        """Put the robot in the reference's state at its time."""
        qpos, qvel, ctrl = ref.mujoco()
        d = self.data
        self.mujoco.mj_resetData(self.biped.model, d)
        d.qpos[:], d.qvel[:] = qpos, qvel
        self.mujoco.mj_forward(self.biped.model, d)
        self.tau = np.clip(ctrl, -self.controller.limits, self.controller.limits)
        self.t, self.last = ref.t, ref
        self.restarts += 1
        self.fell_at = None

    def track(self, ref: ReferenceSample) -> RosPeriod:
        """Simulate up to ``ref.t`` and return the robot's state there."""
        a = self.last.mujoco() if self.last is not None else None
        b = ref.mujoco()
        if (a is None or not (0.0 <= ref.t - self.t <= MAX_GAP_S)
                or np.abs(b[0] - a[0]).max() > MAX_JUMP):
            self.reset(ref)
            return self.state()
        m, d, dt = self.biped.model, self.data, self.settings.model.timestep
        n = int(np.floor((ref.t - self.t) / dt + 0.5))
        if n > 0:
            # the reference at each MuJoCo step, interpolated between the two samples
            span = ref.t - self.last.t
            w = np.clip((self.t + dt * np.arange(n) - self.last.t) / span, 0.0, 1.0)[:, None] \
                if span > 0 else np.ones((n, 1))
            qpos, qvel, ctrl = (x + w * (y - x) for x, y in zip(a, b))
            ctl = self.controller
            servo = ctrl + ctl.kp * qpos[:, 3:] + ctl.kd * qvel[:, 3:]  # the state-free part
            for k in range(n):
                d.ctrl[:] = servo[k] + ctl.trunk_torques(d.qpos, d.qvel, qpos[k], qvel[k], ref.contact)
                self.mujoco.mj_step(m, d)
            self.t += n * dt
            self.steps += n
            self.tau = d.actuator_force.copy()
        self.last = ref
        s, q = self.settings, d.qpos
        if self.fell_at is None and (q[1] < b[0][1] - s.fall_drop
                                     or abs(q[2] - b[0][2]) > s.fall_pitch):
            self.fell_at = self.t
        return self.state()

    def sole_wrenches(self) -> np.ndarray:
        """(2, 6) ground reaction on the (left, right) foot as its sole F/T sensor reads
        it: in the sole frame, about the sole origin (as the reference's wrenches)."""
        m, d, mj = self.biped.model, self.data, self.mujoco
        contact_point_forces(mj, m, d, self._geom_point, self._forces)
        out = np.zeros((2, 6))
        for j, name in enumerate(CONTACT_POINTS):
            foot = 0 if name.startswith("l_") else 1
            site = self._soles[foot]
            rot = d.site_xmat[site].reshape(3, 3)
            f = self._forces[j]
            # the force acts at the sphere's lowest point on the ground
            geom = next(g for g, k in self._geom_point.items() if k == j)
            at = d.geom_xpos[geom] - np.array([0.0, 0.0, self.settings.model.contact_radius])
            out[foot, :3] += rot.T @ f
            out[foot, 3:] += rot.T @ np.cross(at - d.site_xpos[site], f)
        return out

    def state(self) -> RosPeriod:
        """The simulated robot now, as a one-sample RosPeriod (ROS conventions)."""
        d = self.data
        q, v, a = d.qpos.copy(), d.qvel.copy(), d.qacc.copy()
        wrench = self.sole_wrenches()
        threshold = 1.0  # N: a foot that pushes on the ground is in contact
        row = lambda x: np.asarray(x, dtype=float)[None, :]  # noqa: E731
        return RosPeriod(
            t=np.array([self.t]), position=row(q[3:]), velocity=row(v[3:]),
            acceleration=row(a[3:]), effort=row(self.tau), base_pose=row(q[:3]),
            base_rate=row(v[:3]), base_accel=row(a[:3]),
            base_twist=base_twist_in_base(q[2:3], v[0:1], v[1:2], v[2:3]),
            l_wrench=row(wrench[0]), r_wrench=row(wrench[1]),
            l_contact=np.array([wrench[0, 2] > threshold]),
            r_contact=np.array([wrench[1, 2] > threshold]),
            step_index=np.zeros(1, dtype=int), phase=np.zeros(1, dtype=int),
            step_length=0.0, step_time=0.0, speed=0.0)
