"""Checks of the biped's physics (issue 3): every assertion can fail on a wrong model."""
import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bipgait_ros.model.dynamics import SS_COORDS, BipedDynamics
from bipgait_ros.model.kinematics import Kinematics

UPRIGHT = np.array([0.0, 0.9, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0, -np.pi / 2, -np.pi / 2, 0.0])


@pytest.fixture(scope="module")
def dyn(robot):
    return BipedDynamics(robot)


def random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (UPRIGHT + 0.4 * rng.standard_normal(9), rng.standard_normal(9), 3.0 * rng.standard_normal(9))


def arr(x):
    return np.array(x, dtype=float).squeeze()


def test_mass_matrix_symmetric_positive_definite(dyn):
    for q, _, _ in random_states(30):
        m = arr(dyn.mass(q))
        assert np.allclose(m, m.T, atol=1e-12)
        assert np.linalg.eigvalsh(m).min() > 1e-3


def test_power_balance_mdot_minus_2c(dyn):
    """dq^T (dM/dt dq - 2 C(q, dq)) = 0: the Coriolis terms do no work (skew-symmetry)."""
    qs, dqs = ca.SX.sym("q", 9), ca.SX.sym("dq", 9)
    mdot = ca.Function("mdot", [qs, dqs], [ca.jtimes(dyn.mass(qs), qs, dqs)])
    for q, dq, _ in random_states(20, seed=1):
        md = arr(mdot(q, dq))
        c = arr(dyn.coriolis(q, dq))
        scale = abs(dq @ md @ dq) + 1.0
        assert abs(dq @ (md @ dq - 2.0 * c)) < 1e-10 * scale
        # and C is not trivially zero
        assert np.linalg.norm(c) > 1e-3


def test_passive_flight_conserves_energy(dyn):
    q0, dq0, _ = next(random_states(1, seed=2))

    def rhs(_, x):
        q, dq = x[:9], x[9:]
        ddq = np.linalg.solve(arr(dyn.mass(q)), -arr(dyn.coriolis(q, dq)) - arr(dyn.gravity(q)))
        return np.concatenate([dq, ddq])

    sol = solve_ivp(rhs, (0.0, 1.0), np.concatenate([q0, dq0]), method="DOP853",
                    rtol=1e-12, atol=1e-12, dense_output=True)
    assert sol.success
    energies = [sum(float(e) for e in dyn.energy(x[:9], x[9:])) for x in sol.y.T]
    t0, v0 = (float(e) for e in dyn.energy(q0, dq0))
    scale = abs(t0) + abs(v0)
    assert max(abs(e - energies[0]) for e in energies) < 1e-6 * scale
    # The motion is not trivial: the configuration changed.
    assert np.linalg.norm(sol.y[:9, -1] - q0) > 0.5


def test_free_fall_from_rest(dyn, robot):
    for q, _, _ in random_states(10, seed=3):
        ddq = np.linalg.solve(arr(dyn.mass(q)), -arr(dyn.gravity(q)))
        expected = np.zeros(9)
        expected[1] = -robot.gravity
        assert np.allclose(ddq, expected, atol=1e-10)


def central_difference(f, x, h=1e-6):
    cols = []
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = h
        cols.append((arr(f(x + e)) - arr(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def test_closure_jacobians_match_finite_differences(dyn):
    for q, _, _ in random_states(5, seed=4):
        _, _, j_r, j_f = dyn.closure(q, 0.5)
        fd_r = central_difference(lambda x: dyn.closure(x, 0.5)[0], q)
        fd_f = central_difference(lambda x: dyn.closure(x, 0.5)[1], q)
        assert np.allclose(arr(j_r), fd_r, atol=1e-8)
        assert np.allclose(arr(j_f), fd_f, atol=1e-8)


@pytest.mark.parametrize("name", ["ds_pinv", "ds_torque_optimal", "ss_reduced"])
def test_inverse_dynamics_jacobians_match_finite_differences(dyn, name):
    f = getattr(dyn, name)
    n = f.size1_in(0)
    x = ca.SX.sym("x", 3 * n)
    out = ca.vertcat(*[ca.vec(o) for o in f.call([x[:n], x[n:2 * n], x[2 * n:]])])
    flat = ca.Function("flat", [x], [out])
    jac = ca.Function("jacobian_of_f", [x], [ca.jacobian(out, x)])
    for q, dq, ddq in random_states(3, seed=5):
        if n == 6:
            q, dq, ddq = q[list(SS_COORDS)], dq[list(SS_COORDS)], ddq[list(SS_COORDS)]
        x0 = np.concatenate([q, dq, ddq])
        exact = arr(jac(x0))
        fd = central_difference(flat, x0)
        assert np.allclose(exact, fd, rtol=1e-5, atol=1e-4 * np.abs(exact).max())


def test_ds_solutions_satisfy_eq14_and_torque_optimal_is_better(dyn):
    for q, dq, ddq in random_states(30, seed=6):
        a = arr(dyn.ds_matrix(q))
        b = arr(dyn.bias(q, dq, ddq))
        u_p = arr(dyn.ds_pinv(q, dq, ddq))
        u_o = arr(dyn.ds_torque_optimal(q, dq, ddq))
        assert np.abs(a @ u_p - b).max() < 1e-9 * (1 + np.abs(b).max())
        assert np.abs(a @ u_o - b).max() < 1e-9 * (1 + np.abs(b).max())
        # minimal norm of u* (eq. 16): no other solution has a smaller |u*|
        assert u_p @ u_p <= u_o @ u_o + 1e-9
        w = dyn.W
        assert u_o[:6] @ w @ u_o[:6] <= u_p[:6] @ w @ u_p[:6] + 1e-9
        # optimality on the line: moving along ker A only increases u^T W u
        n = np.linalg.svd(a)[2][-1]
        for step in (-1e-3, 1e-3):
            v = u_o + step * n
            assert v[:6] @ w @ v[:6] >= u_o[:6] @ w @ u_o[:6] - 1e-9


def test_ds_pinv_and_null_projector_equal_the_dense_formulas(dyn):
    """The structured solve is exactly eq. (16): A^T (A A^T)^-1 B, and P = I - A^+ A."""
    for q, dq, ddq in random_states(30, seed=9):
        a = arr(dyn.ds_matrix(q))
        b = arr(dyn.bias(q, dq, ddq))
        dense = a.T @ np.linalg.solve(a @ a.T, b)
        assert np.allclose(arr(dyn.ds_pinv(q, dq, ddq)), dense, rtol=0.0, atol=1e-9 * np.abs(dense).max())
        assert np.allclose(arr(dyn.ds_null(q)), np.eye(10) - np.linalg.pinv(a) @ a, atol=1e-9)


def test_ss_reduced_model_equals_flying_model_with_contacts(dyn):
    for q, dq, ddq in random_states(20, seed=7):
        idx = list(SS_COORDS)
        qs, dqs, ddqs = q[idx], dq[idx], ddq[idx]
        u, _, contact = dyn.ss_reduced(qs, dqs, ddqs)
        u_f, contact_f = dyn.ss_flying(*dyn.ss_embedding(qs, dqs, ddqs))
        assert np.allclose(arr(u), arr(u_f), rtol=1e-9, atol=1e-8)
        assert np.allclose(arr(contact), arr(contact_f), rtol=1e-9, atol=1e-8)


def test_ss_embedding_keeps_stance_foot_flat_at_the_origin(dyn, robot):
    kin = Kinematics(robot)
    for q, dq, ddq in random_states(5, seed=8):
        idx = list(SS_COORDS)
        qf, dqf, _ = (arr(v) for v in dyn.ss_embedding(q[idx], dq[idx], ddq[idx]))
        assert np.allclose(arr(kin.heel(qf, 1)), [0.0, 0.0], atol=1e-12)
        assert np.allclose(arr(kin.toe(qf, 1)), [robot.foot_geometry.sole_length, 0.0], atol=1e-12)
        # the heel does not move: J_heel dq = 0
        j = arr(dyn.closure(qf, 0.5)[3])
        assert np.allclose(j @ dqf, 0.0, atol=1e-12)


def test_static_upright_stance_matches_hand_computation(dyn):
    """Both feet flat side by side, legs straight, at rest; leg 1 carries the weight.

    Hand computation from Table I (not from the model). Link frames of a vertical leg
    point down (x) and forward (y = +x world); the trunk's points up (x) and backward
    (y = -x world). Horizontal CoG offsets from the joint below/above:
    trunk -0.029 (behind the hip), thigh -0.005, shin +0.005, foot +0.045 ahead of its
    ankle. Moments are counter-clockwise positive, about the named joint.
    """
    g = 9.81
    m_trunk, m_thigh, m_shin, m_foot = 66.11, 10.9, 6.11, 2.34
    x_trunk, x_thigh, x_shin, x_foot = -0.029, -0.005, 0.005, 0.045
    # Swing leg 2 hangs from its hip: u7 balances its gravity moment -g sum(m x).
    u7 = g * (m_thigh * x_thigh + m_shin * x_shin + m_foot * x_foot)
    u8 = g * (m_shin * x_shin + m_foot * x_foot)
    u9 = g * m_foot * x_foot
    # The trunk: its gravity moment about the hip is -g m x; the hips act -u4 - u7 on it.
    u4 = -g * m_trunk * x_trunk - u7
    # Stance ankle: everything above it (all but foot 1), about the ankle, acts -u6 on the shin.
    sum_mx = m_trunk * x_trunk + 2 * m_thigh * x_thigh + 2 * m_shin * x_shin + m_foot * x_foot
    u6 = -g * sum_mx
    # Stance knee: everything above the stance knee (trunk, thigh 1, leg 2).
    u5 = -g * (m_trunk * x_trunk + 2 * m_thigh * x_thigh + m_shin * x_shin + m_foot * x_foot)
    expected = np.array([u4, u5, u6, u7, u8, u9])
    qs = UPRIGHT[list(SS_COORDS)]
    u, f_o6, contact = (arr(v) for v in dyn.ss_reduced(qs, np.zeros(6), np.zeros(6)))
    assert np.allclose(u, expected, atol=1e-9)
    assert u6 == pytest.approx(18.244, abs=1e-3)  # the hand value, written out
    total = 104.81 * g
    assert contact[1] + contact[2] == pytest.approx(total, rel=1e-9)
    assert contact[0] == pytest.approx(0.0, abs=1e-9)
    assert f_o6[1] == pytest.approx((104.81 - m_foot) * g, rel=1e-9)


def test_leg_inverse_kinematics_round_trip_knee_forward(robot):
    kin = Kinematics(robot)
    rng = np.random.default_rng(9)
    for _ in range(20):
        q = UPRIGHT.copy()
        q[3] = -np.pi / 2 + rng.uniform(-0.6, 0.8)
        q[4] = q[3] - rng.uniform(0.05, 1.5)  # knee flexed forward
        hip, ankle = arr(kin.hip(q)), arr(kin.ankle(q, 1))
        thigh, shin = kin.leg_ik(hip, ankle)
        assert float(thigh) == pytest.approx(q[3], abs=1e-9)
        assert float(shin) == pytest.approx(q[4], abs=1e-9)
        # eq. (39): the hip back from the heel with the same angles
        heel = arr(kin.heel(q, 1))
        assert np.allclose(arr(kin.hip_from_heel(heel, q[3], q[4], q[5])), hip, atol=1e-12)
