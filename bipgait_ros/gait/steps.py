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
from bipgait_ros.gait.nlp import BOUNDED_STEP, CYCLE_STEP, STOP_STEP, GaitNLP, GaitOptions, boundary_parameters
from bipgait_ros.gait.phases import Phases
from bipgait_ros.gait.pipeline import INFEASIBLE_STATUSES, GaitFailure, GaitResult
from bipgait_ros.gait.solve import GaitSolution, GaitSolver
from bipgait_ros.gait.transitions import SWAP, X_M, heel_strike_posture, next_step_frame, toe_off_posture
from bipgait_ros.gait.verify import FORCE_SWAP, U_SWAP, sample_step
from bipgait_ros.model.dynamics import BipedDynamics
from bipgait_ros.model.robot import RobotParams

KINDS = ("start", "cycle", "transition", "stop")

REST_KNEE_FLEXION = 0.2
"""rad: the rest stance's knees are bent at least this much."""

SETTLE_GUESS_DURATION = 0.6
"""s: the initial guess's final double support of a stop step."""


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
    """The IPOPT solvers of the three step NLPs for one robot and options, built on first
    use (a few seconds each; the first build on a machine compiles their blocks)."""

    def __init__(self, robot: RobotParams, options: GaitOptions = GaitOptions(), cycle: GaitSolver | None = None,
                 compile_dir=None):
        self.robot, self.options, self.compile_dir = robot, options, compile_dir
        self._solvers = {"cycle": cycle} if cycle is not None else {}
        self._rest = None

    def get(self, kind) -> GaitSolver:
        if kind.name not in self._solvers:
            self._solvers[kind.name] = GaitSolver(self.robot, self.options, compile_dir=self.compile_dir, kind=kind)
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
    nlp = solvers.cycle.nlp
    w = result.solution.z[: nlp.n_w]
    return {name: w[sl] for name, sl in nlp.slices.items()} | {"x_m": w[nlp.slices["x_b"]][list(X_M)]}


def _linear_knots(nlp: GaitNLP, key: str, start, end) -> np.ndarray:
    """Interior knots on the straight line between two sets of phase coordinates."""
    tau = nlp.spline(key).knots[1:-1]
    return np.concatenate([start + s * (end - start) for s in tau])


def _bridge_guess(nlp: GaitNLP, a: dict, b: dict) -> np.ndarray:
    """A transition between two cycles: the mean of their steps."""
    w = np.zeros(nlp.n_w)
    for name in ("t_ds", "t_ss", "x_m", "ds_knots", "ss_knots"):
        w[nlp.slices[name]] = 0.5 * (a[name] + b[name])
    return w


def _start_guess(nlp: GaitNLP, rest: BoundaryState, b: dict) -> np.ndarray:
    """From rest into gait B: B's step, its double support from the rest posture."""
    w = np.zeros(nlp.n_w)
    for name in ("t_ss", "x_m", "ss_knots"):
        w[nlp.slices[name]] = b[name]
    w[nlp.slices["t_ds"]] = 0.3
    q_m, _ = toe_off_posture(nlp.dyn.kin, b["x_m"], 0.0)
    coords = list(nlp.ds_coords)
    w[nlp.slices["ds_knots"]] = _linear_knots(nlp, "double_support", rest.q[coords], _num(q_m)[coords])
    return w


def _stop_guess(nlp: GaitNLP, a: dict, rest: BoundaryState, l_rear: float) -> np.ndarray:
    """From gait A into rest: A's double support, a swing to beside the stance foot,
    a heel strike from the rest posture, straight lines in between."""
    kin = nlp.dyn.kin
    w = np.zeros(nlp.n_w)
    for name in ("t_ds", "t_ss", "x_m", "ds_knots"):
        w[nlp.slices[name]] = a[name]
    w[nlp.slices["t_ds_2"]] = SETTLE_GUESS_DURATION
    x_i = np.concatenate([rest.q[2:5], [0.05, 0.05, 0.0, 0.0]])
    w[nlp.slices["x_i"]] = x_i
    q_m, _ = toe_off_posture(kin, a["x_m"], l_rear)
    q_i, dq_i = heel_strike_posture(kin, x_i, 0.0)
    q_f, _ = next_step_frame(q_i, dq_i, 0.0)
    ss = list(nlp.coords("single_support"))
    w[nlp.slices["ss_knots"]] = _linear_knots(nlp, "single_support", _num(q_m)[ss], _num(q_f)[ss])
    ds = list(nlp.ds_coords)
    w[nlp.slices["ds_2_knots"]] = _linear_knots(nlp, "double_support_2", _num(q_i)[ds], rest.q[ds])
    return np.clip(w, nlp.lbz[: nlp.n_w], nlp.ubz[: nlp.n_w])


# -- solving -------------------------------------------------------------------------------
def _solve_bounded(solver: GaitSolver, kind: str, from_speed: float, to_speed: float, p, w0, origin: str,
                   warm: Step | None = None) -> Step:
    """One bounded or stop step from w0 (or warm from an earlier step of the same NLP),
    verified; :class:`GaitFailure` if not."""
    nlp = solver.nlp
    multipliers = None
    label = f"{kind} {from_speed:.3f} -> {to_speed:.3f} m/s"
    if warm is not None:
        w0 = np.clip(warm.solution.z[: nlp.n_w], nlp.lbz[: nlp.n_w], nlp.ubz[: nlp.n_w])
        multipliers = (warm.solution.lam_x, warm.solution.lam_g)
        origin = f"warm start from the {warm.kind} {warm.from_speed:.3f} -> {warm.to_speed:.3f} m/s"
    solution = solver.solve_parameters(p, nlp.lift(w0, p), origin, multipliers)
    rep = solution.report
    if not rep.success:
        reason = "infeasible" if rep.status in INFEASIBLE_STATUSES else "solver_failure"
        raise GaitFailure(reason, f"no feasible optimum for the {label}: {rep.status} after {rep.iterations} "
                          f"iterations, {rep.solve_time_s:.1f} s ({origin})", solution)
    samples, figures, verification = sample_step(nlp, solution.z, p)
    if not verification["passed"]:
        raise GaitFailure("verification_failed", f"the {label} violates constraints on the 1 kHz grid: "
                          + "; ".join(verification["failures"]), solution)
    data = nlp.evaluate_spline_data(solution.z[: nlp.n_w], p)
    b = nlp.boundary(p)
    step = Step(kind, from_speed, to_speed, nlp.robot, float(b["l_s"]), tuple(data[1]), samples["t"],
                samples["phase"], samples["q"], samples["dq"], samples["ddq"], samples["u"], samples["forces"],
                figures, verification, solution)
    step.entry = BoundaryState.at_start(step, float(b["l_rear"]))
    step.exit = BoundaryState.after(step, step.step_length)
    return step


def solve_transition(solvers: StepSolvers, a: GaitResult, b: GaitResult, warm: Step | None = None) -> Step:
    """The optimal step from gait A's end state to gait B's start state (l_s = l_B)."""
    entry, exit_ = (BoundaryState.at_start(r.cycle, r.cycle.step_length) for r in (a, b))
    p = boundary_parameters(entry.l_rear, exit_.l_rear, entry.triple(), exit_.triple())
    w0 = _bridge_guess(solvers.get(BOUNDED_STEP).nlp, _cycle_parts(solvers, a), _cycle_parts(solvers, b))
    return _solve_bounded(solvers.get(BOUNDED_STEP), "transition", a.cycle.speed, b.cycle.speed, p, w0,
                          "mean of the two cycles", warm)


def solve_start(solvers: StepSolvers, b: GaitResult, warm: Step | None = None) -> Step:
    """The optimal first step from the rest stance into gait B's start state."""
    rest = solvers.rest()
    exit_ = BoundaryState.at_start(b.cycle, b.cycle.step_length)
    p = boundary_parameters(0.0, exit_.l_rear, rest.triple(), exit_.triple())
    w0 = _start_guess(solvers.get(BOUNDED_STEP).nlp, rest, _cycle_parts(solvers, b))
    return _solve_bounded(solvers.get(BOUNDED_STEP), "start", 0.0, b.cycle.speed, p, w0,
                          "the cycle's step from the rest posture", warm)


def solve_stop(solvers: StepSolvers, a: GaitResult, warm: Step | None = None) -> Step:
    """The optimal last step from gait A's end state into the rest stance."""
    rest = solvers.rest()
    entry = BoundaryState.at_start(a.cycle, a.cycle.step_length)
    # the rest stance in the final double support's frame: the landed foot is the front one
    p = boundary_parameters(entry.l_rear, 0.0, entry.triple(), rest.triple())
    nlp = solvers.get(STOP_STEP).nlp
    w0 = _stop_guess(nlp, _cycle_parts(solvers, a), rest, entry.l_rear)
    return _solve_bounded(solvers.get(STOP_STEP), "stop", a.cycle.speed, 0.0, p, w0,
                          "the cycle's double support, straight lines to rest", warm)
