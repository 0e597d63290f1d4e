"""Splines (section 5.1) and transition postures (eqs. 36-51), without solving."""
import casadi as ca
import numpy as np
import pytest

from bipgait_ros.gait.guess import initial_guess
from bipgait_ros.gait.nlp import GaitNLP
from bipgait_ros.gait.phases import Phases
from bipgait_ros.gait.splines import ClampedSpline, gauss_legendre_points
from bipgait_ros.gait.transitions import SWAP, transition_postures


@pytest.fixture(scope="module")
def nlp(robot):
    return GaitNLP(robot)


def test_spline_interpolates_knots_and_end_slopes():
    rng = np.random.default_rng(0)
    for n in (3, 5, 9):
        s = ClampedSpline(n)
        p = rng.standard_normal(n + 2)
        assert np.allclose(s.basis(s.knots) @ p, p[:n], atol=1e-12)
        assert s.basis([0.0], 1) @ p == pytest.approx(p[n], abs=1e-12)
        assert s.basis([1.0], 1) @ p == pytest.approx(p[n + 1], abs=1e-12)


def test_spline_is_c2_at_interior_knots():
    s = ClampedSpline(6)
    p = np.random.default_rng(1).standard_normal(8)
    eps = 1e-10
    for knot in s.knots[1:-1]:
        for d in (0, 1, 2):
            left = s.basis([knot - eps], d) @ p
            right = s.basis([knot + eps], d) @ p
            assert left == pytest.approx(right, abs=1e-5)  # O(eps * third derivative)
        # the third derivative jumps in general: it is a cubic spline, not a polynomial
    d2 = s.basis(np.linspace(0, 1, 501), 2) @ p
    d1 = s.basis(np.linspace(0, 1, 501), 1) @ p
    assert np.allclose(np.gradient(d1, 1 / 500)[5:-5], d2[5:-5], atol=1e-2 * np.abs(d2).max())


def test_spline_reproduces_cubics_exactly():
    s = ClampedSpline(5)
    f = lambda t: 1 - 2 * t + 3 * t**2 - 0.5 * t**3  # noqa: E731
    df = lambda t: -2 + 6 * t - 1.5 * t**2  # noqa: E731
    p = np.concatenate([f(s.knots), [df(0.0), df(1.0)]])
    tau = np.linspace(0, 1, 37)
    assert np.allclose(s.basis(tau) @ p, f(tau), atol=1e-12)
    assert np.allclose(s.basis(tau, 2) @ p, 6 - 3 * tau, atol=1e-10)


def test_gauss_points_integrate_polynomials():
    nodes, weights = gauss_legendre_points(4, 3)
    assert weights.sum() == pytest.approx(1.0)
    assert np.sum(weights * nodes**5) == pytest.approx(1 / 6, rel=1e-12)


def test_transition_postures_contacts_and_velocities(robot, nlp):
    kin = nlp.dyn.kin
    l_f = robot.foot_geometry.sole_length
    rng = np.random.default_rng(2)
    for _ in range(10):
        speed = rng.uniform(0.3, 1.5)
        w = initial_guess(nlp, speed)
        x_b = w[nlp.slices["x_b"]] + 0.02 * rng.standard_normal(14)
        x_b[3] = abs(x_b[3])
        x_b[7] = -abs(x_b[7])
        l_s = speed * (w[0] + w[1])
        tp = transition_postures(kin, x_b, l_s)
        q_i, dq_i, q_m, dq_m, q_f, dq_f = (np.array(ca.DM(v)).ravel() for v in
                                           (tp.q_i, tp.dq_i, tp.q_m, tp.dq_m, tp.q_f, tp.dq_f))
        point = lambda f, q, leg: np.array(ca.DM(f(q, leg))).ravel()  # noqa: E731
        # (i): front heel at the origin, rear foot flat with its toe at l_F - l_s
        assert np.allclose(point(kin.heel, q_i, 1), 0.0, atol=1e-12)
        assert np.allclose(point(kin.toe, q_i, 2), [l_f - l_s, 0.0], atol=1e-9)
        assert np.allclose(point(kin.heel, q_i, 2), [-l_s, 0.0], atol=1e-9)
        # (m): front foot flat at the origin, rear toe at its ground point
        assert np.allclose(point(kin.heel, q_m, 1), 0.0, atol=1e-12)
        assert np.allclose(point(kin.toe, q_m, 1), [l_f, 0.0], atol=1e-12)
        assert np.allclose(point(kin.toe, q_m, 2), [l_f - l_s, 0.0], atol=1e-9)
        # (f) is (i) with legs swapped, shifted by l_s: swing heel lands at l_s
        assert np.allclose(point(kin.heel, q_f, 2), [l_s, 0.0], atol=1e-9)
        assert np.allclose(q_f[list(SWAP)][2:], q_i[2:], atol=1e-12)
        # Impactless: contact points touching or leaving the ground have zero velocity.
        q_sym, dq_sym = ca.SX.sym("q", 9), ca.SX.sym("dq", 9)
        speeds = ca.Function("v", [q_sym, dq_sym], [
            ca.jtimes(kin.heel(q_sym, 1), q_sym, dq_sym), ca.jtimes(kin.toe(q_sym, 2), q_sym, dq_sym),
            ca.jtimes(kin.ankle(q_sym, 1), q_sym, dq_sym), ca.jtimes(kin.ankle(q_sym, 2), q_sym, dq_sym)])
        v_heel1, v_toe2, v_ankle1, v_ankle2 = (np.array(v).ravel() for v in speeds(q_i, dq_i))
        assert np.allclose(v_heel1, 0.0, atol=1e-12)   # eq. (45)
        assert np.allclose(v_ankle2, 0.0, atol=1e-12)  # eq. (42)
        assert dq_i[8] == 0.0
        v_heel1, v_toe2, v_ankle1, v_ankle2 = (np.array(v).ravel() for v in speeds(q_m, dq_m))
        assert np.allclose(v_ankle1, 0.0, atol=1e-12)  # eq. (47)
        assert np.allclose(v_toe2, 0.0, atol=1e-12)    # eq. (49)
        assert dq_m[5] == 0.0
        # minimal norm (eq. 46): no other heel-fixing rates are smaller
        jac = np.array(ca.DM(ca.Function("j", [q_sym], [ca.jacobian(kin.hip_from_heel(
            ca.DM.zeros(2), q_sym[3], q_sym[4], q_sym[5]), q_sym[3:6])])(q_i)))
        null = np.linalg.svd(jac)[2][-1]
        assert abs(null @ dq_i[3:6]) < 1e-9


def test_ds_configuration_closes_exactly(nlp):
    """Within the rear leg's reach, the DS coordinates close both loops (eq. 10) exactly."""
    dyn = nlp.dyn
    phases = Phases(dyn)
    rng = np.random.default_rng(3)
    for speed in (0.4, 0.8, 1.3):
        w = initial_guess(nlp, speed)
        l_s = speed * (w[0] + w[1])
        for qc in w[nlp.slices["ds_knots"]].reshape(-1, 5):
            qc = qc + 0.01 * rng.standard_normal(5)
            q = np.array(ca.DM(phases.ds_configuration(qc, l_s))).ravel()
            phi_r, phi_f, _, _ = dyn.closure(q, l_s)
            assert np.abs(np.array(phi_r)).max() < 1e-12 and np.abs(np.array(phi_f)).max() < 1e-12
            assert q[7] - q[6] < 0  # knee forward (eq. 33)


def test_initial_guess_is_kinematically_consistent_and_obeys_the_speed_relation(nlp):
    for speed in (0.4, 1.3):
        w = initial_guess(nlp, speed)
        z = nlp.lift(w, speed)
        g = np.array(nlp.constraints(z, speed)).ravel()
        lifting = nlp.g_family == "spline_lifting"
        assert np.abs(g[lifting]).max() < 1e-10
        _, (t_ds, t_ss), l_rear, l_s = nlp.evaluate_spline_data(w, speed)
        assert l_rear == l_s  # a cycle's rear foot was placed by a step of its own length
        assert float(l_s) == pytest.approx(speed * (float(t_ds) + float(t_ss)), rel=1e-12)  # eq. (52)
        geometry = np.isin(nlp.g_family, ["joint_bounds", "swing_clearance", "foot_ground", "step_length"])
        assert np.all(g[geometry] >= nlp.lbg[geometry] - 1e-9)
        assert np.all(g[geometry] <= nlp.ubg[geometry] + 1e-9)


def test_bspline_basis_is_local_and_spans_the_same_splines():
    """The lifted control points (nlp.py) describe exactly the clamped splines."""
    tau = np.linspace(0.0, 1.0, 97)
    for n in (3, 5, 9):
        s = ClampedSpline(n)
        k = s.control_map()
        for d in (0, 1, 2):
            local = s.local_basis(tau, d)
            assert (np.count_nonzero(local, axis=1) <= 4).all()
            assert np.allclose(s.basis(tau, d) @ k, local, atol=1e-12 * 10 ** d * (n - 1) ** d)
        assert np.linalg.cond(k) < 100.0


@pytest.fixture(scope="module")
def derivative_point(nlp):
    """A perturbed guess with random multipliers and CasADi's own AD of the whole SX
    graph there: f, grad f, g, jac g, triu(hess L)."""
    rng = np.random.default_rng(3)
    speed = 0.9
    z = nlp.lift(initial_guess(nlp, speed), speed) + 1e-3 * rng.standard_normal(nlp.n_z)
    lam_f, lam_g = 0.7, rng.standard_normal(len(nlp.lbg))
    x, p = nlp.nlp["x"], nlp.nlp["p"]
    f, g = nlp.nlp["f"], nlp.nlp["g"]
    sf, sg = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
    reference = ca.Function("reference", [x, p, sf, sg], [
        f, ca.gradient(f, x), g, ca.jacobian(g, x), ca.triu(ca.hessian(sf * f + ca.dot(sg, g), x)[0])])
    values = [np.array(ca.densify(v)) for v in reference(z, speed, lam_f, lam_g)]
    return (z, speed, lam_f, lam_g), values


@pytest.mark.parametrize("compile_blocks, directory", [(True, None), (False, None), (True, "/proc/bipgait")],
                         ids=["compiled", "virtual-machine", "unwritable-compile-dir"])
def test_structured_derivatives_equal_casadis_own(nlp, derivative_point, compile_blocks, directory):
    """derivatives.py's assembled gradient, Jacobian and Hessian equal CasADi's, compiled
    or not; an unwritable compile directory falls back to CasADi's virtual machine."""
    from bipgait_ros.gait.derivatives import StructuredDerivatives

    d = StructuredDerivatives(nlp, compile_dir=directory, compile=compile_blocks)
    # gcc is on every machine of this project's kind; /proc takes no new directories
    assert d.compiled == (compile_blocks and directory is None)
    (z, speed, lam_f, lam_g), reference = derivative_point
    f_val, grad = d.grad_f(z, speed)
    g_val, jac = d.jac_g(z, speed)
    hess = d.hess_lag(z, speed, lam_f, lam_g)
    close_to(reference, f_val, grad, g_val, jac, hess)
    close_to([reference[0], reference[2]], d.f(z, speed), d.g(z, speed))

    # the NLP restricted to some rows (constraint screening): the same rows of g and of
    # the Jacobian, and the Hessian with the other rows' multipliers zero
    rows = np.arange(0, nlp.lbg.size, 7)
    restricted, options = d.restricted(rows)
    whole, whole_options = d.restricted()
    lam_rows = np.zeros_like(lam_g)
    lam_rows[rows] = lam_g[rows]
    hess_rows = np.array(ca.densify(options["hess_lag"](z, speed, lam_f, lam_g[rows])))
    hess_ref = np.array(ca.densify(d.hess_lag(z, speed, lam_f, lam_rows)))
    assert np.abs(hess_rows - hess_ref).max() <= 1e-10 * max(np.abs(hess_ref).max(), 1.0)
    g_jac_rows = options["jac_g"](z, speed)
    close_to([reference[0], reference[2][rows], reference[3][rows]], restricted(z, speed)[0],
             restricted(z, speed)[1], g_jac_rows[1])
    close_to([reference[2][rows]], g_jac_rows[0])
    close_to([reference[0], reference[2]], *whole(z, speed))
    assert whole_options["hess_lag"] is d.hess_lag


def close_to(reference, *ours):
    """Each of ``ours`` equals its ``reference`` to 1e-10 of the latter's largest entry."""
    assert len(ours) == len(reference)
    for value, ref in zip(ours, reference):
        value = np.array(ca.densify(value))
        assert value.shape == ref.shape
        assert np.abs(value - ref).max() <= 1e-10 * max(np.abs(ref).max(), 1.0)
