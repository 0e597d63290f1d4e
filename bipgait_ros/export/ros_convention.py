"""The one place where the paper's planar coordinates become ROS quantities.

Everything the ROS layer publishes, serves or records (joint states, foot wrenches,
odometry, the JointTrajectory) is computed here from a :class:`GaitCycle`, without
rclpy: messages are built as plain dicts in the ROS message layout, which both
``mcap_ros2.writer`` (the bag) and ``rosidl_runtime_py.set_message_fields`` (the node)
accept.

Conventions (``/work/shared/design/ROS.md``, REP-103, REP-105; paper conventions in
``MODEL.md``)
-------------------------------------------------------------------------------------
Axes. The paper's plane has x forward and y up. ROS (REP-103) has x forward, y left,
z up, so the paper plane is the ROS x-z plane::

    paper (x, y)  ->  ROS (x, 0, z) = (x_paper, 0, y_paper)

A paper angle is measured counter-clockwise, i.e. it turns +x toward +z. A right-handed
rotation about +y turns +z toward +x, so a paper angle a is a rotation by -a about ROS
+y. Every pitch quantity therefore changes sign::

    ROS pitch joint position      = -(paper relative angle)
    ROS pitch joint velocity      = -(paper relative angular velocity)
    ROS pitch joint acceleration  = -(paper relative angular acceleration)
    ROS pitch joint effort        = -(paper torque u)

(joint power effort * velocity is unchanged). Paper relative angles, zero at upright
stance (MODEL.md)::

    hip   = q_thigh - q3 + pi
    knee  = q_shin  - q_thigh          (negative = flexed, so ROS knee > 0 when flexed)
    ankle = q_foot  - q_shin - pi/2

Joints. Names, in this order: ``l_hip_pitch, l_knee_pitch, l_ankle_pitch,
r_hip_pitch, r_knee_pitch, r_ankle_pitch`` (:data:`JOINT_NAMES`). The paper's leg 1
(q4, q5, q6; torques u4, u5, u6) is the stance leg of a step, leg 2 (q7, q8, q9;
u7, u8, u9) the swing leg.

Period. One gait period is two steps of the cycle. Step 0: leg 1 is the RIGHT leg,
leg 2 the LEFT. Step 1: leg 1 is the LEFT leg, leg 2 the RIGHT, and the world is
shifted forward by ``step_length``. The junction sample (end of step 0 = start of
step 1) appears once, so a cycle of N samples gives a period of M = 2 N - 1 samples
on ``t`` in [0, 2 T] (T the step time). When periods repeat, period p adds
``2 p step_length`` to the base x.

Frames (REP-105/REP-120).

* ``odom``: fixed on the ground, origin the paper's origin (front heel contact at the
  start of the first step, on the ground), z up.
* ``base_link``: at the hip H = (q1, q2), pitched with the trunk. Its z axis is the
  trunk axis (hip -> shoulders), x points forward perpendicular to it. Base pitch
  (rotation about +y from odom to base_link) = pi/2 - q3: zero upright, positive when
  the trunk leans forward. Orientation quaternion (x, y, z, w) =
  (0, sin(pitch/2), 0, cos(pitch/2)).
* ``l_sole`` / ``r_sole``: origin on the sole line under the ankle (the ankle's
  projection on the sole), x along the sole from heel to toe, z normal to the sole
  (toward the ankle), y left. Its pitch from odom is -q_foot. The heel point A is at
  x = -heel_back, the toe point B at x = +toe_forward, both at z = 0.

Odometry (nav_msgs/Odometry): pose in ``odom``; twist in the child frame
``base_link``. With R = R_y(pitch) the base orientation and v_w = (dq1, 0, dq2) the
hip velocity in odom::

    v_base = R^T v_w = (cos(p) dq1 - sin(p) dq2,  0,  sin(p) dq1 + cos(p) dq2)
    w_base = (0, dpitch, 0),  dpitch = -dq3

(a rotation about y leaves the y component of the angular velocity unchanged).

Foot wrenches (geometry_msgs/WrenchStamped, frame ``l_sole``/``r_sole``): the ground's
reaction on the foot, as a sole force/torque sensor would read it: force and moment
expressed in the sole frame, moment about the sole origin. With phi the foot angle and
F = (Fx, Fy) a paper-world force applied at the heel or toe::

    f_sole_x =  cos(phi) Fx + sin(phi) Fy      (along the sole, toward the toe)
    f_sole_z = -sin(phi) Fx + cos(phi) Fy      (normal, up when the foot is flat)
    tau = r x f,  r = (-heel_back, 0, 0) (heel) or (+toe_forward, 0, 0) (toe)
        -> tau_y = heel_back f_heel_z - toe_forward f_toe_z,  tau_x = tau_z = 0

An upward toe force therefore gives a negative tau_y (it turns the toe up, i.e. about
-y). A foot is in contact when it is leg 1 of its step (front heel in DS, flat foot in
SS) or leg 2 in DS (rear toe); in the air (leg 2 in SS) its wrench is exactly zero,
whatever the cycle's force array holds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from bipgait_ros.gait.cycle import DOUBLE_SUPPORT, SINGLE_SUPPORT, GaitCycle
from bipgait_ros.model.robot import RobotParams

JOINT_NAMES = (
    "l_hip_pitch", "l_knee_pitch", "l_ankle_pitch",
    "r_hip_pitch", "r_knee_pitch", "r_ankle_pitch",
)
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
L_SOLE_FRAME = "l_sole"
R_SOLE_FRAME = "r_sole"
WRENCH_FIELDS = ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z")

# Column indices of the 0-based arrays q (N, 9), u (N, 6), forces (N, 8).
_Q1, _Q2, _Q3 = 0, 1, 2
_LEG_Q = {1: (3, 4, 5), 2: (6, 7, 8)}        # (thigh, shin, foot) of paper leg 1 / 2
_LEG_U = {1: (0, 1, 2), 2: (3, 4, 5)}        # (hip, knee, ankle) torques u4..u6 / u7..u9
_LEG_F = {1: (0, 1, 2, 3), 2: (4, 5, 6, 7)}  # (heel_x, heel_y, toe_x, toe_y)

# Snap a query time to a grid node when it is this close (s): resampling on a rate that
# divides the grid then returns the node values exactly, despite float time arithmetic.
_TIME_SNAP = 1e-9


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class RosPeriod:
    """One gait period (two steps) in ROS conventions, sampled on ``t``.

    All arrays are read-only numpy arrays with M rows (M = len(t)).

    ``t``: time from the start of the period (s), increasing, from 0 to ``period``.
    ``position``, ``velocity``, ``acceleration``, ``effort``: (M, 6) in
    :data:`JOINT_NAMES` order (rad, rad/s, rad/s^2, N m).
    ``base_pose``: (M, 3) = (x, z, pitch) of ``base_link`` in ``odom`` (m, m, rad).
    ``base_rate``: (M, 3) = (dx, dz, dpitch), time derivatives in ``odom``.
    ``base_accel``: (M, 3) = (ddx, ddz, ddpitch).
    ``base_twist``: (M, 6) = (vx, vy, vz, wx, wy, wz) of ``base_link`` expressed in
    ``base_link`` (the nav_msgs/Odometry twist).
    ``l_wrench``, ``r_wrench``: (M, 6) in :data:`WRENCH_FIELDS` order, in ``l_sole`` /
    ``r_sole`` about the sole origin.
    ``l_contact``, ``r_contact``: (M,) bool, the foot touches the ground.
    ``step_index``: (M,) int, 0 for the first step (right leg stance), 1 for the second.
    ``phase``: (M,) int, DOUBLE_SUPPORT or SINGLE_SUPPORT of the cycle.
    ``robot``: the robot the gait was solved for (its URDF, TF and markers are drawn from
    it), or None.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    effort: np.ndarray
    base_pose: np.ndarray
    base_rate: np.ndarray
    base_accel: np.ndarray
    base_twist: np.ndarray
    l_wrench: np.ndarray
    r_wrench: np.ndarray
    l_contact: np.ndarray
    r_contact: np.ndarray
    step_index: np.ndarray
    phase: np.ndarray
    step_length: float
    step_time: float
    speed: float
    joint_names: tuple[str, ...] = JOINT_NAMES
    robot: RobotParams | None = None

    @property
    def period(self) -> float:
        """Duration of one period, two steps (s)."""
        return 2.0 * self.step_time

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])


_ARRAY_FIELDS = tuple(
    f.name for f in fields(RosPeriod)
    if f.name not in ("step_length", "step_time", "speed", "joint_names", "robot")
)
# Fields that are sampled by nearest node rather than interpolated.
_DISCRETE_FIELDS = ("l_contact", "r_contact", "step_index", "phase")


# --------------------------------------------------------------------------- maths
def wrap_angle(a):
    """Wrap to [-pi, pi). Relative joint angles live near 0; this only removes 2 pi
    offsets that absolute angles may carry."""
    return (np.asarray(a, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


def paper_relative_angles(q: np.ndarray, leg: int) -> np.ndarray:
    """(N, 3) paper relative (hip, knee, ankle) angles of paper leg 1 or 2 (MODEL.md)."""
    it, ish, ift = _LEG_Q[leg]
    q = np.asarray(q, dtype=float)
    hip = q[:, it] - q[:, _Q3] + math.pi
    knee = q[:, ish] - q[:, it]
    ankle = q[:, ift] - q[:, ish] - 0.5 * math.pi
    return wrap_angle(np.stack([hip, knee, ankle], axis=1))


def paper_relative_rates(dq: np.ndarray, leg: int) -> np.ndarray:
    """(N, 3) time derivatives of the relative angles, from dq or ddq (no pi offsets)."""
    it, ish, ift = _LEG_Q[leg]
    dq = np.asarray(dq, dtype=float)
    return np.stack(
        [dq[:, it] - dq[:, _Q3], dq[:, ish] - dq[:, it], dq[:, ift] - dq[:, ish]], axis=1
    )


def sole_wrench(foot_angle, heel_force, toe_force, heel_back: float, toe_forward: float):
    """Ground reaction on one foot as a sole F/T sensor reads it (see module docstring).

    ``foot_angle`` (N,) paper sole angle phi; ``heel_force``, ``toe_force`` (N, 2) paper
    world (Fx, Fy) applied at the heel A and toe B. Returns (N, 6) =
    (fx, fy, fz, tx, ty, tz) in the sole frame about its origin.
    """
    phi = np.asarray(foot_angle, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    heel = np.asarray(heel_force, dtype=float)
    toe = np.asarray(toe_force, dtype=float)
    # Rotate each force from odom into the sole frame: R_y(-phi)^T.
    hx = c * heel[:, 0] + s * heel[:, 1]
    hz = -s * heel[:, 0] + c * heel[:, 1]
    tx_ = c * toe[:, 0] + s * toe[:, 1]
    tz_ = -s * toe[:, 0] + c * toe[:, 1]
    out = np.zeros((phi.shape[0], 6))
    out[:, 0] = hx + tx_
    out[:, 2] = hz + tz_
    # tau = r x f with r = (rx, 0, 0): tau_y = -rx f_z (tau_x = tau_z = 0).
    out[:, 4] = heel_back * hz - toe_forward * tz_
    return out


def base_twist_in_base(pitch, dx, dz, dpitch) -> np.ndarray:
    """(N, 6) twist of base_link expressed in base_link (nav_msgs/Odometry child frame)."""
    p = np.asarray(pitch, dtype=float)
    c, s = np.cos(p), np.sin(p)
    out = np.zeros((p.shape[0], 6))
    out[:, 0] = c * dx - s * dz
    out[:, 2] = s * dx + c * dz
    out[:, 4] = dpitch
    return out


def _check_cycle(cycle: GaitCycle) -> int:
    t = np.asarray(cycle.t, dtype=float)
    n = t.shape[0]
    if t.ndim != 1 or n < 2:
        raise ValueError("GaitCycle.t must be a 1-D array of at least 2 samples")
    shapes = {"phase": (n,), "q": (n, 9), "dq": (n, 9), "ddq": (n, 9), "u": (n, 6),
              "forces": (n, 8)}
    for name, shape in shapes.items():
        got = np.shape(getattr(cycle, name))
        if got != shape:
            raise ValueError(f"GaitCycle.{name} has shape {got}, expected {shape}")
    if not np.all(np.isin(np.asarray(cycle.phase), (DOUBLE_SUPPORT, SINGLE_SUPPORT))):
        raise ValueError("GaitCycle.phase must hold only DOUBLE_SUPPORT or SINGLE_SUPPORT")
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise ValueError("GaitCycle.t must be strictly increasing")
    span = t[-1] - t[0]
    if abs(span - cycle.step_time) > 0.5 * float(dt.min()) + 1e-9:
        raise ValueError(
            f"GaitCycle.t spans {span:.9f} s but t_ds + t_ss = {cycle.step_time:.9f} s"
        )
    for name in ("q", "dq", "ddq", "u", "forces"):
        if not np.all(np.isfinite(getattr(cycle, name))):
            raise ValueError(f"GaitCycle.{name} holds non-finite values")
    return n


def _step_arrays(cycle: GaitCycle, step: int, x_offset: float | None = None) -> dict:
    """ROS quantities of one step; ``step`` 0: leg 1 = right, 1: leg 1 = left.
    ``x_offset``: world x of the step's origin (default ``step`` step lengths)."""
    fg = cycle.robot.foot_geometry
    q, dq, ddq = (np.asarray(a, dtype=float) for a in (cycle.q, cycle.dq, cycle.ddq))
    u = np.asarray(cycle.u, dtype=float)
    forces = np.asarray(cycle.forces, dtype=float)
    phase = np.asarray(cycle.phase).astype(int)
    n = q.shape[0]
    in_ds = phase == DOUBLE_SUPPORT

    per_leg = {}
    for leg in (1, 2):
        ih, ik, ia = _LEG_U[leg]
        fh_x, fh_y, ft_x, ft_y = _LEG_F[leg]
        contact = np.ones(n, dtype=bool) if leg == 1 else in_ds.copy()
        wrench = sole_wrench(
            q[:, _LEG_Q[leg][2]],
            forces[:, [fh_x, fh_y]],
            forces[:, [ft_x, ft_y]],
            fg.heel_back, fg.toe_forward,
        )
        wrench[~contact] = 0.0
        per_leg[leg] = {
            "position": -paper_relative_angles(q, leg),
            "velocity": -paper_relative_rates(dq, leg),
            "acceleration": -paper_relative_rates(ddq, leg),
            "effort": -u[:, [ih, ik, ia]],
            "wrench": wrench,
            "contact": contact,
        }
    right, left = (1, 2) if step == 0 else (2, 1)
    out = {
        key: np.concatenate([per_leg[left][key], per_leg[right][key]], axis=1)
        for key in ("position", "velocity", "acceleration", "effort")
    }
    out["l_wrench"], out["r_wrench"] = per_leg[left]["wrench"], per_leg[right]["wrench"]
    out["l_contact"], out["r_contact"] = per_leg[left]["contact"], per_leg[right]["contact"]

    pitch = 0.5 * math.pi - q[:, _Q3]
    x0 = step * cycle.step_length if x_offset is None else x_offset
    out["base_pose"] = np.stack([q[:, _Q1] + x0, q[:, _Q2], pitch], 1)
    out["base_rate"] = np.stack([dq[:, _Q1], dq[:, _Q2], -dq[:, _Q3]], axis=1)
    out["base_accel"] = np.stack([ddq[:, _Q1], ddq[:, _Q2], -ddq[:, _Q3]], axis=1)
    out["base_twist"] = base_twist_in_base(pitch, dq[:, _Q1], dq[:, _Q2], -dq[:, _Q3])
    out["step_index"] = np.full(n, step, dtype=int)
    out["phase"] = phase
    return out


def ros_period_from_cycle(cycle: GaitCycle) -> RosPeriod:
    """Turn one solved step (paper coordinates) into one ROS gait period (two steps).

    Step 0 maps paper leg 1 to the right leg, step 1 to the left leg with the world
    shifted by ``step_length``; the junction sample is kept once (from step 0), so the
    result has 2 N - 1 samples on t = [t_0 .. 2 T] - t_0 (see the module docstring).
    """
    n = _check_cycle(cycle)
    t = np.asarray(cycle.t, dtype=float) - float(cycle.t[0])
    step_time = float(t[-1])
    s0, s1 = _step_arrays(cycle, 0), _step_arrays(cycle, 1)
    data = {key: np.concatenate([s0[key], s1[key][1:]], axis=0) for key in s0}
    data["t"] = np.concatenate([t, t[1:] + step_time])
    assert data["t"].shape[0] == 2 * n - 1
    return RosPeriod(
        **{k: _readonly(v) for k, v in data.items()},
        step_length=float(cycle.step_length),
        step_time=step_time,
        speed=float(cycle.speed),
        robot=cycle.robot,
    )


def ros_step_period(step, index: int, x_offset: float = 0.0) -> RosPeriod:
    """Step ``index`` of a walk (a ``gait.steps.Step`` or a cycle) in ROS quantities, on
    its own time t = 0 .. its step time: paper leg 1 = right for even ``index``, left for
    odd (left and right alternate as in a period), base x advanced by ``x_offset`` (the
    lengths of the steps before). ``step_index`` is ``index % 2``; ``period`` is twice
    the step (RosPeriod's convention), its samples end at the step time."""
    _check_cycle(step)
    data = _step_arrays(step, index % 2, float(x_offset))
    data["t"] = np.asarray(step.t, dtype=float) - float(step.t[0])
    return RosPeriod(**{k: _readonly(v) for k, v in data.items()}, step_length=float(step.step_length),
                     step_time=float(data["t"][-1]), speed=float(step.speed), robot=step.robot)


def concatenate(parts, t, **scalars) -> RosPeriod:
    """The rows of several RosPeriods in order, on times ``t`` (one per row in all);
    ``scalars``: step_length, step_time, speed (default those of the first part)."""
    data = {k: np.concatenate([getattr(p, k) for p in parts], axis=0) for k in _ARRAY_FIELDS if k != "t"}
    first = parts[0]
    values = {"step_length": first.step_length, "step_time": first.step_time, "speed": first.speed, **scalars}
    return RosPeriod(**{k: _readonly(v) for k, v in data.items()}, t=_readonly(np.asarray(t, dtype=float)),
                     **values, joint_names=first.joint_names, robot=first.robot)


def ros_period_from_walk(steps, x_offsets) -> RosPeriod:
    """A whole walk (a sequence of steps, e.g. ``gait.walk.Walk.steps``) as one RosPeriod.

    Step k as :func:`ros_step_period` (k, ``x_offsets[k]``), its times after the steps
    before; each junction sample is kept once (from the step before). ``step_time`` is
    half the walk's duration, so that ``period`` is the whole walk; ``speed`` is the mean
    speed; ``step_index`` is k % 2.
    """
    if not steps:
        raise ValueError("a walk needs at least one step")
    parts, t_parts, t0 = [], [], 0.0
    for k, step in enumerate(steps):
        part = ros_step_period(step, k, x_offsets[k])
        first = 0 if k == 0 else 1
        parts.append(sample(part, part.t[first:], loop=False))
        t_parts.append(part.t[first:] + t0)
        t0 += part.step_time
    distance = float(x_offsets[-1]) + float(steps[-1].step_length)
    return concatenate(parts, np.concatenate(t_parts), step_length=distance / len(steps), step_time=0.5 * t0,
                       speed=distance / t0)


def junction_mismatch(cycle: GaitCycle) -> dict:
    """How far the cycle is from periodic, in ROS quantities: the largest absolute
    difference between the end of step 0 and the start of step 1 (which the period keeps
    once) for joint positions, velocities, efforts and base pose/rate. A solved gait
    gives ~0; a large value means the legs-swapped periodicity of the cycle is broken."""
    s0, s1 = _step_arrays(cycle, 0), _step_arrays(cycle, 1)
    keys = ("position", "velocity", "acceleration", "effort", "base_pose", "base_rate")
    return {k: float(np.max(np.abs(s0[k][-1] - s1[k][0]))) for k in keys}


# --------------------------------------------------------------------------- sampling
def _cells(tg: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(i0, w): the grid interval [tg[i0], tg[i0 + 1]] of each time in ``local`` (clamped
    to the grid) and the fraction w in [0, 1] of the way through it, snapped to 0 or 1
    within 1 ns of a node (so that divisors of the grid reproduce its samples exactly)."""
    local = np.clip(local, tg[0], tg[-1])
    i0 = np.clip(np.searchsorted(tg, local, side="right") - 1, 0, len(tg) - 2)
    h = tg[i0 + 1] - tg[i0]
    w = (local - tg[i0]) / h
    w = np.where(np.abs(w * h) < _TIME_SNAP, 0.0, w)
    w = np.where(np.abs((1.0 - w) * h) < _TIME_SNAP, 1.0, w)
    return i0, w


def sample(period: RosPeriod, times, *, loop: bool = True) -> RosPeriod:
    """Evaluate the period at arbitrary ``times`` (s from the start of the first period).

    Continuous quantities are LINEARLY interpolated between the two neighbouring
    samples (on a 1 kHz grid the error is below dt^2/8 * max|second derivative|, e.g.
    ~1e-7 rad for 1 rad/s^2); discrete ones (contact, step index, phase) take the
    nearest sample. A time within 1 ns of a sample returns that sample exactly.

    With ``loop`` (default) the gait repeats: a time in period p (p = floor(t / P)) is
    evaluated at t - p P and its base x advanced by 2 p ``step_length``; the returned
    ``t`` is ``times`` itself. Without ``loop`` times outside [0, P] are clamped.
    """
    times = np.atleast_1d(np.asarray(times, dtype=float))
    if not np.all(np.isfinite(times)):
        raise ValueError("sample times must be finite")
    big_p = period.period
    if loop:
        p_idx = np.floor(times / big_p + _TIME_SNAP / big_p)
        local = times - p_idx * big_p
        local = np.where(np.abs(local) < _TIME_SNAP, 0.0, local)
    else:
        p_idx = np.zeros_like(times)
        local = np.clip(times, 0.0, float(period.t[-1]))
    i0, w = _cells(period.t, local)
    nearest = np.where(w < 0.5, i0, i0 + 1)

    out = {}
    for name in _ARRAY_FIELDS:
        if name == "t":
            continue
        a = getattr(period, name)
        if name in _DISCRETE_FIELDS:
            out[name] = a[nearest]
        else:
            ww = w[:, None] if a.ndim == 2 else w
            out[name] = a[i0] * (1.0 - ww) + a[i0 + 1] * ww
    base_pose = out["base_pose"].copy()
    base_pose[:, 0] += 2.0 * period.step_length * p_idx
    out["base_pose"] = base_pose
    out["t"] = times.copy()
    return RosPeriod(
        **{k: _readonly(v) for k, v in out.items()},
        step_length=period.step_length,
        step_time=period.step_time,
        speed=period.speed,
        joint_names=period.joint_names,
        robot=period.robot,
    )


def stream_times(period: RosPeriod, rate_hz: float, n_periods: int = 1, include_end: bool = False) -> np.ndarray:
    """Sample times k / rate_hz of a stream covering ``n_periods`` periods, half-open
    [0, n_periods P): the next period starts where this one stops, so streams and bags
    loop seamlessly. The times are computed from the integer k (no accumulated drift).
    ``include_end``: closed [0, n_periods P] (a walk, which does not loop, ends there)."""
    rate_hz = float(rate_hz)
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"rate_hz must be a finite positive number, got {rate_hz!r}")
    if int(n_periods) != n_periods or n_periods < 1:
        raise ValueError(f"n_periods must be a positive integer, got {n_periods!r}")
    total = n_periods * period.period
    k_end = math.ceil(total * rate_hz - 1e-6)  # k / rate < total
    times = np.arange(k_end, dtype=float) / rate_hz
    return np.append(times, total) if include_end else times


def resample(period: RosPeriod, rate_hz: float, *, include_end: bool = True) -> RosPeriod:
    """One period on the grid k / rate_hz (for streaming at rates that do not divide the
    cycle's grid). LINEAR interpolation between the cycle's samples (see :func:`sample`).

    With ``include_end`` the period's last instant P is appended when it is not on the
    grid (the last interval is then shorter); without it the grid stops before P.
    """
    times = stream_times(period, rate_hz, 1)
    end = period.period
    if include_end and end - times[-1] > _TIME_SNAP:
        times = np.append(times, end)
    return sample(period, np.minimum(times, end), loop=False)


# Quintic Hermite basis on s in [0, 1], as coefficients of s^0 .. s^5 (rows): the
# weights of y0, h v0, h^2 a0, y1, h v1, h^2 a1 (h the interval's length).
_QUINTIC_BASIS = np.array([
    [1.0, 0.0, 0.0, -10.0, 15.0, -6.0],
    [0.0, 1.0, 0.0, -6.0, 8.0, -3.0],
    [0.0, 0.0, 0.5, -1.5, 1.5, -0.5],
    [0.0, 0.0, 0.0, 10.0, -15.0, 6.0],
    [0.0, 0.0, 0.0, -4.0, 7.0, -3.0],
    [0.0, 0.0, 0.0, 0.5, -1.0, 0.5],
])


def _quintic_joints(period: RosPeriod, times: np.ndarray):
    """Joint (position, velocity, acceleration) at ``times`` in [0, P]: on each interval
    of the period's grid, the quintic that matches the position, velocity and
    acceleration samples at both ends, and its first two derivatives. The samples are
    the splines' exact values; a piecewise cubic (the spline between its knots) is
    reproduced to rounding, derivatives included, and a time on a node gets that node's
    samples exactly."""
    i0, w = _cells(period.t, times)
    h = (period.t[i0 + 1] - period.t[i0])[:, None]
    s, p = w[:, None], np.arange(6)
    ends = [period.position[i0], period.velocity[i0], period.acceleration[i0],
            period.position[i0 + 1], period.velocity[i0 + 1], period.acceleration[i0 + 1]]
    order = (0, 1, 2, 0, 1, 2)  # time derivative each end value stands for
    out = []
    for d, falling in enumerate((np.ones(6), p, p * (p - 1))):  # d^d/ds^d of s^p
        weights = np.where(p >= d, falling * s ** np.maximum(p - d, 0), 0.0) @ _QUINTIC_BASIS.T
        out.append(sum(weights[:, k:k + 1] * h ** (order[k] - d) * ends[k] for k in range(6)))
    return tuple(out)


def trajectory_period(period: RosPeriod, rate_hz: float) -> RosPeriod:
    """One period as the JointTrajectory carries it: the points k / rate_hz, k = 0, 1, ...
    below P, and P itself (so that a looped trajectory closes; the last interval may be
    shorter), as :func:`resample` with ``include_end``.

    Joint positions, velocities and accelerations are the splines' own values at those
    instants: the quintic Hermite interpolant of the period's exact position, velocity
    and acceleration samples (:func:`_quintic_joints`), not a linear interpolation and
    not finite differences; at instants on the period's grid they are its samples
    exactly. Effort and the other fields are interpolated linearly (:func:`sample`).
    """
    coarse = resample(period, rate_hz, include_end=True)
    position, velocity, acceleration = _quintic_joints(period, coarse.t)
    return replace(coarse, position=_readonly(position), velocity=_readonly(velocity),
                   acceleration=_readonly(acceleration))


# --------------------------------------------------------------------------- messages
def time_msg(ns: int) -> dict:
    """builtin_interfaces/Time (or Duration) from integer nanoseconds (>= 0)."""
    ns = int(ns)
    if ns < 0:
        raise ValueError(f"time must be >= 0 ns, got {ns}")
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def seconds_to_ns(t: float) -> int:
    """Seconds to integer nanoseconds, rounded to the nearest."""
    return int(round(float(t) * 1e9))


def _header(stamp_ns: int, frame_id: str) -> dict:
    return {"stamp": time_msg(stamp_ns), "frame_id": frame_id}


def _floats(row) -> list:
    return [float(x) for x in row]


def joint_state_msg(period: RosPeriod, i: int, stamp_ns: int) -> dict:
    """sensor_msgs/JointState of sample i: position, velocity, effort of the 6 joints."""
    return {
        "header": _header(stamp_ns, ""),
        "name": list(period.joint_names),
        "position": _floats(period.position[i]),
        "velocity": _floats(period.velocity[i]),
        "effort": _floats(period.effort[i]),
    }


def wrench_msg(period: RosPeriod, i: int, stamp_ns: int, side: str) -> dict:
    """geometry_msgs/WrenchStamped of foot ``side`` ('l' or 'r') at sample i, in its
    sole frame about the sole origin."""
    if side not in ("l", "r"):
        raise ValueError(f"side must be 'l' or 'r', got {side!r}")
    w = (period.l_wrench if side == "l" else period.r_wrench)[i]
    frame = L_SOLE_FRAME if side == "l" else R_SOLE_FRAME
    return {
        "header": _header(stamp_ns, frame),
        "wrench": {
            "force": {"x": float(w[0]), "y": float(w[1]), "z": float(w[2])},
            "torque": {"x": float(w[3]), "y": float(w[4]), "z": float(w[5])},
        },
    }


def odometry_msg(period: RosPeriod, i: int, stamp_ns: int) -> dict:
    """nav_msgs/Odometry of base_link at sample i: pose in odom, twist in base_link.
    Covariances are zero: this is an exact reference, not an estimate."""
    x, z, pitch = (float(v) for v in period.base_pose[i])
    tw = period.base_twist[i]
    return {
        "header": _header(stamp_ns, ODOM_FRAME),
        "child_frame_id": BASE_FRAME,
        "pose": {
            "pose": {
                "position": {"x": x, "y": 0.0, "z": z},
                "orientation": {"x": 0.0, "y": math.sin(0.5 * pitch), "z": 0.0,
                                "w": math.cos(0.5 * pitch)},
            },
            "covariance": [0.0] * 36,
        },
        "twist": {
            "twist": {
                "linear": {"x": float(tw[0]), "y": float(tw[1]), "z": float(tw[2])},
                "angular": {"x": float(tw[3]), "y": float(tw[4]), "z": float(tw[5])},
            },
            "covariance": [0.0] * 36,
        },
    }


def joint_trajectory_msg(period: RosPeriod, *, stamp_ns: int = 0, frame_id: str = "") -> dict:
    """trajectory_msgs/JointTrajectory content of the whole period, as plain data.

    One point per sample of ``period`` (the node and the bags pass
    :func:`trajectory_period`, the period at ``trajectory_rate_hz``):
    positions, velocities and accelerations (the exact derivatives carried by the
    cycle, so joint_trajectory_controller interpolates quintically) and effort (the
    optimal torques), ``time_from_start`` = t. ``stamp_ns`` = 0 means "start now" for
    joint_trajectory_controller.
    """
    points = [
        {
            "positions": _floats(period.position[i]),
            "velocities": _floats(period.velocity[i]),
            "accelerations": _floats(period.acceleration[i]),
            "effort": _floats(period.effort[i]),
            "time_from_start": time_msg(seconds_to_ns(period.t[i])),
        }
        for i in range(period.n_samples)
    ]
    return {
        "header": _header(stamp_ns, frame_id),
        "joint_names": list(period.joint_names),
        "points": points,
    }


def fill_message(msg, data: dict):
    """Copy a plain-dict message (as built above) into a generated ROS message object
    ``msg`` (e.g. ``sensor_msgs.msg.JointState()``) and return it.

    Duck-typed, no rclpy: nested dicts fill the nested message in place; a list of dicts
    (e.g. JointTrajectory.points) becomes a list of new elements of the type that
    ``msg.get_fields_and_field_types()`` names (``sequence<pkg/Type>``), imported from
    ``pkg.msg``; anything else is assigned as is.
    """
    import importlib
    import re

    types = msg.get_fields_and_field_types()
    for key, value in data.items():
        if key not in types:
            raise AttributeError(f"{type(msg).__name__} has no field {key!r}")
        if isinstance(value, dict):
            fill_message(getattr(msg, key), value)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            m = re.fullmatch(r"sequence<([A-Za-z0-9_]+)/([A-Za-z0-9_]+)(?:, \d+)?>", types[key])
            if m is None:
                raise TypeError(f"field {key!r} of type {types[key]} is not a message sequence")
            cls = getattr(importlib.import_module(f"{m.group(1)}.msg"), m.group(2))
            setattr(msg, key, [fill_message(cls(), item) for item in value])
        else:
            setattr(msg, key, value)
    return msg


__all__ = [
    "JOINT_NAMES", "ODOM_FRAME", "BASE_FRAME", "L_SOLE_FRAME", "R_SOLE_FRAME",
    "WRENCH_FIELDS", "RosPeriod", "ros_period_from_cycle", "ros_period_from_walk", "ros_step_period",
    "concatenate", "junction_mismatch",
    "sample", "resample", "trajectory_period", "stream_times", "joint_state_msg", "wrench_msg",
    "odometry_msg", "joint_trajectory_msg", "fill_message", "time_msg", "seconds_to_ns",
    "paper_relative_angles", "paper_relative_rates", "sole_wrench",
    "base_twist_in_base", "wrap_angle", "DOUBLE_SUPPORT", "SINGLE_SUPPORT",
]
