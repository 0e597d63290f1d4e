"""Closed-loop tracking in MuJoCo, from the reference's initial state: N periods of a
gait, or a whole walk.

The reference (:class:`~.reference.Reference`) is what the node streams: a gait's
served period (:func:`ros_convention.ros_period_from_cycle`: two steps, legs swapped
each step, world shifted by the step length), looped with the base advancing two step
lengths per period, or a walk's steps (:func:`ros_convention.ros_period_from_walk`),
once; both sampled by :func:`ros_convention.sample`, as the stream is. Every contact
sphere stays live at all times: nothing is switched by the reference's schedule, so a
swing foot that scuffs the ground is seen to scuff.

The run stops at a fall: the hip more than ``fall_drop`` below the reference's hip, or
the trunk pitch more than ``fall_pitch`` away from the reference's, or a non-finite
state. :func:`simulate` returns the logged run; :mod:`bipgait_ros.sim.metrics` turns it
into sim.json's figures.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from bipgait_ros.export.ros_convention import RosPeriod, sample
from bipgait_ros.gait.cycle import GaitCycle
from bipgait_ros.sim.controller import TrackingController, TrackingGains
from bipgait_ros.sim.model import CONTACT_POINTS, BipedModel, ModelSettings, SimSettingsError, build
from bipgait_ros.sim.reference import MujocoTrajectory, Reference, cycle_reference, mujoco_trajectory


@dataclass(frozen=True)
class SimSettings:
    """Everything a run depends on besides the reference gait."""

    periods: int = 10
    """Periods of a gait; a walk is played once (periods = 1)."""
    model: ModelSettings = field(default_factory=ModelSettings)
    gains: TrackingGains = field(default_factory=TrackingGains)
    fall_drop: float = 0.15
    """m: a fall when the hip is this far below the reference's hip."""
    fall_pitch: float = 0.6
    """rad: a fall when the trunk pitch is this far from the reference's."""

    def __post_init__(self):
        if int(self.periods) != self.periods or self.periods < 1:
            raise SimSettingsError(f"periods must be a positive integer, got {self.periods!r}")
        for name in ("fall_drop", "fall_pitch"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise SimSettingsError(f"{name} must be a positive number, got {v!r}")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class SimRun:
    """A logged run, one row per time step (K rows: until the end or the fall).

    ``qpos``/``qvel`` (K, 9) the robot's state at the start of each step, ``ref``
    the reference at the same instants, ``tau_cmd``/``tau`` (K, 6) commanded and applied
    (saturated, MuJoCo's actuator forces) torques, ``point_force`` (K, 4, 3) world force of the ground on each
    contact sphere (CONTACT_POINTS order), ``point_slip_speed`` (K, 4) horizontal speed
    of each sphere's material point at its contact, ``point_xz`` (K, 4, 2) where heel and
    toe points are.
    """

    reference: Reference
    settings: SimSettings
    biped: BipedModel
    t: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    ref: MujocoTrajectory
    tau_cmd: np.ndarray
    tau: np.ndarray
    point_force: np.ndarray
    point_slip_speed: np.ndarray
    point_xz: np.ndarray
    fell: bool
    fall_time: float | None
    fall_reason: str
    wall_time_s: float

    @property
    def period(self) -> RosPeriod:
        return self.reference.period

    @property
    def dt(self) -> float:
        return self.settings.model.timestep

    @property
    def duration(self) -> float:
        return float(self.t[-1] + self.dt) if self.t.size else 0.0


def contact_point_forces(mujoco, m, d, geom_point: dict[int, int], out: np.ndarray) -> None:
    """World force of the ground on each contact sphere, summed over its contacts."""
    out[:] = 0.0
    local = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        k = geom_point.get(int(c.geom2))
        sign = 1.0  # MuJoCo's contact force acts on geom2 along the normal (geom1 -> geom2)
        if k is None:
            k, sign = geom_point.get(int(c.geom1)), -1.0
            if k is None:
                continue
        mujoco.mj_contactForce(m, d, i, local)
        out[k] += sign * (c.frame.reshape(3, 3).T @ local[:3])


def simulate(gait: GaitCycle | Reference, settings: SimSettings = SimSettings(),
             biped: BipedModel | None = None) -> SimRun:
    """Track a gait (a ``GaitCycle``: its period for ``settings.periods`` periods) or a
    :class:`Reference` (a walk: once, ``settings.periods`` = 1); stops at a fall."""
    import time

    import mujoco

    start = time.perf_counter()
    reference = gait if isinstance(gait, Reference) else cycle_reference(gait)
    if not reference.loop and settings.periods != 1:
        raise SimSettingsError(f"a walk is simulated once, from its first step to its last: periods "
                               f"must be 1, got {settings.periods}")
    biped = biped or build(reference.robot, settings.model)
    if biped.settings != settings.model:
        raise SimSettingsError("the given model was built with other ModelSettings")
    m = biped.model
    d = mujoco.MjData(m)
    period = reference.period
    dt = settings.model.timestep
    n = int(round(settings.periods * period.period / dt))
    ref = mujoco_trajectory(sample(period, np.arange(n) * dt, loop=reference.loop))
    controller = TrackingController(settings.gains, biped)

    geom_point = {g: CONTACT_POINTS.index(p) for g, p in biped.contact_geoms().items()}
    point_sites = [biped.site(p) for p in CONTACT_POINTS]
    point_geoms = sorted(geom_point, key=geom_point.get)
    radius = settings.model.contact_radius

    qpos, qvel = np.zeros((n, m.nq)), np.zeros((n, m.nv))
    tau_cmd, tau = np.zeros((n, 6)), np.zeros((n, 6))
    force, slip, xz = np.zeros((n, 4, 3)), np.zeros((n, 4)), np.zeros((n, 4, 2))
    vel6 = np.zeros(6)

    d.qpos[:], d.qvel[:] = ref.qpos[0], ref.qvel[0]
    mujoco.mj_forward(m, d)
    fell, fall_time, reason, k = False, None, "", 0
    for k in range(n):
        qpos[k], qvel[k] = d.qpos, d.qvel
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            fell, reason = True, "the simulation diverged (non-finite state)"
        elif d.qpos[1] < ref.qpos[k, 1] - settings.fall_drop:
            fell, reason = True, (f"hip {ref.qpos[k, 1] - d.qpos[1]:.2f} m below the "
                                  f"reference's (limit {settings.fall_drop} m)")
        elif abs(d.qpos[2] - ref.qpos[k, 2]) > settings.fall_pitch:
            fell, reason = True, (f"trunk pitch {d.qpos[2] - ref.qpos[k, 2]:+.2f} rad from the "
                                  f"reference's (limit {settings.fall_pitch} rad)")
        if fell:
            fall_time = k * dt
            break
        # What the run reports at this instant (the state after the last step's forward).
        contact_point_forces(mujoco, m, d, geom_point, force[k])
        for j, (site, geom) in enumerate(zip(point_sites, point_geoms)):
            xz[k, j] = d.site_xpos[site][[0, 2]]
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_GEOM, geom, vel6, 0)
            # material point at the sphere's bottom: v_centre + w x (0, 0, -r)
            slip[k, j] = abs(vel6[3] - radius * vel6[1])
        tau_cmd[k], d.ctrl[:] = controller.command(d.qpos, d.qvel, ref.qpos[k], ref.qvel[k],
                                                   ref.ctrl[k], ref.contact[k])
        mujoco.mj_step(m, d)
        tau[k] = d.actuator_force  # the servo's force at the step's start, clamped
    rows = k if fell else n
    cut = lambda a: a[:rows]  # noqa: E731 - one slice for every log
    return SimRun(
        reference=reference, settings=settings, biped=biped,
        t=np.arange(rows) * dt, qpos=cut(qpos), qvel=cut(qvel),
        ref=MujocoTrajectory(**{f: cut(getattr(ref, f)) for f in ref.__dataclass_fields__}),
        tau_cmd=cut(tau_cmd), tau=cut(tau), point_force=cut(force),
        point_slip_speed=cut(slip), point_xz=cut(xz), fell=fell, fall_time=fall_time,
        fall_reason=reason, wall_time_s=time.perf_counter() - start,
    )
