"""A served gait as MuJoCo quantities: the one conversion from the paper's coordinates.

The MuJoCo model is built in ROS conventions (:mod:`bipgait_ros.sim.model`), so the
conversion from paper coordinates (absolute angles in the x-y plane) to MuJoCo's
(x-z plane, relative pitch joints about +y) is exactly the ROS one,
:func:`bipgait_ros.export.ros_convention.ros_period_from_cycle`, which also builds the
period (two steps, legs swapped, world shifted by the step length). This module only
lays a :class:`~bipgait_ros.export.ros_convention.RosPeriod` out as MuJoCo vectors:

    qpos = (x, z, pitch of base_link, six ROS joint positions)
    qvel, qacc: their time derivatives (base_rate, base_accel, joint rates)
    ctrl = ROS joint efforts (= -u, the paper torques)

and the foot wrenches (sole frame, about the sole origin) as world forces applied at
the sole sites.

What a run tracks is a :class:`Reference`: the served period of a gait (looped, as the
node streams a gait) or of a whole walk (played once, as a walk's bag holds it), built
by the same export function the node's stream and the bags use.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bipgait_ros.export.ros_convention import RosPeriod, ros_period_from_cycle, ros_period_from_walk
from bipgait_ros.gait.verify import FORCE_SWAP


@dataclass(frozen=True, eq=False)
class MujocoTrajectory:
    """(M, ...) MuJoCo vectors of the samples of a :class:`RosPeriod`.

    ``wrench`` (M, 2, 6): ground reaction on the (left, right) foot in its sole frame
    about the sole origin (fx, fy, fz, tx, ty, tz); ``contact`` (M, 2) the reference's
    contact flags (left, right).
    """

    t: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    ctrl: np.ndarray
    wrench: np.ndarray
    contact: np.ndarray
    phase: np.ndarray
    step_index: np.ndarray


def mujoco_trajectory(period: RosPeriod) -> MujocoTrajectory:
    """Lay out ``period`` (a whole period or any :func:`ros_convention.sample` of it)."""
    return MujocoTrajectory(
        t=np.asarray(period.t, dtype=float),
        qpos=np.concatenate([period.base_pose, period.position], axis=1),
        qvel=np.concatenate([period.base_rate, period.velocity], axis=1),
        qacc=np.concatenate([period.base_accel, period.acceleration], axis=1),
        ctrl=np.asarray(period.effort, dtype=float),
        wrench=np.stack([period.l_wrench, period.r_wrench], axis=1),
        contact=np.stack([period.l_contact, period.r_contact], axis=1),
        phase=np.asarray(period.phase),
        step_index=np.asarray(period.step_index),
    )


@dataclass(frozen=True, eq=False)
class Reference:
    """A served reference and what a run is judged against.

    ``period``: the RosPeriod the node streams; ``loop``: a gait's period repeats (base
    advancing two step lengths a period), a walk's is played once. ``steps``: the paper
    steps it is made of, in order (a cycle: the cycle twice; a walk: its ``Step`` objects),
    the first with paper leg 1 = right leg. ``forces`` (M, 8): the reference's world
    ground forces at the period's samples, right foot's heel (x, y), toe (x, y), then the
    left foot's. ``label`` names it in captions; ``kinds`` the kind of each step.
    """

    period: RosPeriod
    loop: bool
    steps: tuple
    forces: np.ndarray
    label: str
    kinds: tuple

    @property
    def robot(self):
        return self.period.robot

    @property
    def speed(self) -> float:
        """The commanded speed: the gait's, or the walk's mean speed."""
        return float(self.period.speed)

    @property
    def t_ss(self) -> float:
        """The shortest single support of its steps (s)."""
        return float(min(s.t_ss for s in self.steps))

    @property
    def step_starts(self) -> np.ndarray:
        """Time of each step's start within the period (s)."""
        return np.concatenate([[0.0], np.cumsum([s.step_time for s in self.steps])[:-1]])

    @property
    def energy_per_step(self) -> float:
        return float(np.mean([s.figures["energy_per_step"] for s in self.steps]))


def _world_forces(steps) -> np.ndarray:
    """(M, 8) the steps' contact forces, physical right foot first, junction samples once
    (as ``ros_period_from_walk`` lays out the samples: step k has leg 1 = right for even k)."""
    parts = []
    for k, step in enumerate(steps):
        f = np.asarray(step.forces, dtype=float)
        parts.append((f if k % 2 == 0 else f[:, list(FORCE_SWAP)])[0 if k == 0 else 1:])
    return np.concatenate(parts)


def cycle_reference(cycle) -> Reference:
    """A gait (``GaitCycle``) as the node streams it: its two-step period, looped."""
    steps = (cycle, cycle)
    return Reference(ros_period_from_cycle(cycle), True, steps, _world_forces(steps),
                     f"{cycle.speed:.2f} m/s gait", ("cycle", "cycle"))


def walk_reference(walk) -> Reference:
    """A walk (``gait.walk.Walk``) as its bag holds it: all its steps, once."""
    steps = tuple(walk.steps)
    kinds = tuple(s.kind for s in steps)
    return Reference(ros_period_from_walk(steps, walk.x_offsets), False, steps, _world_forces(steps),
                     f"walk of {len(steps)} steps ({' '.join(k[0].upper() for k in kinds)})", kinds)


def apply_sole_wrenches(mujoco, model, data, sole_sites, wrenches, qfrc: np.ndarray) -> None:
    """Add the generalised forces of sole wrenches to ``qfrc`` (nv,).

    ``sole_sites`` (2,) site ids of the left and right soles, ``wrenches`` (2, 6) in
    their frames about their origins; needs the kinematics of ``data`` computed.
    """
    for site, w in zip(sole_sites, wrenches):
        if not np.any(w):
            continue
        rot = data.site_xmat[site].reshape(3, 3)
        mujoco.mj_applyFT(model, data, rot @ w[:3], rot @ w[3:], data.site_xpos[site],
                          int(model.site_bodyid[site]), qfrc)


def paper_q(qpos: np.ndarray) -> np.ndarray:
    """(K, 9) paper coordinates (MODEL.md) of MuJoCo states ``qpos`` (K, 9), legs in
    physical order (right leg's thigh, shin, foot as q4..q6, then the left leg's), as
    ``plots.two_step_period`` lays a period out. The inverse of the ROS relations:

        q3 = pi/2 - pitch, q_thigh = q3 - hip - pi, q_shin = q_thigh - knee,
        q_foot = q_shin - ankle + pi/2    (hip, knee, ankle: ROS joint angles)
    """
    qpos = np.atleast_2d(np.asarray(qpos, dtype=float))
    q3 = 0.5 * np.pi - qpos[:, 2]
    out = [qpos[:, 0], qpos[:, 1], q3]
    for first in (6, 3):  # right leg's joints are qpos[6:9], the left's qpos[3:6]
        hip, knee, ankle = qpos[:, first], qpos[:, first + 1], qpos[:, first + 2]
        thigh = q3 - hip - np.pi
        shin = thigh - knee
        out += [thigh, shin, shin - ankle + 0.5 * np.pi]
    return np.stack(out, axis=1)
