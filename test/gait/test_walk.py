"""Walks (issue 10): transition steps between cycles, junction continuity, refusals, the
step store and the packaged start and stop steps.

One module fixture takes the cycles at 0.4 and 0.5 m/s from the seed table and solves
the transition between them (a few tens of seconds); the tests read those results. The
start and stop steps are the packaged ones (bipgait_ros/data/steps), re-verified.
"""
import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
import yaml

from bipgait_ros.gait.nlp import BOUNDED_STEP, CYCLE_STEP, FAMILIES, STOP_STEP, GaitNLP
from bipgait_ros.gait.pipeline import GaitFailure
from bipgait_ros.gait.phases import Phases
from bipgait_ros.gait.step_cache import StepStore, packaged_step_dir, step_key
from bipgait_ros.gait.multipliers import carried_multipliers
from bipgait_ros.gait.steps import BoundaryState, Step, StepSolvers, rest_stance, transition_problem
from bipgait_ros.gait.transitions import SWAP
from bipgait_ros.gait.verify import TOLERANCES
from bipgait_ros.gait.walk import JUNCTION_FAMILIES, Walk, WalkError, WalkPlanner, parse_plan
from bipgait_ros.model.dynamics import BipedDynamics
from bipgait_ros.model.robot import load_robot
from bipgait_ros.service.settings import packaged_robot_file


@pytest.fixture(scope="module")
def solved(walk_planner):
    """The cycles from the packaged seed table (0-1 iterations each: the session's
    walk_planner's, with its solvers, rather than the same set-up and solves again), the
    transition solved (a planner without stored steps)."""
    planner = WalkPlanner(walk_planner.solvers, store=StepStore(None, packaged=()))
    a, b = walk_planner.cycle(0.4), walk_planner.cycle(0.5)
    planner.cycles.update({0.4: a, 0.5: b})
    return planner.solvers, a, b, planner.transition(0.4, 0.5)


def test_step_kinds_share_the_cycle_layout_and_differ_only_at_their_ends():
    robot = load_robot()
    cycle, bounded, stop = (GaitNLP(robot, kind=k) for k in (CYCLE_STEP, BOUNDED_STEP, STOP_STEP))
    assert cycle.slices["x_b"] == slice(2, 16) and cycle.n_p == 1  # FORMULATION 2 unchanged
    assert bounded.phase_keys == ("double_support", "single_support")
    assert stop.phase_keys == ("double_support", "single_support", "double_support_2")
    for nlp in (cycle, bounded, stop):  # every kind carries every constraint family
        for family in FAMILIES:  # but the step length, which a non-periodic step is given
            assert np.any(nlp.g_family == family) == (family != "step_length" or nlp is cycle), (nlp.kind.name, family)
    # the given ends replace the periodic junction: 5 DS + 6 SS accelerations, no heel force at (i)
    assert (bounded.g_family == "acceleration_continuity").sum() == 7 + 5 + 6
    assert (bounded.g_family == "switch_forces").sum() == 2
    assert (cycle.g_family == "switch_forces").sum() == 4


def test_transition_is_verified_and_has_the_next_gaits_step_length(solved):
    _, a, b, tr = solved
    assert tr.kind == "transition" and tr.verification["passed"], tr.verification["failures"]
    assert tr.step_length == pytest.approx(b.cycle.step_length, abs=1e-12)
    assert tr.entry.l_rear == pytest.approx(a.cycle.step_length, abs=1e-12)
    # its own durations are free: the mean speed lies between the two gaits' (or near)
    assert 0.3 < tr.figures["speed"] < 0.6


def test_cycle_multipliers_are_carried_to_the_same_rows_of_a_step(solved):
    """A transition starts from gait A's step with A's multipliers (multipliers.py): each
    carried row is the cycle's row of the same quantity at the same instant."""
    solvers, a, b, tr = solved
    cycle, bounded = solvers.nlp(CYCLE_STEP), solvers.nlp(BOUNDED_STEP)
    for nlp in (cycle, bounded):
        assert len(set(nlp.row_identities)) == len(nlp.lbg)
    lam_x, lam_g = a.solution.lam_x, a.solution.lam_g
    same_x, same_g = carried_multipliers(cycle, cycle, lam_x, lam_g)
    assert np.array_equal(same_g, lam_g) and np.array_equal(same_x, lam_x)

    problem = transition_problem(solvers, a, b)
    carried_x, carried_g = problem.multipliers
    where = {identity: row for row, identity in enumerate(cycle.row_identities)}
    pairs = np.array([(row, where[i]) for row, i in enumerate(bounded.row_identities) if i in where])
    unmatched = set(range(len(bounded.lbg))) - set(pairs[:, 0].tolist())
    # unmatched: junction rows and the checks near a non-periodic double support's ends
    assert "acceleration_continuity" in set(bounded.g_family[list(unmatched)])
    assert len(unmatched) < 60 and np.all(carried_g[list(unmatched)] == 0.0)
    assert np.array_equal(carried_g[pairs[:, 0]], lam_g[pairs[:, 1]])
    # gait A's step in both NLPs: its double support is the same motion, so every row of it
    # carried has the value of the cycle's row it came from
    g_cycle = np.array(cycle.constraints(a.solution.z, a.cycle.speed)).ravel()
    g_step = np.array(bounded.constraints(bounded.lift(problem.w0, problem.p), problem.p)).ravel()
    ds = np.array([len(bounded.row_identities[r]) == 2
                   and all(read[0][0] == "double_support" for read in bounded.row_identities[r][1])
                   for r in pairs[:, 0]])
    assert ds.sum() > 1000
    np.testing.assert_allclose(g_step[pairs[ds, 0]], g_cycle[pairs[ds, 1]], rtol=0, atol=1e-9)
    # the bounds of the unknowns both have: durations, (m)'s posture, knots, control points
    assert carried_x[bounded.slices["t_ss"]] == lam_x[cycle.slices["t_ss"]]
    np.testing.assert_array_equal(carried_x[bounded.n_w:], lam_x[cycle.n_w:])
    assert "with A's cycle multipliers" in tr.solution.initial_guess
    # the start: A's step with its single support's knots moving from A's towards B's,
    # a motion nearer the optimum's than A's step bent to end in B's state
    w_a, w_b = problem.fallbacks[0][0], problem.fallbacks[1][0]
    sl, n_knots = bounded.slices["ss_knots"], bounded.spline_ss.n_knots
    outside = np.r_[0:sl.start, sl.stop:bounded.n_w]
    assert np.array_equal(problem.w0[outside], w_a[outside])
    knots, knots_a, knots_b = (w[sl].reshape(n_knots - 2, -1) for w in (problem.w0, w_a, w_b))
    apart = np.abs(knots_b - knots_a) > 1e-3
    share = np.where(apart, (knots - knots_a) / np.where(apart, knots_b - knots_a, 1.0), np.nan)
    per_knot = np.nanmean(share, axis=1)  # one share per knot, for every coordinate
    assert np.allclose(share[apart], np.broadcast_to(per_knot[:, None], share.shape)[apart], atol=1e-9)
    assert 0.0 < per_knot[0] < 0.5 < per_knot[-1] < 1.0 and np.all(np.diff(per_knot) > 0.0)
    criterion = [float(bounded.criteria(bounded.lift(w, problem.p), problem.p)[0]) for w in (problem.w0, w_a)]
    assert criterion[0] < 0.5 * criterion[1]
    # should that start fail: the steps alone, as before
    assert [(origin, m) for _, origin, m in problem.fallbacks] == [("gait A's step", None), ("gait B's step", None)]


def test_walk_of_cycle_transition_cycle_is_continuous_at_every_junction(solved):
    _, a, b, tr = solved
    walk = Walk()
    walk.extend([Step.from_cycle(a), Step.from_cycle(a), tr, Step.from_cycle(b)])
    check = walk.verify()
    assert check["passed"], check["failures"]
    for mismatch in walk.junctions:
        for family in JUNCTION_FAMILIES:
            assert mismatch[family] <= TOLERANCES[family][0]
    # the walk's odometry advances by each step's own length
    assert walk.x_offsets[-1] == pytest.approx(2 * a.cycle.step_length + tr.step_length)


def test_a_gait_change_without_a_transition_is_refused_and_leaves_the_walk_unchanged(solved):
    _, a, b, tr = solved
    walk = Walk()
    walk.append(Step.from_cycle(a))
    with pytest.raises(WalkError, match="does not continue"):
        walk.extend([tr, Step.from_cycle(a)])  # after the transition comes gait B, not A
    assert len(walk.steps) == 1 and not walk.junctions
    with pytest.raises(WalkError, match="does not continue"):
        walk.append(Step.from_cycle(b))
    with pytest.raises(WalkError, match="begins with"):
        Walk().append(tr)


def _equations_of_motion_residual(step, stride: int = 5) -> float:
    """Worst relative residual of eq. (12) at the step's samples with its written torques
    and forces (all four contact points' Jacobians; a point without contact has zero force)."""
    dyn = BipedDynamics(step.robot)
    kin = dyn.kin
    q_s = ca.SX.sym("q", 9)
    jac = ca.Function("contact_jacobians", [q_s], [ca.jacobian(p, q_s) for p in (
        kin.heel(q_s, 1), kin.toe(q_s, 1), kin.heel(q_s, 2), kin.toe(q_s, 2))])
    worst = 0.0
    for k in list(range(0, len(step.t), stride)) + [len(step.t) - 1]:
        q, dq, ddq, u, f = step.q[k], step.dq[k], step.ddq[k], step.u[k], step.forces[k]
        b = np.array(dyn.bias(q, dq, ddq)).ravel()
        j_h1, j_t1, j_h2, j_t2 = (np.array(j) for j in jac(q))
        generalised = dyn.D @ u + j_h1.T @ f[0:2] + j_t1.T @ f[2:4] + j_h2.T @ f[4:6] + j_t2.T @ f[6:8]
        worst = max(worst, np.abs(b - generalised).max() / (1.0 + np.abs(b).max()))
    return worst


def _assert_rates_are_derivatives(step):
    """Velocities and accelerations are the derivatives of the sampled positions and
    velocities inside each phase of 0.1 s or more (away from the switches; a 50 ms double
    support's jerk is too large for 1 ms central differences)."""
    dt = np.diff(step.t).mean()
    switches = np.flatnonzero(np.diff(step.phase)) + 1
    bounds = np.concatenate([[0], switches, [len(step.t)]])
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        if hi - lo < 100:
            continue
        inner = np.arange(lo + 5, hi - 5)
        for pos, vel in ((step.q, step.dq), (step.dq, step.ddq)):
            numeric = np.gradient(pos[lo:hi], dt, axis=0)[inner - lo]
            assert np.allclose(numeric, vel[inner], atol=0.01 * max(np.abs(vel[inner]).max(), 1e-3))


def test_transition_samples_obey_the_equations_of_motion(solved):
    """Eq. (12) at the 1 kHz samples with the written torques and forces, as for cycles."""
    tr = solved[3]
    assert _equations_of_motion_residual(tr) < 1e-5
    _assert_rates_are_derivatives(tr)


def test_step_store_serves_a_stored_step_only_for_the_same_boundary_states(solved, tmp_path):
    solvers, a, b, tr = solved
    store = StepStore(tmp_path / "steps", packaged=())
    planner = WalkPlanner(solvers, store=store)
    planner.cycles.update({0.4: a, 0.5: b})  # the same cycles: the same boundary states
    path = store.save(planner.store_key("transition", 0.4, 0.5), tr.solution)
    served = planner.transition(0.4, 0.5)
    assert served.solution.notes["stored"] == str(path) and served.verification["passed"]
    assert np.array_equal(served.q, tr.q) and np.array_equal(served.u, tr.u)
    problem = transition_problem(solvers, a, b)
    # other boundary states (another cycle at 0.5 m/s, say): never served, only a warm start
    moved = dataclasses.replace(tr.solution, parameters=tr.solution.parameters + 1e-6)
    store.save(planner.store_key("transition", 0.4, 0.5), moved)
    step, warm = WalkPlanner(solvers, store=store)._stored("transition", problem, 0.4, 0.5)
    assert step is None and warm is not None
    path.write_bytes(b"not a step file")  # unreadable: skipped
    assert store.load(planner.store_key("transition", 0.4, 0.5), problem.nlp) == []


@pytest.fixture(scope="module")
def stored_walk(solved):
    """Start into 0.4 m/s, two 0.4 m/s cycles and the stop, the start and stop from the
    packaged steps (re-verified, no solve)."""
    solvers, a, _, _ = solved
    planner = WalkPlanner(solvers)
    planner.cycles[0.4] = a
    start, stop = planner.start(0.4), planner.stop(0.4)
    walk = Walk()
    walk.extend([start, planner.cycle_step(0.4), planner.cycle_step(0.4), stop])
    return walk


def test_packaged_start_and_stop_steps_are_served_without_a_solve(stored_walk):
    packaged = str(packaged_step_dir())
    for step in (stored_walk.steps[0], stored_walk.steps[-1]):
        assert step.solution.notes["stored"].startswith(packaged), step.kind
        assert step.verification["passed"], step.verification["failures"]


def test_a_changed_robot_file_starts_and_stops_from_the_packaged_robots_steps(solved, tmp_path):
    """Ankle torques limited to 150 N m (the packaged 0.4 m/s gait uses 158): no stored
    steps of its own. The start into 0.4 m/s from its own guess failed (765 iterations);
    from the packaged robot's start with its multipliers it took 18 (2026-12-18), the stop
    106 against 468. Both verified for this robot, and named for where they started."""
    data = yaml.safe_load(packaged_robot_file().read_text())
    data["limits"]["torque"]["ankle"] = 150.0
    path = tmp_path / "weaker_ankles.yaml"
    path.write_text(yaml.safe_dump(data))
    robot = load_robot(path)
    planner = WalkPlanner(StepSolvers(robot, solved[0].options), store=StepStore(tmp_path / "steps"))
    for step in (planner.start(0.4), planner.stop(0.4)):
        assert step.verification["passed"], step.verification["failures"]
        assert "of another robot file" in step.solution.initial_guess, step.solution.initial_guess
        assert step.solution.report.iterations < 200, step.solution.report.iterations
        assert np.abs(step.u[:, [2, 5]]).max() <= 150.0 + 1e-6  # u6, u9: the ankles (MODEL.md)
    # only another robot file's steps of the same options are such starts
    nlp = planner.solvers.nlp(BOUNDED_STEP)
    packaged_sha = load_robot().source_sha256
    packaged_only = StepStore(None)
    assert packaged_only.of_another_robot(step_key("start", 0.0, 0.4, packaged_sha, nlp.options), nlp) == []
    other_options = dataclasses.replace(nlp.options, clearance_height=0.03)
    assert packaged_only.of_another_robot(step_key("start", 0.0, 0.4, robot.source_sha256, other_options), nlp) == []
    assert len(packaged_only.of_another_robot(step_key("start", 0.0, 0.4, robot.source_sha256, nlp.options), nlp)) == 1
    # its own now: stored under this robot file, served without a solve
    again = WalkPlanner(StepSolvers(robot, solved[0].options, cycle=planner.solvers.cycle),
                        store=StepStore(tmp_path / "steps"))
    again.cycles.update(planner.cycles)
    assert again.start(0.4).solution.notes["stored"].startswith(str(tmp_path / "steps"))


def test_a_walk_from_rest_to_rest_is_continuous_and_obeys_the_equations_of_motion(stored_walk, solved):
    check = stored_walk.verify()
    assert check["passed"], check["failures"]
    rest = solved[0].rest()
    start, stop = stored_walk.steps[0], stored_walk.steps[-1]
    assert np.abs(start.q[0] - rest.q).max() < 1e-9 and np.abs(start.dq[0]).max() < 1e-12
    # the stop ends in the rest stance, in the frame of its final double support (legs swapped)
    assert np.abs(stop.exit.q - rest.q).max() < 1e-6 and np.abs(stop.exit.dq).max() < 1e-6
    assert np.abs(stop.ddq[-1]).max() < 1e-3
    for step in stored_walk.steps:
        assert _equations_of_motion_residual(step) < 1e-5, step.kind
        _assert_rates_are_derivatives(step)


def test_boundary_state_after_a_step_is_the_next_frame():
    class Samples:
        q = np.arange(18.0).reshape(2, 9)
        dq = ddq = q
        u = np.arange(12.0).reshape(2, 6)
        forces = np.arange(16.0).reshape(2, 8)
    state = BoundaryState.after(Samples, 0.5)
    assert state.q[0] == pytest.approx(9.0 - 0.5) and list(state.q[3:6]) == list(Samples.q[1][[6, 7, 8]])
    assert list(state.dq) == list(Samples.q[1][list(SWAP)]) and state.l_rear == 0.5
    assert list(state.u) == [9.0, 10.0, 11.0, 6.0, 7.0, 8.0]


@pytest.mark.parametrize("spec, message", [
    ("0:0.4,3:0.8", "ends with a stop"),
    ("0:0,3:0.8,5:0", "from rest"),
    ("1:0.4,3:0", "starts at step 0"),
    ("0:0.4,3:0.8,2:0", "increase"),
    ("0:fast,3:0", "STEP:SPEED"),
])
def test_bad_plans_are_refused_with_what_is_valid(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_plan(spec)


def test_speed_commands_are_checked(solved):
    planner = WalkPlanner(solved[0], min_speed=0.2, max_speed=1.6)
    assert planner.check_speed(0.0) == 0.0 and planner.check_speed(0.43) == 0.4
    for bad in (math.nan, math.inf, 2.0, 0.1, -0.4):
        with pytest.raises(ValueError, match="m/s"):
            planner.check_speed(bad)


def test_rest_stance_is_static_with_both_feet_flat_side_by_side():
    robot = load_robot()
    dyn = BipedDynamics(robot)
    rest = rest_stance(Phases(dyn))
    kin = dyn.kin
    assert rest.l_rear == 0.0 and not rest.dq.any() and not rest.ddq.any()
    assert rest.q[5] == 0.0 and rest.q[8] == 0.0  # both feet flat
    heel1, toe2 = (np.array(ca.DM(p)).ravel() for p in (kin.heel(rest.q, 1), kin.toe(rest.q, 2)))
    assert np.allclose(heel1, [0.0, 0.0], atol=1e-12)
    assert np.allclose(toe2, [robot.foot_geometry.sole_length, 0.0], atol=1e-9)  # side by side
    # static equilibrium of eq. (12) with the stance's torques and forces
    q_s = ca.SX.sym("q", 9)
    j_h1 = np.array(ca.Function("j", [q_s], [ca.jacobian(kin.heel(q_s, 1), q_s)])(rest.q))
    j_t2 = np.array(ca.Function("j", [q_s], [ca.jacobian(kin.toe(q_s, 2), q_s)])(rest.q))
    b = np.array(dyn.bias(rest.q, rest.dq, rest.ddq)).ravel()
    generalised = dyn.D @ rest.u + j_h1.T @ rest.forces[0:2] + j_t2.T @ rest.forces[6:8]
    assert np.abs(b - generalised).max() < 1e-6 * (1.0 + np.abs(b).max())
    assert rest.forces[1] > 0.05 * robot.weight * 0.99 and rest.forces[7] > 0.05 * robot.weight * 0.99
    knees = (rest.q[4] - rest.q[3], rest.q[7] - rest.q[6])
    assert max(knees) <= -0.2 + 1e-6


def test_walk_exports_one_continuous_ros_stream_and_bag(solved, tmp_path):
    """The ROS export of a walk: stamps increase, odometry advances by each step's own
    length without a jump, legs alternate, and the non-looping bag reads back."""
    from bipgait_ros.export.bag import read_bag, write_gait_bag
    from bipgait_ros.export.ros_convention import ros_period_from_walk

    _, a, b, tr = solved
    walk = Walk()
    walk.extend([Step.from_cycle(a), Step.from_cycle(a), tr, Step.from_cycle(b)])
    period = ros_period_from_walk(walk.steps, walk.x_offsets)
    assert np.all(np.diff(period.t) > 0) and period.t[-1] == pytest.approx(walk.duration)
    dt = np.diff(period.t)
    dx = np.diff(period.base_pose[:, 0])
    assert np.all(np.abs(dx) <= 1.01 * np.abs(period.base_rate[:, 0]).max() * dt + 1e-9)  # no odometry jump
    for values, rates in ((period.position, period.velocity), (period.velocity, period.acceleration)):
        jumps = np.abs(np.diff(values, axis=0)).max(axis=0)  # what the derivatives allow over one sample
        assert np.all(jumps <= 1.05 * np.abs(rates).max(axis=0) * dt.max() + 1e-6)
    # efforts are continuous across a junction: its change is no larger than the changes
    # within 5 samples either side allow (the torques' slopes may differ on either side and
    # peak at the junction, which opens a double support; a jump would be many times them)
    effort_steps = np.abs(np.diff(period.effort, axis=0))
    for j in np.cumsum([len(s.t) - 1 for s in walk.steps])[:-1]:  # the junction sample (kept once)
        neighbours = np.maximum(effort_steps[j - 5:j].max(axis=0), effort_steps[j + 1:j + 6].max(axis=0))
        assert np.all(effort_steps[j] <= 1.5 * neighbours + 0.5), (j, effort_steps[j], neighbours)
    # the right leg is the stance leg in even steps, the left in odd ones
    mid = [np.searchsorted(period.t, t0 + 0.5 * s.step_time) for t0, s in zip(walk.start_times, walk.steps)]
    assert [bool(period.r_contact[i]) for i in mid] == [True, False, True, False]
    bag = write_gait_bag(period, tmp_path, "walk_bag", rate_hz=200.0, start_time_ns=10**9, loop=False)
    stamps = [m.log_time_ns for m in read_bag(bag, topics=["/bipgait/base_odom"])]
    assert np.all(np.diff(stamps) > 0)
    assert stamps[-1] - stamps[0] == pytest.approx(walk.duration * 1e9, abs=1e3)
    odom = [m.msg.pose.pose.position.x for m in read_bag(bag, topics=["/bipgait/base_odom"])]
    assert odom[-1] == pytest.approx(period.base_pose[-1, 0], abs=1e-9)


@pytest.mark.parametrize("plan, message", [
    ("0:0.4,3:0.8", "ends with a stop"),
    ("0:2.5,3:0", "out of range"),
    ("0:nan,3:0", "finite"),
])
def test_bipgait_walk_refuses_bad_plans_before_solving(plan, message, tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "bipgait_ros.cli", "walk", "--plan", plan, "--out", str(tmp_path / "w")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert not (tmp_path / "w").exists()  # nothing written


class _RoutePlanner(WalkPlanner):
    """The planner's routing with stand-in steps: one transition solved bridges at most
    0.2 m/s, starts reach at most 0.5 m/s, stops leave from at most 0.6 m/s; ``at_hand``
    steps need no solve (a stored transition of any size)."""

    def __init__(self, at_hand=(), of_another_robot=()):
        super().__init__(solvers=None, max_speed_change=0.4)
        self.at_hand, self.another_robots = set(at_hand), set(of_another_robot)

    def available(self, kind, a, b):
        return (kind, a, b) in self.at_hand

    def of_another_robot(self, kind, a, b):
        return (kind, a, b) in self.another_robots

    def transition(self, a, b):
        if ("transition", a, b) not in self.at_hand and abs(b - a) > 0.2 + 1e-9:
            raise GaitFailure("infeasible", f"{a} -> {b} too far")
        return ("transition", a, b)

    def start(self, b):
        if b > 0.5 + 1e-9:
            raise GaitFailure("infeasible", "too fast from rest")
        return ("start", 0.0, b)

    def stop(self, a):
        if a > 0.6 + 1e-9:
            raise GaitFailure("infeasible", "too fast to stop")
        return ("stop", a, 0.0)


def test_large_speed_changes_are_chained_through_intermediate_speeds():
    planner = _RoutePlanner()
    for a, b in ((0.4, 1.3), (1.3, 0.4), (0.8, 0.9)):
        route = planner.bridge(a, b)
        assert route[0][1] == a and route[-1][2] == b
        assert all(x[2] == y[1] for x, y in zip(route, route[1:]))  # contiguous
        assert all(abs(t[2] - t[1]) <= 0.2 + 1e-9 for t in route)
    start = planner.start_to(1.0)
    assert start[0] == ("start", 0.0, 0.5) and start[-1][2] == 1.0
    stop = planner.stop_from(1.3)
    assert stop[-1] == ("stop", 0.6, 0.0) and stop[0][1] == 1.3
    # a start or stop at hand (stored) is preferred to a faster one that needs a solve
    planner = _RoutePlanner(at_hand=[("stop", 0.4, 0.0), ("start", 0.0, 0.4)])
    assert planner.stop_from(0.8)[-1] == ("stop", 0.4, 0.0) and planner.start_to(1.0)[0] == ("start", 0.0, 0.4)
    assert planner.stop_from(0.3)[-1] == ("stop", 0.3, 0.0)  # nothing at hand at or below 0.3 m/s
    # then one another robot file has (a changed robot file's start from the packaged one's)
    planner = _RoutePlanner(at_hand=[("stop", 0.2, 0.0)], of_another_robot=[("stop", 0.4, 0.0), ("start", 0.0, 0.3)])
    assert planner.stop_from(0.8)[-1] == ("stop", 0.2, 0.0) and planner.start_to(1.0)[0] == ("start", 0.0, 0.3)
    # grid steps at hand are preferred to one transition that needs a solve
    planner = _RoutePlanner(at_hand=[("transition", 0.4, 0.5), ("transition", 0.5, 0.6)])
    assert planner.bridge(0.4, 0.6) == [("transition", 0.4, 0.5), ("transition", 0.5, 0.6)]


class _FailingWhenUsed(_RoutePlanner):
    """1.2 -> 0.4 m/s is at hand but fails when used (stored between other cycles, and its
    solve failed)."""

    def transition(self, a, b):
        if (a, b) == (1.2, 0.4):
            raise GaitFailure("infeasible", "stored for other cycles, and its solve failed")
        return super().transition(a, b)


def test_a_stop_takes_the_fewest_transitions_at_hand():
    grid = [round(0.4 + 0.1 * k, 1) for k in range(13)]  # 0.4 .. 1.6
    chain = [("transition", b, a) for a, b in zip(grid, grid[1:])] + [("stop", 0.4, 0.0)]
    planner = _RoutePlanner(at_hand=chain)
    assert planner.stop_from(1.6) == chain[::-1][1:] + [("stop", 0.4, 0.0)]  # twelve 0.1 m/s steps
    large = [("transition", 1.6, 1.2), ("transition", 1.2, 0.4), ("transition", 1.0, 0.8),
             ("transition", 1.0, 0.6), ("transition", 0.8, 0.4), ("transition", 0.6, 0.4)]
    planner = _RoutePlanner(at_hand=chain + large)
    assert planner.stop_from(1.6) == [("transition", 1.6, 1.2), ("transition", 1.2, 0.4), ("stop", 0.4, 0.0)]
    assert planner.stop_from(1.3) == [("transition", 1.3, 1.2), ("transition", 1.2, 0.4), ("stop", 0.4, 0.0)]
    # two routes of two steps from 1.0 m/s: the gentler first step
    assert planner.stop_from(1.0) == [("transition", 1.0, 0.8), ("transition", 0.8, 0.4), ("stop", 0.4, 0.0)]
    assert planner.stop_from(0.5) == [("transition", 0.5, 0.4), ("stop", 0.4, 0.0)]
    # a step at hand that fails when used (stored between other cycles, its solve failed): bridged
    planner = _FailingWhenUsed(at_hand=chain + [("transition", 1.6, 1.2), ("transition", 1.2, 0.4)])
    assert planner.stop_from(1.6) == chain[::-1][1:] + [("stop", 0.4, 0.0)]
    # nothing at hand reaches the stop: bridged (solved) as before
    planner = _RoutePlanner(at_hand=[("stop", 0.4, 0.0), ("transition", 1.6, 1.2)])
    assert planner.fewest_down(1.6, 0.4) is None
    route = planner.stop_from(1.6)
    assert route[-1] == ("stop", 0.4, 0.0) and all(abs(t[2] - t[1]) <= 0.2 + 1e-9 for t in route[:-1])


@pytest.mark.parametrize("speed, route", [
    (1.6, [("transition", 1.6, 1.2), ("transition", 1.2, 0.4), ("stop", 0.4, 0.0)]),
    (1.4, [("transition", 1.4, 0.6), ("transition", 0.6, 0.4), ("stop", 0.4, 0.0)]),
    (0.9, [("transition", 0.9, 0.8), ("transition", 0.8, 0.4), ("stop", 0.4, 0.0)]),  # the gentler first
    (0.7, [("transition", 0.7, 0.4), ("stop", 0.4, 0.0)]),
])
def test_a_stop_from_speed_walks_the_packaged_steps_down(walk_planner, speed, route):
    """With the packaged slowing-down transitions (from the feasibility table's store)
    every atlas speed comes to rest in at most two transitions and the stop, none solved."""
    steps = walk_planner.stop_from(speed)
    assert [(s.kind, s.from_speed, s.to_speed) for s in steps] == route
    assert all("stored" in s.solution.notes for s in steps), [s.solution.notes for s in steps]
    walk = Walk()
    walk.extend([Step.from_cycle(walk_planner.cycle(speed))] + steps)  # junctions checked on append
    assert walk.verify()["passed"]


def test_packaged_steps_belong_to_this_robot_file_and_the_default_options():
    """A changed config/bip.yaml or default option leaves the packaged steps unused (their
    key differs): regenerate them (benchmarks/bench_walk.py --steps/--feasibility --store)."""
    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.step_cache import step_key

    digest = step_key("start", 0.0, 0.4, load_robot().source_sha256, GaitOptions()).digest
    names = sorted(p.name for p in packaged_step_dir().glob("step_*.npz"))
    assert "step_start_v0000_v0400mmps_" + digest + ".npz" in names
    assert "step_stop_v0400_v0000mmps_" + digest + ".npz" in names
    assert all(name.endswith(f"_{digest}.npz") for name in names), names


def test_write_walk_writes_every_step_the_walk_files_and_its_animation(solved, tmp_path):
    """What `bipgait walk` writes (export/walk.py), on the walk above: per-step files,
    walk.json, the bag, the plot, and animation.gif lasting the walk in real time."""
    from bipgait_ros.export.animation import gif_delays
    from bipgait_ros.export.walk import write_walk

    _, a, b, tr = solved
    walk = Walk()
    walk.extend([Step.from_cycle(a), Step.from_cycle(a), tr, Step.from_cycle(b)])
    content = write_walk(walk, tmp_path)
    assert [row["kind"] for row in content["steps"]] == ["cycle", "cycle", "transition", "cycle"]
    for k in range(4):
        assert (tmp_path / "steps" / f"step_{k:03d}" / "samples.csv").stat().st_size > 0
    assert (tmp_path / "walk.png").is_file() and (tmp_path / "walk.json").is_file()
    delays = gif_delays(tmp_path / "animation.gif")
    assert len(delays) > 10
    assert abs(sum(delays) - 1000 * walk.duration) <= max(delays)  # real time, to a frame
