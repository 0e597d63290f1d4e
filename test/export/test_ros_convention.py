"""Paper -> ROS conversion on the synthetic cycle of synthetic_gait.py (values known by hand)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bipgait_ros.export import ros_convention as rc
from bipgait_ros.gait.cycle import SINGLE_SUPPORT

from synthetic_gait import (  # noqa: E402  (test helper module)
    DT, F1_HEEL, F1_TOE_SS, F2_TOE_DS, FOOT2, KNEE1, KNEE2, N, STEP_LENGTH, STEP_TIME,
    T_DS, U0, make_cycle,
)

L_HIP, L_KNEE, L_ANKLE, R_HIP, R_KNEE, R_ANKLE = range(6)


def j_of(step: int, i: int) -> int:
    """Index in the period of sample i of the cycle in step 0 or 1."""
    if step == 0:
        return i
    assert i >= 1, "step 1's first sample is step 0's last (the junction)"
    return N - 1 + i


def test_joint_names_and_shapes(period):
    assert period.joint_names == (
        "l_hip_pitch", "l_knee_pitch", "l_ankle_pitch",
        "r_hip_pitch", "r_knee_pitch", "r_ankle_pitch",
    )
    m = 2 * N - 1
    assert period.n_samples == m
    for name in ("position", "velocity", "acceleration", "effort", "l_wrench", "r_wrench",
                 "base_twist"):
        assert getattr(period, name).shape == (m, 6), name
    assert period.base_pose.shape == (m, 3)
    # t from 0 to two step times, junction kept once (strictly increasing, uniform).
    assert period.t[0] == 0.0
    assert period.t[-1] == pytest.approx(2 * STEP_TIME, abs=1e-12)
    assert np.allclose(np.diff(period.t), DT, atol=1e-12)
    assert period.period == pytest.approx(2 * STEP_TIME)


def test_arrays_are_read_only(period):
    with pytest.raises(ValueError):
        period.position[0, 0] = 1.0


def test_knee_flexion_positive_on_the_stance_side_of_each_step(period):
    # Step 0: paper leg 1 (knee q5 - q4 = -0.5) is the RIGHT leg, leg 2 (-0.2) the left.
    s0 = slice(0, N)
    assert np.allclose(period.position[s0, R_KNEE], -KNEE1)
    assert np.allclose(period.position[s0, L_KNEE], -KNEE2)
    assert -KNEE1 == 0.5
    # Step 1: legs swap: leg 1 is the LEFT leg.
    s1 = slice(N, 2 * N - 1)
    assert np.allclose(period.position[s1, L_KNEE], 0.5)
    assert np.allclose(period.position[s1, R_KNEE], 0.2)
    # Constant knee angles: zero knee velocity and acceleration.
    assert np.allclose(period.velocity[:, [L_KNEE, R_KNEE]], 0.0)
    assert np.allclose(period.acceleration[:, [L_KNEE, R_KNEE]], 0.0)


def test_hip_and_ankle_signs_and_rates(cycle, period):
    q, dq, ddq = cycle.q, cycle.dq, cycle.ddq
    i = 123
    # Paper relative angles of leg 1 by hand (MODEL.md), ROS = -(paper).
    hip1 = q[i, 3] - q[i, 2] + math.pi
    ankle1 = q[i, 5] - q[i, 4] - math.pi / 2
    assert period.position[j_of(0, i), R_HIP] == pytest.approx(-hip1, abs=1e-12)
    assert period.position[j_of(0, i), R_ANKLE] == pytest.approx(-ankle1, abs=1e-12)
    assert period.position[j_of(1, i), L_HIP] == pytest.approx(-hip1, abs=1e-12)
    # Velocity and acceleration: minus the derivatives of the relative angles.
    assert period.velocity[j_of(0, i), R_HIP] == pytest.approx(-(dq[i, 3] - dq[i, 2]))
    assert period.acceleration[j_of(0, i), R_HIP] == pytest.approx(-(ddq[i, 3] - ddq[i, 2]))
    assert period.velocity[j_of(1, i), R_ANKLE] == pytest.approx(-(dq[i, 8] - dq[i, 7]))
    # Upright hip flexion check: thigh forward of the trunk axis -> paper hip > 0 -> ROS < 0.
    assert hip1 > 0 and period.position[j_of(0, i), R_HIP] < 0


def test_efforts_are_minus_the_paper_torques_on_the_right_side(cycle, period):
    i = 200
    u = cycle.u[i]
    assert np.allclose(period.effort[j_of(0, i), [R_HIP, R_KNEE, R_ANKLE]], -u[0:3])
    assert np.allclose(period.effort[j_of(0, i), [L_HIP, L_KNEE, L_ANKLE]], -u[3:6])
    assert np.allclose(period.effort[j_of(1, i), [L_HIP, L_KNEE, L_ANKLE]], -u[0:3])
    assert np.allclose(period.effort[j_of(1, i), [R_HIP, R_KNEE, R_ANKLE]], -u[3:6])
    assert u[0] == pytest.approx(U0[0] * (1 + 0.1 * math.sin(2 * math.pi * i * DT / STEP_TIME)))


def test_vertical_force_on_flat_foot_is_plus_z_in_sole_frame(period):
    # Step 0, DS: the right foot (leg 1, flat) carries only the heel force (0, 600).
    i = 10
    fx, fy, fz, tx, ty, tz = period.r_wrench[j_of(0, i)]
    assert fz == pytest.approx(F1_HEEL[1])
    assert fx == pytest.approx(0.0) and fy == 0.0
    # Moment about the sole origin of the heel force at r = (-heel_back, 0, 0).
    heel_back = 0.07
    expected = np.cross([-heel_back, 0.0, 0.0], [0.0, 0.0, F1_HEEL[1]])
    assert np.allclose([tx, ty, tz], expected)
    assert ty == pytest.approx(+42.0)          # heel load turns the toe down: about +y


def test_toe_force_moment_sign_by_hand():
    # One flat foot, only a 300 N upward toe force at r = (+0.22, 0, 0) in the sole frame.
    w = rc.sole_wrench(np.array([0.0]), np.zeros((1, 2)), np.array([[0.0, 300.0]]),
                       0.07, 0.22)[0]
    by_hand = np.cross([0.22, 0.0, 0.0], [0.0, 0.0, 300.0])   # = (0, -66, 0)
    assert np.allclose(w[3:], by_hand)
    assert w[4] == pytest.approx(-66.0)          # lifts the toe: rotation about -y
    assert np.allclose(w[:3], [0.0, 0.0, 300.0])


def test_wrenches_of_the_synthetic_gait(period):
    c, s = math.cos(FOOT2), math.sin(FOOT2)
    # Step 0 SS: right foot flat, heel 600 + toe 300 upward.
    j = j_of(0, 300)
    assert period.phase[j] == SINGLE_SUPPORT
    expected_ty = 0.07 * F1_HEEL[1] - 0.22 * F1_TOE_SS[1]     # 42 - 66 = -24
    assert np.allclose(period.r_wrench[j], [0, 0, 900.0, 0, expected_ty, 0])
    assert np.allclose(period.l_wrench[j], 0.0)                 # left foot in the air
    assert not period.l_contact[j] and period.r_contact[j]
    # Step 0 DS: left foot = leg 2, tilted by 0.3 rad, toe force (20, 400) in the world.
    j = j_of(0, 20)
    fx_s = c * F2_TOE_DS[0] + s * F2_TOE_DS[1]                  # rotate into the sole frame
    fz_s = -s * F2_TOE_DS[0] + c * F2_TOE_DS[1]
    tau = np.cross([0.22, 0.0, 0.0], [fx_s, 0.0, fz_s])
    assert np.allclose(period.l_wrench[j], [fx_s, 0.0, fz_s, *tau])
    assert period.l_contact[j] and period.r_contact[j]
    # Step 1: the same loads on the other feet.
    assert np.allclose(period.l_wrench[j_of(1, 300)], [0, 0, 900.0, 0, expected_ty, 0])
    assert np.allclose(period.r_wrench[j_of(1, 300)], 0.0)
    assert np.allclose(period.r_wrench[j_of(1, 20)], [fx_s, 0.0, fz_s, *tau])


def test_air_foot_wrench_is_zero_even_if_the_cycle_holds_a_force(cycle):
    bad = make_cycle()
    forces = bad.forces.copy()
    forces[bad.phase == SINGLE_SUPPORT, 4:8] = 55.0          # garbage on the swing foot
    object.__setattr__(bad, "forces", forces)
    p = rc.ros_period_from_cycle(bad)
    assert np.all(p.l_wrench[j_of(0, 300)] == 0.0)
    assert np.all(p.r_wrench[j_of(1, 300)] == 0.0)


def test_base_pose_swap_and_x_advance(cycle, period):
    i = 250
    x0, z0, p0 = period.base_pose[j_of(0, i)]
    x1, z1, p1 = period.base_pose[j_of(1, i)]
    assert x0 == pytest.approx(cycle.q[i, 0])
    assert x1 == pytest.approx(cycle.q[i, 0] + STEP_LENGTH)
    assert z0 == z1 == pytest.approx(cycle.q[i, 1])
    # Pitch = pi/2 - q3: the trunk leans forward (q3 < pi/2) -> positive pitch.
    assert p0 == pytest.approx(math.pi / 2 - cycle.q[i, 2])
    assert p0 > 0
    # Looping: period p advances x by 2 p step lengths.
    later = rc.sample(period, [period.t[j_of(0, i)] + 3 * period.period])
    assert later.base_pose[0, 0] == pytest.approx(x0 + 6 * STEP_LENGTH)
    assert later.base_pose[0, 1] == pytest.approx(z0)
    assert np.allclose(later.position[0], period.position[j_of(0, i)])


def test_base_twist_in_base_link(cycle, period):
    j = j_of(0, 77)
    i = 77
    pitch = period.base_pose[j, 2]
    # R = R_y(pitch) maps base_link to odom; the twist is R^T v_odom.
    c, s = math.cos(pitch), math.sin(pitch)
    r_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    v_odom = np.array([cycle.dq[i, 0], 0.0, cycle.dq[i, 1]])
    assert np.allclose(period.base_twist[j, :3], r_y.T @ v_odom)
    assert np.allclose(period.base_twist[j, 3:], [0.0, -cycle.dq[i, 2], 0.0])
    # The quaternion of the Odometry message turns base z toward +x (forward lean).
    msg = rc.odometry_msg(period, j, 0)
    o = msg["pose"]["pose"]["orientation"]
    assert o["x"] == 0.0 and o["z"] == 0.0
    assert o["y"] == pytest.approx(math.sin(pitch / 2))
    assert o["w"] == pytest.approx(math.cos(pitch / 2))
    assert msg["header"]["frame_id"] == "odom" and msg["child_frame_id"] == "base_link"
    assert len(msg["pose"]["covariance"]) == 36


def test_junction_mismatch_reports_the_synthetic_gait_as_not_periodic(cycle, period):
    m = rc.junction_mismatch(cycle)
    # The synthetic knees differ between legs (0.5 vs 0.2): the swap shows at least that,
    # and the thighs swing in opposite phase (+-0.2 rad at t = 0 and T): 0.4 on the hips.
    assert m["position"] == pytest.approx(0.4, abs=1e-9)
    assert set(m) == {"position", "velocity", "acceleration", "effort", "base_pose",
                      "base_rate"}


def test_sample_on_divisor_rate_reproduces_the_grid(period):
    r = rc.resample(period, 200.0)
    assert r.n_samples == int(round(period.period * 200)) + 1
    assert np.array_equal(r.position, period.position[::5])
    assert np.array_equal(r.l_wrench, period.l_wrench[::5])
    assert r.t[-1] == pytest.approx(period.period)


def test_resample_non_divisor_rate_is_linear(period):
    r = rc.resample(period, 300.0)
    k = np.arange(int(np.ceil(period.period * 300 - 1e-6)))
    expected_t = np.append(k / 300.0, period.period)
    assert np.allclose(r.t, expected_t)
    for col in range(6):
        assert np.allclose(r.position[:, col], np.interp(r.t, period.t, period.position[:, col]))
        assert np.allclose(r.effort[:, col], np.interp(r.t, period.t, period.effort[:, col]))
    assert np.allclose(r.base_pose[:, 0], np.interp(r.t, period.t, period.base_pose[:, 0]))
    # 1/300 s after the start is between grid samples 3 and 4.
    t1 = 1.0 / 300.0
    w = (t1 - 3 * DT) / DT
    assert r.position[1, R_HIP] == pytest.approx(
        (1 - w) * period.position[3, R_HIP] + w * period.position[4, R_HIP])


def test_stream_times_half_open(period):
    ts = rc.stream_times(period, 200.0, n_periods=2)
    assert len(ts) == 400 and ts[0] == 0.0 and ts[-1] == pytest.approx(2 * period.period - 0.005)
    with pytest.raises(ValueError):
        rc.stream_times(period, 0.0)
    with pytest.raises(ValueError):
        rc.stream_times(period, 100.0, n_periods=0)


def test_joint_trajectory_content(period):
    msg = rc.joint_trajectory_msg(period, stamp_ns=5_000_000_123)
    assert msg["joint_names"] == list(rc.JOINT_NAMES)
    assert msg["header"]["stamp"] == {"sec": 5, "nanosec": 123}
    pts = msg["points"]
    assert len(pts) == period.n_samples
    assert pts[0]["time_from_start"] == {"sec": 0, "nanosec": 0}
    assert pts[-1]["time_from_start"] == {"sec": 1, "nanosec": 0}
    assert pts[500]["time_from_start"] == {"sec": 0, "nanosec": 500_000_000}
    j = 321
    assert pts[j]["positions"] == pytest.approx(list(period.position[j]))
    assert pts[j]["velocities"] == pytest.approx(list(period.velocity[j]))
    assert pts[j]["accelerations"] == pytest.approx(list(period.acceleration[j]))
    assert pts[j]["effort"] == pytest.approx(list(period.effort[j]))
    assert all(type(v) is float for v in pts[j]["positions"])


def test_bad_cycle_is_refused(cycle):
    bad = make_cycle()
    object.__setattr__(bad, "q", bad.q[:-1])
    with pytest.raises(ValueError, match="shape"):
        rc.ros_period_from_cycle(bad)
    bad = make_cycle()
    object.__setattr__(bad, "t_ss", bad.t_ss + 0.1)
    with pytest.raises(ValueError, match="spans"):
        rc.ros_period_from_cycle(bad)
    bad = make_cycle()
    object.__setattr__(bad, "phase", bad.phase + 5)
    with pytest.raises(ValueError, match="phase"):
        rc.ros_period_from_cycle(bad)


def test_fill_message_builds_real_ros_messages(period):
    """The plain dicts fill the generated message classes (importable without rclpy)."""
    sensor_msgs = pytest.importorskip("sensor_msgs.msg")
    geometry_msgs = pytest.importorskip("geometry_msgs.msg")
    nav_msgs = pytest.importorskip("nav_msgs.msg")
    trajectory_msgs = pytest.importorskip("trajectory_msgs.msg")
    js = rc.fill_message(sensor_msgs.JointState(), rc.joint_state_msg(period, 7, 3_000_000_001))
    assert list(js.name) == list(rc.JOINT_NAMES)
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (3, 1)
    assert np.allclose(js.position, period.position[7])
    w = rc.fill_message(geometry_msgs.WrenchStamped(), rc.wrench_msg(period, 7, 0, "r"))
    assert w.header.frame_id == "r_sole" and w.wrench.force.z == pytest.approx(600.0)
    od = rc.fill_message(nav_msgs.Odometry(), rc.odometry_msg(period, 7, 0))
    assert od.child_frame_id == "base_link" and len(od.pose.covariance) == 36
    tr = rc.fill_message(trajectory_msgs.JointTrajectory(), rc.joint_trajectory_msg(period))
    assert len(tr.points) == period.n_samples
    assert type(tr.points[0]).__name__ == "JointTrajectoryPoint"
    assert tr.points[-1].time_from_start.sec == 1
    assert np.allclose(tr.points[9].accelerations, period.acceleration[9])
    with pytest.raises(AttributeError):
        rc.fill_message(sensor_msgs.JointState(), {"nope": 1})
