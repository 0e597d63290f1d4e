"""The steps of a walk: boundary states, the rest stance, and non-periodic steps (issue 10).

A step is a verified, densely sampled solution of one kind of step NLP (``nlp.StepKind``):

* ``cycle``: the periodic step of a speed (paper section 5), walked repeatedly;
* ``transition``: from the end state of gait A (legs swapped, as at every step's end) to
  the start state of gait B; a bounded step;
* ``start``: from the rest stance to the start state of a gait; a bounded step;
* ``stop``: from the end state of a gait into the rest stance; a stop step (the step and
  the double support after it, which brings the robot to rest).

Geometry decides what can be matched. With the front heel at the origin at (i), the rear
toe is at l_F - l_rear, where l_rear is the length of the step before: a step's double
support is fixed by its predecessor, and its own length l_s fixes the next step's. A
step that ends exactly in gait B's start state therefore has B's step length: a single
transition A -> B has l_s = l_B and its durations free (its mean speed is free too);
its double support has A's geometry. Chains through intermediate gaits (A -> C -> B) have
the intermediate step lengths of those gaits. Positions, velocities and accelerations are
matched exactly at both ends (spline data and equality constraints); torques and contact
forces follow from them and are continuous too.

The rest stance (:func:`rest_stance`): both feet flat side by side (l_rear = 0, which in the
sagittal plane puts the front heel at the origin and the rear toe at l_F), zero velocities
and accelerations, the double-support model's contacts (front heel, rear toe) carrying the
weight, trunk and legs at the static posture that minimises the criterion's integrand
u^T W u with the knees bent at least REST_KNEE_FLEXION (away from the straight-knee
singularity of the rear leg's inverse kinematics, eq. 38).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from bipgait_ros.gait.cycle import GaitCycle
from bipgait_ros.gait.guess import smoothstep
from bipgait_ros.gait.multipliers import carried_multipliers
from bipgait_ros.gait.nlp import BOUNDED_STEP, CYCLE_STEP, STOP_STEP, GaitNLP, GaitOptions, StepKind, boundary_parameters
from bipgait_ros.gait.phases import Phases
from bipgait_ros.gait.pipeline import INFEASIBLE_STATUSES, WARM_SETTINGS_ALT, GaitFailure, GaitResult
from bipgait_ros.gait.solve import WARM_PRIMAL_DUAL, CondensedSolver, GaitSolution, GaitSolver
from bipgait_ros.gait.transitions import SWAP, X_M, next_step_frame, toe_off_posture
from bipgait_ros.gait.verify import FORCE_SWAP, U_SWAP, sample_step
from bipgait_ros.model.dynamics import BipedDynamics
from bipgait_ros.model.robot import RobotParams

KINDS = ("start", "cycle", "transition", "stop")

REST_KNEE_FLEXION = 0.2
"""rad: the rest stance's knees are bent at least this much."""

SETTLE_GUESS_DURATION = 1.0
"""s: the initial guess's final double support of a stop step."""

GUESS_STOP_TRAVEL = 0.7
"""The stop step's guessed hip travel in single support, as a share of its capture
distance v / omega (linear inverted pendulum, omega = sqrt(g / hip height))."""

GUESS_STRIKE_SPEED = 0.25
"""The stop step's guessed hip speed at its heel strike, as a share of that at toe-off."""

GUESS_STRIKE_FOOT_ANGLE = 0.1
"""rad: the stop step's guessed landing foot angle (toe up)."""

GUESS_LEG_REACH = 0.97
"""Share of l_thigh + l_shin: guessed hip heights keep the supporting legs within it
(the rest stance's knees are nearly straight, and a hip out of the rear leg's reach
clamps its inverse kinematics, where the joint bounds have no gradient)."""

GUESS_START_DS_SHARE = 0.25
"""The start step's guessed double support, as a share of its step time."""

GUESS_START_TOE_OFF_ANGLE = -0.2
"""rad: the start step's guessed rear foot angle at toe-off (heel up)."""

GUESS_SWING_LIFT = 0.06
"""m: the guessed swing ankle's lift at mid-swing of start and stop steps."""


def _num(x) -> np.ndarray:
    return np.array(ca.DM(x), dtype=float).ravel()


@dataclass(frozen=True)
class BoundaryState:
    """The state where a step starts, in that step's frame (front heel at the origin):
    q, dq, ddq (9 each), torques u (6), contact forces (8, cycle.FORCE_NAMES), and
    l_rear, the length of the step before (the rear toe is at l_F - l_rear)."""

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    u: np.ndarray
    forces: np.ndarray
    l_rear: float

    @classmethod
    def at_start(cls, samples, l_rear: float) -> "BoundaryState":
        """The first sample of a step (anything with q, dq, ddq, u, forces arrays)."""
        return cls(samples.q[0].copy(), samples.dq[0].copy(), samples.ddq[0].copy(), samples.u[0].copy(),
                   samples.forces[0].copy(), float(l_rear))

    @classmethod
    def after(cls, samples, step_length: float) -> "BoundaryState":
        """Where the next step starts: a step's last sample in the next frame (legs
        swapped, x shifted back by the step length, eqs. 37, 41)."""
        q = samples.q[-1][list(SWAP)].copy()
        q[0] -= step_length
        return cls(q, samples.dq[-1][list(SWAP)].copy(), samples.ddq[-1][list(SWAP)].copy(),
                   samples.u[-1][list(U_SWAP)].copy(), samples.forces[-1][list(FORCE_SWAP)].copy(),
                   float(step_length))

    def triple(self):
        return self.q, self.dq, self.ddq


@dataclass
class Step:
    """One verified step of a walk, sampled at 1 kHz in its own paper frame.

    Same arrays as :class:`~bipgait_ros.gait.cycle.GaitCycle` (t, phase, q, dq, ddq, u,
    forces), so the exporters read either; ``entry`` and ``exit`` are its boundary states
    (the exit in the next step's frame).
    """

    kind: str
    from_speed: float
    to_speed: float
    robot: RobotParams
    step_length: float
    durations: tuple
    t: np.ndarray
    phase: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    u: np.ndarray
    forces: np.ndarray
    figures: dict
    verification: dict
    solution: GaitSolution
    entry: BoundaryState = None
    exit: BoundaryState = None
    notes: dict = field(default_factory=dict)

    @property
    def step_time(self) -> float:
        return float(sum(self.durations))

    @property
    def speed(self) -> float:
        return self.figures["speed"]

    @property
    def t_ds(self) -> float:
        return self.figures["t_ds"]

    @property
    def t_ss(self) -> float:
        return self.figures["t_ss"]

    @classmethod
    def from_cycle(cls, result: GaitResult) -> "Step":
        c: GaitCycle = result.cycle
        step = cls("cycle", c.speed, c.speed, c.robot, c.step_length, (c.t_ds, c.t_ss), c.t, c.phase, c.q, c.dq,
                   c.ddq, c.u, c.forces, dict(c.figures), dict(c.verification), result.solution)
        step.entry = BoundaryState.at_start(c, c.step_length)
        step.exit = BoundaryState.after(c, c.step_length)
        return step


def rest_stance(phases: Phases) -> BoundaryState:
    """The static double-support stance a walk starts from and stops in (module doc)."""
    r = phases.dyn.robot
    lim = r.limits
    x = ca.SX.sym("x", 3)  # q3, q4, q5; both feet flat (q6 = q9 = 0), side by side
    qc = ca.vertcat(x, 0.0, 0.0)
    if phases.closure == "penalty":  # all of q is splined: place it by the exact closure
        qc = phases.ds_configuration(qc, 0.0)
    zero = ca.DM.zeros(qc.numel())
    q, _, _, u, forces, joints, _ = phases.double_support(qc, zero, zero, 0.0)
    f = r.friction
    g = ca.vertcat(joints, forces[1], forces[7], f * forces[1] - ca.fabs(forces[0]), f * forces[7] - ca.fabs(forces[6]))
    lo = np.concatenate([np.array(lim.joint_bounds[0]), np.full(4, 0.05 * r.weight)])
    hi = np.concatenate([np.array(lim.joint_bounds[1]), np.full(4, np.inf)])
    hi[[1, 4]] = -REST_KNEE_FLEXION
    solver = ca.nlpsol("rest", "ipopt", {"x": x, "f": ca.dot(u, ca.mtimes(ca.DM(phases.dyn.W), u)) / r.weight**2, "g": g},
                       {"ipopt": {"print_level": 0, "sb": "yes"}, "print_time": False})
    sol = solver(x0=[np.pi / 2, -np.pi / 2 - 0.15, -np.pi / 2 - 0.45], lbg=lo, ubg=hi)
    if not solver.stats()["success"]:
        raise RuntimeError(f"no static rest stance: {solver.stats()['return_status']}")
    values = ca.Function("rest_values", [x], [q, u, forces])(sol["x"])
    q_rest, u_rest, f_rest = (_num(v) for v in values)
    return BoundaryState(q_rest, np.zeros(9), np.zeros(9), u_rest, f_rest, 0.0)


class StepSolvers:
    """The solvers of the three step NLPs for one robot and options, built on first use
    (a few seconds each; the first build on a machine compiles their blocks).
    ``step_solver``: the class solving the non-periodic steps: the condensed
    interior-point method with IPOPT after it (solve.CondensedSolver: the 28 transitions
    between neighbouring atlas speeds, from transition_problem's start, in a median
    0.33 s against IPOPT's 0.74 s, the same optima; docs/WALKING.md), or
    IPOPT alone (GaitSolver). Cycles are IPOPT's (screened
    warm starts, cold guesses)."""

    def __init__(self, robot: RobotParams, options: GaitOptions = GaitOptions(), cycle: GaitSolver | None = None,
                 compile_dir=None, step_solver: type[GaitSolver] = CondensedSolver):
        self.robot, self.options, self.compile_dir = robot, options, compile_dir
        self.step_solver = step_solver
        self._solvers = {"cycle": cycle} if cycle is not None else {}
        self._nlps = {}
        self._rest = None

    def nlp(self, kind) -> GaitNLP:
        """The NLP of a kind of step: all that reading a stored step needs (its IPOPT
        solver, which takes longer to set up, is built only to solve)."""
        if kind.name in self._solvers:
            return self._solvers[kind.name].nlp
        if kind.name not in self._nlps:
            self._nlps[kind.name] = GaitNLP(self.robot, self.options, kind=kind)
        return self._nlps[kind.name]

    def get(self, kind) -> GaitSolver:
        if kind.name not in self._solvers:
            solver = GaitSolver if kind.periodic else self.step_solver
            self._solvers[kind.name] = solver(self.robot, self.options, nlp=self._nlps.get(kind.name),
                                              compile_dir=self.compile_dir, kind=kind)
        return self._solvers[kind.name]

    @property
    def cycle(self) -> GaitSolver:
        return self.get(CYCLE_STEP)

    def rest(self) -> BoundaryState:
        if self._rest is None:
            self._rest = rest_stance(Phases(BipedDynamics(self.robot), self.options.force_split, self.options.closure))
        return self._rest


# -- initial guesses from the neighbouring cycles ---------------------------------------
def _cycle_parts(solvers: StepSolvers, result: GaitResult) -> dict:
    nlp = solvers.nlp(CYCLE_STEP)  # its layout only: building the cycle's IPOPT solver took 1.3 s
    w = result.solution.z[: nlp.n_w]
    return {name: w[sl] for name, sl in nlp.slices.items()} | {"x_m": w[nlp.slices["x_b"]][list(X_M)]}


def _cycle_multipliers(solvers: StepSolvers, kind: StepKind, result: GaitResult) -> tuple | None:
    """The cycle optimum's multipliers carried to the ``kind`` of step's rows, for a start
    from that cycle's step (multipliers.py); None if the result has none."""
    solution = result.solution
    if solution.lam_x is None or solution.lam_g is None:
        return None
    return carried_multipliers(solvers.nlp(CYCLE_STEP), solvers.nlp(kind), solution.lam_x, solution.lam_g)


CARRIED_START = WARM_SETTINGS_ALT
"""How a step starts from a guess with carried multipliers: IPOPT's warm start with
pushes of 1e-4. Over the 28 transitions between neighbouring atlas speeds from gait
A's step (condensed method, before the single support's blend) 1e-4 took a median 28.5
iterations, at most 0.78 s; 1e-6 30, at most 2.0 s (docs/WALKING.md, "A transition's
start")."""


def _cycle_guess(nlp: GaitNLP, c: dict) -> np.ndarray:
    """A transition guessed as the step of one of its cycles. From gait A's step the
    entry fits exactly; the mean of A's and B's steps, used before, did not work with
    the gait-quality defaults (0.4 -> 0.5 m/s: IPOPT found the problem locally infeasible
    after 376 iterations; from A's step 62 iterations to a verified optimum)."""
    w = np.zeros(nlp.n_w)
    for name in ("t_ds", "t_ss", "x_m", "ds_knots", "ss_knots"):
        w[nlp.slices[name]] = c[name]
    return w


def _single_support_towards(nlp: GaitNLP, w_a: np.ndarray, w_b: np.ndarray) -> np.ndarray:
    """Gait A's step (``w_a``) with its single support's interior knots moved from A's, at
    lift-off, to gait B's (``w_b``), at heel strike, along a smoothstep in the knots'
    normalised time. A transition's single support ends in B's state: with A's knots
    alone the spline bends into a motion whose criterion was 4-30x the optimum's in six
    transitions (0.4 -> 0.5 to 1.0 -> 0.9 m/s), blended 1.1-2.7x (docs/WALKING.md)."""
    w = np.array(w_a, dtype=float)
    sl, n_knots = nlp.slices["ss_knots"], nlp.spline_ss.n_knots
    s = smoothstep(np.arange(1, n_knots - 1) / (n_knots - 1))[:, None]
    # knots are stored coordinate-fastest: one row per interior knot
    knots_a, knots_b = (np.asarray(v[sl], dtype=float).reshape(n_knots - 2, -1) for v in (w_a, w_b))
    w[sl] = ((1.0 - s) * knots_a + s * knots_b).ravel()
    return w


def _hermite(start, end, duration: float, t):
    """Cubic Hermite value and rate at times t from (value, rate) ``start`` to ``end``."""
    s = np.asarray(t, dtype=float) / duration
    (x0, v0), (x1, v1) = start, end
    value = (x0 * (2 * s**3 - 3 * s**2 + 1) + v0 * duration * (s**3 - 2 * s**2 + s)
             + x1 * (3 * s**2 - 2 * s**3) + v1 * duration * (s**3 - s**2))
    rate = (x0 * (6 * s**2 - 6 * s) + v0 * duration * (3 * s**2 - 4 * s + 1)
            + x1 * (6 * s - 6 * s**2) + v1 * duration * (3 * s**2 - 2 * s)) / duration
    return value, rate


class _Motion:
    """A guessed motion of the hip (x, y) and the trunk angle q3: Hermite pieces joined
    with continuous values and rates, at the step's times."""

    def __init__(self, nodes):
        self.nodes = nodes  # [(t, (x, y, q3), (dx, dy, dq3)), ...], increasing t

    def at(self, t: float):
        """((x, y, q3), their rates) at time t."""
        k = min(int(np.searchsorted([n[0] for n in self.nodes], t)), len(self.nodes) - 1)
        (t0, p0, v0), (t1, p1, v1) = self.nodes[max(k - 1, 0)], self.nodes[max(k, 1)]
        pieces = [_hermite((p0[j], v0[j]), (p1[j], v1[j]), t1 - t0, t - t0) for j in range(3)]
        return np.array([v for v, _ in pieces]), np.array([r for _, r in pieces])


def _leg(kin, hip, ankle) -> list[float]:
    return [float(a) for a in kin.leg_ik(hip, ankle)]


def _reachable(kin, hip, ankles) -> np.ndarray:
    """The hip lowered, if need be, to keep every ankle within GUESS_LEG_REACH."""
    reach = GUESS_LEG_REACH * (kin.robot.thigh.length + kin.robot.shin.length)
    height = min(a[1] + np.sqrt(max(reach**2 - (hip[0] - a[0]) ** 2, 0.0)) for a in ankles)
    return np.array([hip[0], min(hip[1], height)])


def _ss_knots(nlp: GaitNLP, motion: _Motion, t0: float, duration: float, takeoff, landing) -> np.ndarray:
    """Single-support knots: the stance leg (flat foot, heel at the origin) and the swing
    leg placed by inverse kinematics, the swing ankle on a lifted path from its take-off
    to its landing (ankle, foot angle) and the foot turning between them."""
    kin = nlp.dyn.kin
    stance = _num(kin.ankle_from_heel(ca.DM([0.0, 0.0]), 0.0))
    rows = []
    for tau in nlp.spline_ss.knots[1:-1]:
        s = 3 * tau**2 - 2 * tau**3
        pose, _ = motion.at(t0 + tau * duration)
        hip = _reachable(kin, pose[:2], [stance])
        swing = takeoff[0] + (landing[0] - takeoff[0]) * s + np.array([0.0, GUESS_SWING_LIFT * np.sin(np.pi * tau)])
        rows.append([pose[2], *_leg(kin, hip, stance), *_leg(kin, hip, swing),
                     takeoff[1] + (landing[1] - takeoff[1]) * s])
    return np.concatenate(rows)


def _ds_knots(nlp: GaitNLP, key: str, motion: _Motion, t0: float, duration: float, front, rear,
              rear_toe: float) -> np.ndarray:
    """Double-support knots: the front foot turning about its heel at the origin from
    front[0] to front[1], the rear foot about its toe at (rear_toe, 0) from rear[0] to
    rear[1], the front leg placed by inverse kinematics (the rear leg is, by the NLP)."""
    kin = nlp.dyn.kin
    rows = []
    for tau in nlp.spline(key).knots[1:-1]:
        s = 3 * tau**2 - 2 * tau**3
        pose, _ = motion.at(t0 + tau * duration)
        q6, q9 = front[0] + (front[1] - front[0]) * s, rear[0] + (rear[1] - rear[0]) * s
        ankle = _num(kin.ankle_from_heel(ca.DM([0.0, 0.0]), q6))
        hip = _reachable(kin, pose[:2], [ankle, _num(kin.ankle_from_toe(ca.DM([rear_toe, 0.0]), q9))])
        rows.append([pose[2], *_leg(kin, hip, ankle), q6, q9])
    return np.concatenate(rows)


def _start_guess(nlp: GaitNLP, rest: BoundaryState, exit_: BoundaryState) -> np.ndarray:
    """From rest into gait B: the hip accelerating uniformly from rest to B's state at
    (f) (a cubic, which with zero start rate is x0 + D s^2), the rear foot rising on its
    toe in double support, then swinging to where B's front heel lands."""
    kin = nlp.dyn.kin
    l_f, l_b = nlp.robot.foot_geometry.sole_length, exit_.l_rear
    q_f, dq_f = (_num(v) for v in next_step_frame(exit_.q, exit_.dq, l_b))
    distance = max(q_f[0] - rest.q[0], 0.05)
    step_time = float(np.clip(2.0 * distance / max(dq_f[0], 0.05), 0.5, 2.5))
    t_ds = GUESS_START_DS_SHARE * step_time
    motion = _Motion([(0.0, rest.q[:3], np.zeros(3)), (step_time, q_f[:3], dq_f[:3])])
    pose_m, rate_m = motion.at(t_ds)
    stance = _num(kin.ankle_from_heel(ca.DM([0.0, 0.0]), 0.0))
    q9m = GUESS_START_TOE_OFF_ANGLE
    w = np.zeros(nlp.n_w)
    w[nlp.slices["t_ds"]], w[nlp.slices["t_ss"]] = t_ds, step_time - t_ds
    w[nlp.slices["x_m"]] = [pose_m[2], *_leg(kin, pose_m[:2], stance), q9m, *rate_m]
    w[nlp.slices["ds_knots"]] = _ds_knots(nlp, "double_support", motion, 0.0, t_ds, (0.0, 0.0), (0.0, q9m),
                                          l_f - rest.l_rear)
    takeoff = (_num(kin.ankle_from_toe(ca.DM([l_f - rest.l_rear, 0.0]), q9m)), q9m)
    landing = (_num(kin.ankle_from_heel(ca.DM([l_b, 0.0]), q_f[8])), q_f[8])
    w[nlp.slices["ss_knots"]] = _ss_knots(nlp, motion, t_ds, step_time - t_ds, takeoff, landing)
    return nlp.within_bounds(w)


def _stop_guess(nlp: GaitNLP, a: dict, rest: BoundaryState, l_rear: float) -> np.ndarray:
    """From gait A into rest: A's double support, then the hip decelerating uniformly in
    single support over GUESS_STOP_TRAVEL of its capture distance (beyond the stance
    heel: coming to rest from A's toe-off speed takes a forward sway), landing beside
    the stance foot toe up by GUESS_STRIKE_FOOT_ANGLE, and settling back into the rest
    posture in the final double support."""
    kin = nlp.dyn.kin
    l_f = nlp.robot.foot_geometry.sole_length
    w = np.zeros(nlp.n_w)
    for name in ("t_ds", "x_m", "ds_knots"):
        w[nlp.slices[name]] = a[name]
    t_ds, t_settle = float(a["t_ds"][0]), SETTLE_GUESS_DURATION
    q_m, dq_m = (_num(v) for v in toe_off_posture(kin, a["x_m"], l_rear))
    v_m = max(dq_m[0], 0.05)
    omega = np.sqrt(nlp.robot.gravity / q_m[1])
    v_i = GUESS_STRIKE_SPEED * v_m
    strike = np.array([q_m[0] + GUESS_STOP_TRAVEL * v_m / omega, 0.5 * (q_m[1] + rest.q[1]),
                       0.5 * (q_m[2] + rest.q[2])])
    t_ss = float(np.clip(2.0 * (strike[0] - q_m[0]) / (v_m + v_i), 0.2, 1.5))
    q6i = GUESS_STRIKE_FOOT_ANGLE
    landing = (_num(kin.ankle_from_heel(ca.DM([0.0, 0.0]), q6i)), q6i)
    stance = _num(kin.ankle_from_heel(ca.DM([0.0, 0.0]), 0.0))
    strike[:2] = _reachable(kin, strike[:2], [landing[0], stance])
    motion = _Motion([(t_ds, q_m[:3], dq_m[:3]), (t_ds + t_ss, strike, np.array([v_i, 0.0, 0.0])),
                      (t_ds + t_ss + t_settle, rest.q[:3], np.zeros(3))])
    pose_i, rate_i = motion.at(t_ds + t_ss)
    takeoff = (_num(kin.ankle_from_toe(ca.DM([l_f - l_rear, 0.0]), q_m[8])), q_m[8])
    w[nlp.slices["t_ss"]], w[nlp.slices["t_ds_2"]] = t_ss, t_settle
    w[nlp.slices["ss_knots"]] = _ss_knots(nlp, motion, t_ds, t_ss, takeoff, landing)
    # the final double support is in its own frame (legs swapped; l_s = 0: no shift)
    w[nlp.slices["x_i"]] = [pose_i[2], *_leg(kin, pose_i[:2], landing[0]), q6i, *rate_i]
    w[nlp.slices["ds_2_knots"]] = _ds_knots(nlp, "double_support_2", motion, t_ds + t_ss, t_settle,
                                            (q6i, 0.0), (0.0, 0.0), l_f)
    return nlp.within_bounds(w)


# -- solving -------------------------------------------------------------------------------
@dataclass
class StepProblem:
    """A non-periodic step to solve: its kind and speeds, the solver of its NLP, the NLP
    parameter p (its boundary states, :func:`~bipgait_ros.gait.nlp.boundary_parameters`)
    and an initial guess w0 with where it came from, and the multipliers it starts with,
    if any."""

    kind: str
    from_speed: float
    to_speed: float
    solvers: StepSolvers
    step_kind: StepKind
    p: np.ndarray
    w0: np.ndarray
    origin: str
    multipliers: tuple | None = None  # (lam_x, lam_g) to start w0 with (a primal-dual start)
    fallbacks: list = field(default_factory=list)  # (w0, origin, multipliers) tried in turn if w0 fails

    @property
    def label(self) -> str:
        return f"{self.kind} {self.from_speed:.3f} -> {self.to_speed:.3f} m/s"

    def start_first(self, z, origin: str, multipliers: tuple | None = None) -> None:
        """Start from ``z`` (another optimum's unknowns, clipped into the bounds) first; the
        start the problem had becomes its first fallback."""
        self.fallbacks.insert(0, (self.w0, self.origin, self.multipliers))
        self.w0, self.origin, self.multipliers = self.nlp.within_bounds(z), origin, multipliers

    @property
    def nlp(self) -> GaitNLP:
        return self.solvers.nlp(self.step_kind)

    @property
    def solver(self) -> GaitSolver:
        return self.solvers.get(self.step_kind)


def transition_problem(solvers: StepSolvers, a: GaitResult, b: GaitResult) -> StepProblem:
    """From gait A's end state to gait B's start state (l_s = l_B)."""
    entry, exit_ = (BoundaryState.at_start(r.cycle, r.cycle.step_length) for r in (a, b))
    p = boundary_parameters(entry.l_rear, exit_.l_rear, entry.triple(), exit_.triple())
    nlp = solvers.nlp(BOUNDED_STEP)
    guess_a, guess_b = (_cycle_guess(nlp, _cycle_parts(solvers, r)) for r in (a, b))
    # if this start fails, the ones used before it (the steps alone), so that no transition
    # solved before is lost
    return StepProblem("transition", a.cycle.speed, b.cycle.speed, solvers, BOUNDED_STEP, p,
                       _single_support_towards(nlp, guess_a, guess_b),
                       "gait A's step, its single support towards B's, with A's cycle multipliers",
                       _cycle_multipliers(solvers, BOUNDED_STEP, a),
                       [(guess_a, "gait A's step", None), (guess_b, "gait B's step", None)])


def start_problem(solvers: StepSolvers, b: GaitResult) -> StepProblem:
    """From the rest stance into gait B's start state."""
    rest = solvers.rest()
    exit_ = BoundaryState.at_start(b.cycle, b.cycle.step_length)
    p = boundary_parameters(0.0, exit_.l_rear, rest.triple(), exit_.triple())
    return StepProblem("start", 0.0, b.cycle.speed, solvers, BOUNDED_STEP, p,
                       _start_guess(solvers.nlp(BOUNDED_STEP), rest, exit_),
                       "hip accelerating from rest into the gait's start state")


def stop_problem(solvers: StepSolvers, a: GaitResult) -> StepProblem:
    """From gait A's end state into the rest stance (in the final double support's
    frame: the landed foot is the front one)."""
    rest = solvers.rest()
    entry = BoundaryState.at_start(a.cycle, a.cycle.step_length)
    p = boundary_parameters(entry.l_rear, 0.0, entry.triple(), rest.triple())
    return StepProblem("stop", a.cycle.speed, 0.0, solvers, STOP_STEP, p,
                       _stop_guess(solvers.nlp(STOP_STEP), _cycle_parts(solvers, a), rest, entry.l_rear),
                       "the cycle's double support, the hip decelerating to rest")


def step_from_solution(problem: StepProblem, solution: GaitSolution) -> Step:
    """The verified step of an optimum of ``problem``; :class:`GaitFailure` if IPOPT
    did not succeed or the 1 kHz verification fails."""
    nlp, p, rep = problem.nlp, problem.p, solution.report
    if not rep.success:
        reason = "infeasible" if rep.status in INFEASIBLE_STATUSES else "solver_failure"
        raise GaitFailure(reason, f"no feasible optimum for the {problem.label}: {rep.status} after "
                          f"{rep.iterations} iterations, {rep.solve_time_s:.1f} s ({solution.initial_guess})", solution)
    samples, figures, verification = sample_step(nlp, solution.z, p)
    if not verification["passed"]:
        raise GaitFailure("verification_failed", f"the {problem.label} violates constraints on the 1 kHz grid: "
                          + "; ".join(verification["failures"]), solution)
    data = nlp.evaluate_spline_data(solution.z[: nlp.n_w], p)
    b = nlp.boundary(p)
    step = Step(problem.kind, problem.from_speed, problem.to_speed, nlp.robot, float(b["l_s"]), tuple(data[1]),
                samples["t"], samples["phase"], samples["q"], samples["dq"], samples["ddq"], samples["u"],
                samples["forces"], figures, verification, solution)
    step.entry = BoundaryState.at_start(step, float(b["l_rear"]))
    step.exit = BoundaryState.after(step, step.step_length)
    return step


def solve_problem(problem: StepProblem, warm: GaitSolution | None = None, on_progress=None, cancel=None) -> Step:
    """IPOPT on ``problem`` from its guess (then its fallbacks), or warm from an earlier
    optimum of the same NLP (its unknowns and multipliers: no fallback), verified;
    :class:`GaitFailure` if not. ``cancel`` (a threading.Event) stops a running solve
    (:class:`~bipgait_ros.gait.solve.SolveCancelled`)."""
    nlp = problem.nlp
    if warm is not None:
        w0 = nlp.within_bounds(warm.z)
        starts = [(w0, f"warm start from {warm.notes.get('label', warm.initial_guess)}", (warm.lam_x, warm.lam_g),
                   WARM_PRIMAL_DUAL)]
    else:
        starts = [(w, origin, mult, CARRIED_START)
                  for w, origin, mult in [(problem.w0, problem.origin, problem.multipliers), *problem.fallbacks]]
    failures = []
    for w0, origin, multipliers, settings in starts:
        solution = problem.solver.solve_parameters(problem.p, nlp.lift(w0, problem.p), origin, multipliers,
                                                   on_progress, cancel, settings=settings)
        solution.notes["label"] = problem.label
        try:
            return step_from_solution(problem, solution)
        except GaitFailure as exc:
            failures.append(exc)
    if len(failures) == 1:
        raise failures[0]
    raise GaitFailure(failures[-1].reason, "; ".join(str(f) for f in failures), failures[-1].solution)


def solve_transition(solvers: StepSolvers, a: GaitResult, b: GaitResult, warm: Step | None = None) -> Step:
    """The optimal step from gait A's end state to gait B's start state (l_s = l_B)."""
    return solve_problem(transition_problem(solvers, a, b), warm.solution if warm is not None else None)


def solve_start(solvers: StepSolvers, b: GaitResult, warm: Step | None = None) -> Step:
    """The optimal first step from the rest stance into gait B's start state."""
    return solve_problem(start_problem(solvers, b), warm.solution if warm is not None else None)


def solve_stop(solvers: StepSolvers, a: GaitResult, warm: Step | None = None) -> Step:
    """The optimal last step from gait A's end state into the rest stance."""
    return solve_problem(stop_problem(solvers, a), warm.solution if warm is not None else None)
