"""The step's parametric optimisation problem (paper section 5, eqs. 55-61).

Unknowns (eq. 55): T_DS, T_SS, x_B (eq. 51) and the interior knot values of the
splined coordinates of each phase; the speed V is a parameter and the step length
follows from eq. (52), l_s = V (T_DS + T_SS), so that relation holds exactly.

Minimise J = (1 - xi) J_DS + xi J_SS (eq. 58), J_phase = integral of u^T W u (eq. 59),
by Gauss-Legendre quadrature on every spline interval, subject to every constraint of
section 4 at several points per spline interval (not only at knots) and, at both phase
switches, acceleration continuity (eq. 53) plus the vanishing contact forces that make
torques and forces continuous (MODEL.md). Periodicity with leg swap and the impactless
transitions hold by construction (``transitions.py``); the DS closure (eq. 10) by the
choice of splined coordinates (``phases.py``).

The whole problem is one CasADi SX graph, so IPOPT gets exact first and second
derivatives.

A step is a sequence of phase models (:class:`StepKind`): the periodic cycle above, or
a step whose boundary states are given (transition and start steps, and the stop step
that ends in a rest stance; docs/WALKING.md). Every kind shares the splines, the
instants, the path constraints and the criterion; only the junctions differ.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cached_property

import casadi as ca
import numpy as np
import scipy.sparse as sp

from bipgait_ros.gait.phases import POINT_OUTPUTS, SS_COORDS, Phases, obstacle_height
from bipgait_ros.gait.splines import ClampedSpline, gauss_legendre_points
from bipgait_ros.gait.transitions import (SWAP, X_B_NAMES, X_I, X_M, heel_strike_posture, next_step_frame,
                                          toe_off_posture, transition_postures)
from bipgait_ros.model.dynamics import BipedDynamics
from bipgait_ros.model.robot import RobotParams

DENSE_JOINT_CHECKS = 16
"""Instants per spline interval at which the splined legs' joint bounds are imposed."""

FORMULATION = 2
"""Version of the unknowns' layout z; stored solutions of another version do not fit."""

PHASES = ("double_support", "single_support")
"""The phase models; a step is a sequence of them (:class:`StepKind`)."""

SETTLE_MAX_DURATION = 2.0
"""s: the longest final double support of a stop step (it brings the robot to rest)."""

SWITCH_CHECK = 0.125
"""Share of a check spacing: where a non-periodic step's double support has one more
check inside each of its ends (``GaitNLP._instants``)."""

OBSTACLE_SCALE = 0.05
"""m: the scale of obstacle margins (eq. 35)."""

ACCEL_SCALE = 10.0
"""rad/s^2 (and m/s^2): the scale of acceleration-continuity residuals."""

FAMILIES = (
    "unilaterality",          # eqs. (27)-(28)
    "friction",               # eqs. (31)-(32)
    "torque",                 # eq. (30)
    "joint_bounds",           # eqs. (33)-(34)
    "swing_clearance",        # eq. (35)'s arc or the clearance profile (swing heel, toe)
    "foot_ground",            # DS: front toe and rear heel above the ground
    "step_length",            # l_s within bounds (eq. 52 defines it)
    "acceleration_continuity",  # eq. (53), both switches
    "switch_forces",          # leaving/arriving foot force zero at the switches
    "normal_force",           # peak total normal ground force (GaitOptions.max_normal_force)
)
"""Constraint families reported by verification; the NLP also has "spline_lifting"."""

BACKED_OFF = ("unilaterality", "friction", "normal_force")
"""Families the NLP imposes with GaitOptions.contact_backoff to spare (verify.py judges
them at zero tolerance when the back-off is on; "swing_clearance" likewise with
clearance_backoff and the clearance profile)."""

CLEARANCES = ("profile", "obstacle")

PAPER_FORMULATION = dict(swing_clearance="obstacle", clearance_backoff=0.0, contact_backoff=0.0,
                         min_double_support=0.02, max_normal_force=0.0)
"""The GaitOptions fields that give back the paper's constraints (section 4): the virtual
obstacle of eq. (35), no back-off, the former 20 ms floor of T_DS and no force bound."""


def clearance_profile(tau, height: float, window: float) -> np.ndarray:
    """Required height of the swing heel and toe at normalised single-support times tau.

    ``height`` over the whole swing except a lift-off window [0, window] and a touch-down
    window [1 - window, 1], where it rises from and falls to 0 with a quintic
    "smootherstep" (zero slope and curvature at both ends of the ramp). Zero curvature
    at 0 and 1 matters: the impactless switches leave the swing toe and land the swing
    heel at zero velocity, so their height grows like t^2 and could not follow a ramp
    with a curvature of its own there.
    """
    tau = np.asarray(tau, dtype=float)
    x = np.clip(np.minimum(tau, 1.0 - tau) / window, 0.0, 1.0)
    return height * x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


@dataclass(frozen=True)
class GaitOptions:
    """Discretisation and solver settings; every field changes the result's identity."""

    knots_ds: int = 5
    knots_ss: int = 9
    # Uniform path-constraint instants per spline interval (besides the Gauss nodes).
    # Double support is short and its weight transfer fast, so it is checked densely.
    checks_per_interval_ds: int = 16
    checks_per_interval_ss: int = 4
    quadrature_per_interval: int = 4
    force_split: str = "pinv"
    closure: str = "exact"            # or "penalty": the paper's eqs. (17)-(18)
    closure_weight: float = 1.0e10    # r_R = r_F of eq. (17), N^2 m^2 per m^2 (1e8 left 4 mm)
    tol: float = 1e-8
    max_iter: int = 3000
    min_step_length: float = 0.2
    max_step_length: float = 1.0
    # Gait quality (docs/MODEL.md, "Gait-quality constraints"); PAPER_FORMULATION gives
    # back the paper's section 4.
    swing_clearance: str = "profile"  # or "obstacle": the paper's arc, eq. (35)
    clearance_height: float = 0.02   # m, heel and toe above the ground ("profile")
    clearance_window: float = 0.25   # share of T_SS at lift-off and at touch-down ("profile")
    clearance_backoff: float = 0.003  # m the NLP adds to clearance_height ("profile")
    contact_backoff: float = 5.0     # N spared in unilaterality, friction and normal force
    min_double_support: float = 0.05  # s, lower bound of T_DS
    max_normal_force: float = 2.0    # peak total normal ground force / weight; 0: no bound

    def __post_init__(self):
        if self.swing_clearance not in CLEARANCES:
            raise ValueError(f"swing_clearance must be one of {CLEARANCES}, got {self.swing_clearance!r}")
        checks = (("clearance_height", self.clearance_height, 0.0, 0.2, "m"),
                  ("clearance_window", self.clearance_window, 0.0, 0.5, "share of T_SS"),
                  ("clearance_backoff", self.clearance_backoff, 0.0, 0.05, "m"),
                  ("contact_backoff", self.contact_backoff, 0.0, 100.0, "N"),
                  ("min_double_support", self.min_double_support, 0.01, 0.8, "s"),
                  ("max_normal_force", self.max_normal_force, 0.0, 10.0, "times the weight, 0 for no bound"))
        for name, value, lo, hi, unit in checks:
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and lo <= value <= hi):
                raise ValueError(f"{name} = {value!r} is out of range: it must lie in [{lo}, {hi}] ({unit})")
        if self.swing_clearance == "profile" and self.clearance_window == 0.0:
            raise ValueError("clearance_window must be > 0: the swing toe leaves and the heel lands on the ground")
        if 0.0 < self.max_normal_force <= 1.0:
            raise ValueError(f"max_normal_force = {self.max_normal_force} cannot be met: walking needs a peak "
                             "normal force above the weight (> 1), or 0 for no bound")

    @classmethod
    def paper(cls, **overrides) -> "GaitOptions":
        """The paper's formulation (PAPER_FORMULATION), with other fields as given."""
        return cls(**{**PAPER_FORMULATION, **overrides})

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class StepKind:
    """The shape of a step's NLP: its phase models in order, and what holds its ends.

    As in Crocoddyl's shooting problem, a step is a sequence of phase models sharing one
    code path (splines, instants, path constraints, criterion); the kinds differ only at
    the junctions. Between phases: the switch conditions (eq. 53 and the vanishing
    switch forces of MODEL.md). At the ends: periodicity with the legs swapped (a cycle,
    eq. 41; the NLP parameter is the speed, eq. 52), or boundary states given as NLP
    parameters (:func:`boundary_parameters`): the end state of the step before and the
    start state of the step after, matched in position, velocity and acceleration, which
    makes torques and contact forces continuous too (they are functions of the state).
    """

    name: str
    phases: tuple
    periodic: bool


CYCLE_STEP = StepKind("cycle", PHASES, periodic=True)
BOUNDED_STEP = StepKind("bounded", PHASES, periodic=False)
"""Transition and start steps: (i) given (gait A's, or a rest stance), (f) given (gait B's)."""
STOP_STEP = StepKind("stop", PHASES + ("double_support",), periodic=False)
"""A step and the double support after it, ending in a rest stance."""

N_BOUNDARY_PARAMETERS = 2 + 6 * 9
"""l_rear, l_s, then q, dq, ddq at the entry and at the exit (9 each)."""


def boundary_parameters(l_rear: float, l_s: float, entry, exit) -> np.ndarray:
    """The NLP parameter of a non-periodic step.

    ``l_rear``: the length of the step before (its rear toe is at l_F - l_rear, 0);
    ``l_s``: this step's length (where its swing heel lands). ``entry``: (q, dq, ddq) at
    the step's start, in its frame; ``exit``: (q, dq, ddq) where it ends, in the frame of
    the double support that follows its single support (the next step's start, or the
    stop step's final double support at rest).
    """
    parts = [[l_rear, l_s]] + [np.asarray(v, dtype=float).ravel() for v in (*entry, *exit)]
    p = np.concatenate(parts)
    if p.size != N_BOUNDARY_PARAMETERS:
        raise ValueError("entry and exit must each be (q, dq, ddq) with 9 values each")
    return p


def _phase_keys(phases) -> tuple:
    """Unique names of a step's phases: the model's name, then name_2, ... for repeats."""
    keys, seen = [], {}
    for phase in phases:
        seen[phase] = seen.get(phase, 0) + 1
        keys.append(phase if seen[phase] == 1 else f"{phase}_{seen[phase]}")
    return tuple(keys)


_SHORT = {"double_support": "ds", "single_support": "ss"}


class _Constraints:
    """Collects g(w) >= lb, <= ub by family, Crocoddyl-style small pieces."""

    def __init__(self):
        self.exprs, self.lb, self.ub, self.family = [], [], [], []

    def add(self, family: str, expr, lb, ub):
        expr = ca.vec(expr)
        n = expr.numel()
        self.exprs.append(expr)
        for bounds, value in ((self.lb, lb), (self.ub, ub)):
            # matrix bounds follow ca.vec's column-major order
            flat = np.asarray(value, dtype=float).ravel(order="F")
            bounds.append(np.broadcast_to(flat, (n,)).copy() if flat.size == 1 else flat)
        self.family += [family] * n

    def stack(self):
        return ca.vertcat(*self.exprs), np.concatenate(self.lb), np.concatenate(self.ub), np.array(self.family)


def _row_slices(names, sizes) -> dict:
    """{name: slice of rows} for blocks of ``sizes`` rows stacked in ``names`` order."""
    ends = np.cumsum(sizes)
    return {k: slice(int(e - n), int(e)) for k, n, e in zip(names, sizes, ends)}


class GaitNLP:
    """The NLP of one kind of step for one robot and one set of options.

    A cycle step (the default) is solvable at any speed, its parameter; a bounded or stop
    step at any boundary states, its parameters (:func:`boundary_parameters`).
    """

    def __init__(self, robot: RobotParams, options: GaitOptions = GaitOptions(), dyn: BipedDynamics | None = None,
                 kind: StepKind = CYCLE_STEP):
        if options.knots_ds < 3 or options.knots_ss < 3:
            raise ValueError("each phase needs at least 3 knots (one free interior knot)")
        self.robot = robot
        self.options = options
        self.kind = kind
        self.dyn = dyn or BipedDynamics(robot)
        self.phases = Phases(self.dyn, options.force_split, options.closure)
        self.ds_coords = self.phases.ds_coords
        self.spline_ds = ClampedSpline(options.knots_ds)
        self.spline_ss = ClampedSpline(options.knots_ss)
        self.phase_keys = _phase_keys(kind.phases)
        self.phase_model = dict(zip(self.phase_keys, kind.phases))
        self.n_p = 1 if kind.periodic else N_BOUNDARY_PARAMETERS
        self.output_rows = {}
        self._compiled_instants: dict = {}
        self.slices = self._layout()
        self.n_w = self.slices[self.knot_slice(self.phase_keys[-1])].stop
        self._build()

    # -- layout of the core unknowns w -------------------------------------------------
    def knot_slice(self, key: str) -> str:
        """Name in ``slices`` of a phase's interior knots: ds_knots, ss_knots, ds_2_knots."""
        return _SHORT[self.phase_model[key]] + key[len(self.phase_model[key]):] + "_knots"

    def coords(self, key: str) -> tuple:
        return self.ds_coords if self.phase_model[key] == "double_support" else SS_COORDS

    def spline(self, key: str) -> ClampedSpline:
        return self.spline_ds if self.phase_model[key] == "double_support" else self.spline_ss

    def _junctions(self) -> list:
        """Names of the free junction postures between consecutive phases: x_m (toe-off)
        after a double support, x_i (heel strike) after a single support."""
        return ["x_m" if self.phase_model[a] == "double_support" else "x_i" for a in self.phase_keys[:-1]]

    def _layout(self) -> dict:
        """w = (phase durations, junction postures, interior knots per phase).

        A cycle's layout is unchanged from FORMULATION 2: (T_DS, T_SS, x_B, knots): x_B
        holds both junctions, (i) being the periodic end."""
        slices, offset = {}, 0
        for key in self.phase_keys:
            slices["t_" + self.knot_slice(key)[:-len("_knots")]] = slice(offset, offset + 1)
            offset += 1
        junctions = [("x_b", len(X_B_NAMES))] if self.kind.periodic else [(j, len(X_M)) for j in self._junctions()]
        for name, size in junctions:
            if name in slices:
                raise ValueError(f"step kind {self.kind.name}: two junctions named {name}")
            slices[name] = slice(offset, offset + size)
            offset += size
        for key in self.phase_keys:
            n = (self.spline(key).n_knots - 2) * len(self.coords(key))
            slices[self.knot_slice(key)] = slice(offset, offset + n)
            offset += n
        return slices

    # -- spline data from the unknowns ----------------------------------------------
    def boundary(self, p) -> dict:
        """The parts of a non-periodic step's parameter (:func:`boundary_parameters`)."""
        names = ("q_entry", "dq_entry", "ddq_entry", "q_exit", "dq_exit", "ddq_exit")
        out = {"l_rear": p[0], "l_s": p[1]}
        out.update({k: p[2 + 9 * i: 11 + 9 * i] for i, k in enumerate(names)})
        return out

    def step_lengths(self, w, p):
        """(l_rear, l_s): the step before's length (rear toe at l_F - l_rear) and this
        step's. A cycle's l_s = V (T_DS + T_SS) (eq. 52), and l_rear = l_s."""
        if self.kind.periodic:
            l_s = p[0] * sum(w[k] for k in range(len(self.phase_keys)))
            return l_s, l_s
        return p[0], p[1]

    def geometry(self, key: str, l_rear, l_s) -> list:
        """A phase's geometric arguments: in double support the rear foot's step length
        (the first double support's is l_rear, one after this step's single support is in
        the next frame, l_s); in single support (l_s, l_rear): landing and take-off."""
        if self.phase_model[key] == "single_support":
            return [l_s] if self.kind.periodic else [l_s, l_rear]
        return [l_rear if key == self.phase_keys[0] else l_s]

    def _phase_ends(self, w, p, l_rear, l_s) -> dict:
        """Per phase (q, dq) at its start and end, each in the phase's frame."""
        kin = self.dyn.kin
        if self.kind.periodic:
            tp = transition_postures(kin, w[self.slices["x_b"]], l_s)
            return {"double_support": (tp.q_i, tp.dq_i, tp.q_m, tp.dq_m),
                    "single_support": (tp.q_m, tp.dq_m, tp.q_f, tp.dq_f)}
        b = self.boundary(p)
        state, ends = (b["q_entry"], b["dq_entry"]), {}
        for k, key in enumerate(self.phase_keys):
            single = self.phase_model[key] == "single_support"
            if k == len(self.phase_keys) - 1:
                end = next_step_frame(b["q_exit"], b["dq_exit"], l_s) if single else (b["q_exit"], b["dq_exit"])
                following = None
            elif single:  # heel strike, given in the next frame
                following = heel_strike_posture(kin, w[self.slices["x_i"]], l_s)
                end = next_step_frame(*following, l_s)
            else:
                following = end = toe_off_posture(kin, w[self.slices["x_m"]], self.geometry(key, l_rear, l_s)[0])
            ends[key] = (*state, *end)
            state = following
        return ends

    def spline_data(self, w, p):
        """({phase: P}, [T per phase], l_rear, l_s): each phase's knot values and end slopes."""
        l_rear, l_s = self.step_lengths(w, p)
        durations = [w[k] for k in range(len(self.phase_keys))]
        ends = self._phase_ends(w, p, l_rear, l_s)
        data = {}
        for key, duration in zip(self.phase_keys, durations):
            coords, knots = self.coords(key), self.spline(key).n_knots
            inner = ca.reshape(w[self.slices[self.knot_slice(key)]], len(coords), knots - 2).T

            def pick(v):
                return ca.horzcat(*[v[c] for c in coords])

            q0, dq0, q1, dq1 = ends[key]
            # rows: y_0, interior knots, y_end, then the end slopes dq/dtau = T dq/dt
            data[key] = ca.vertcat(pick(q0), inner, pick(q1), duration * pick(dq0), duration * pick(dq1))
        return data, durations, l_rear, l_s

    def evaluate_spline_data(self, w, p):
        """:meth:`spline_data` in numbers: ({phase: P}, [T], l_rear, l_s)."""
        out = [np.array(v, dtype=float) for v in self.spline_data_function(np.asarray(w, dtype=float), p)]
        n = len(self.phase_keys)
        return (dict(zip(self.phase_keys, out[:n])), [v.item() for v in out[n:2 * n]],
                out[2 * n].item(), out[2 * n + 1].item())

    def use_compiled_instants(self, functions: dict) -> None:
        """Compiled copies of the instant functions, by phase model (derivatives.py's value
        blocks), for :meth:`phase_at`: the same values, 5x faster than CasADi's virtual
        machine on the 1 kHz grid of a step's verification."""
        self._compiled_instants = dict(functions)

    def phase_at(self, key: str, p, duration, geometry, tau):
        """The phase's instant outputs (POINT_OUTPUTS, the cost density and, in single
        support, the obstacle margins) at normalised times tau, from spline data p, as
        arrays with one column per tau."""
        model = self.phase_model[key]
        tau, p = np.atleast_1d(tau), np.asarray(p, dtype=float)
        n = len(tau)
        y = np.vstack([(self.spline(key).basis(tau, d) @ p).T for d in (0, 1, 2)])
        arg = np.vstack([y, np.full((1, n), float(duration)), *[np.full((1, n), float(g)) for g in geometry]])
        out = np.array(self._compiled_instants.get(model, self.instant[model]).map(n)(arg))
        return {k: out[rows, :] for k, rows in self.output_rows[model].items()}

    # -- the NLP --------------------------------------------------------------------
    def _instants(self, knots, checks_per_interval, near_ends: bool = False):
        """Instants of a phase, sorted: uniform checks (and, if ``near_ends``, one more
        check SWITCH_CHECK of a check spacing inside each end) and the Gauss nodes.

        Returns (tau, indices of the Gauss nodes in tau, Gauss weights). Every instant
        carries the path constraints; the Gauss nodes also carry the criterion.
        """
        o = self.options
        checks = np.linspace(0.0, 1.0, (knots - 1) * checks_per_interval + 1)
        if near_ends:
            inset = SWITCH_CHECK * checks[1]
            checks = np.concatenate([checks, [inset, 1.0 - inset]])
        nodes, weights = gauss_legendre_points(knots - 1, o.quadrature_per_interval)
        tau = np.concatenate([checks, nodes])
        order = np.argsort(tau, kind="stable")
        position = np.empty_like(order)
        position[order] = np.arange(len(tau))
        return tau[order], position[len(checks):], weights

    def _build(self):
        r, o = self.robot, self.options
        # The point functions are SX, expanded into one SX graph over the instants of
        # each phase. The B-spline control points C of each phase are lifted into the
        # unknowns (spline data P(w) = K C as equality constraints), z = (w, C per phase):
        # an instant's spline values Y = N(tau) C depend on four control points, so the
        # constraint Jacobian and the Lagrangian Hessian are sparse and the KKT matrix
        # banded (issue 6), with only the transition parameters coupling everything.
        w_sx, p_sx = ca.SX.sym("w", self.n_w), ca.SX.sym("p", self.n_p)
        data, durations, l_rear, l_s = self.spline_data(w_sx, p_sx)
        self.spline_data_function = ca.Function(
            "spline_data", [w_sx, p_sx], [*data.values(), *durations, l_rear, l_s])
        self.lifted = {}
        offset = self.n_w
        checks = {"double_support": o.checks_per_interval_ds, "single_support": o.checks_per_interval_ss}
        for key in self.phase_keys:
            spline, dim = self.spline(key), len(self.coords(key))
            # A non-periodic step's double support checks its contact forces just after
            # the arriving heel touches and just before the leaving toe lifts: the force
            # there starts from zero in a direction the end states do not fix (a stop
            # step's final double support broke the friction cone within 0.2 ms of its
            # heel strike, between the uniform checks).
            near_ends = not self.kind.periodic and self.phase_model[key] == "double_support"
            tau, gauss, weights = self._instants(spline.n_knots, checks[self.phase_model[key]], near_ends)
            basis = np.vstack([spline.local_basis(tau, d) for d in (0, 1, 2)])  # (3N, n+2)
            n_c = spline.n_params * dim
            self.lifted[key] = dict(control=slice(offset, offset + n_c), dim=dim, n=len(tau), tau=tau,
                                    gauss=gauss, weights=weights, basis=basis,
                                    control_map=spline.control_map())
            offset += n_c
        self.n_z = offset

        z = ca.SX.sym("z", self.n_z)
        p = ca.SX.sym("p", self.n_p)
        scale_j = (r.weight * r.leg_length) ** 2  # (M g L)^2, makes J O(1e-2)
        # Every constraint and the criterion are linear in the instants' outputs O
        # (``instant`` functions: point-function outputs, the cost density and the
        # obstacle margins), given z; derivatives.py uses that to assemble exact
        # derivatives from per-instant blocks.
        self.instant = {phase: self._instant_function(phase) for phase in PHASES}
        outputs = {key: ca.SX.sym("O_" + key, self.instant[self.phase_model[key]].size1_out(0),
                                  self.lifted[key]["n"]) for key in self.phase_keys}
        j, j_ds, j_ss, g_expr = self._assemble(z, p, outputs)
        self.assemble = ca.Function("assemble", [z, p, *outputs.values()], [j / scale_j, g_expr],
                                    ["z", "p", *("O_" + key for key in self.phase_keys)], ["f", "g"])
        args = self.instant_arguments(z, p)
        evaluated = [self.instant[self.phase_model[key]].map(self.lifted[key]["n"])(args[key])
                     for key in self.phase_keys]
        j, j_ds, j_ss, g_expr = (ca.Function("parts", [z, p, *outputs.values()], [j, j_ds, j_ss, g_expr])
                                 (z, p, *evaluated))
        self.nlp = {"x": z, "p": p, "f": j / scale_j, "g": g_expr}
        self.cost_scale = scale_j
        self.criteria = ca.Function("criteria", [z, p], [j, j_ds, j_ss], ["z", "p"], ["J", "J_ds", "J_ss"])
        self.constraints = ca.Function("constraints", [z, p], [g_expr])
        self.lbz, self.ubz = self._variable_bounds()
        self.lift_function = self._build_lift_function()

    @cached_property
    def output_coefficients(self) -> tuple[ca.DM, ca.DM]:
        """(e, E): df/dO and dg/dO, the constant coefficients of the instants' outputs O
        (one column per output row and instant, phase by phase, instant by instant) in f
        and g, which are linear in O for a given z (derivatives.py builds on this)."""
        z, p = ca.SX.sym("z", self.n_z), ca.SX.sym("p", self.n_p)
        outputs = [ca.SX.sym("O", self.instant[self.phase_model[key]].size1_out(0), self.lifted[key]["n"])
                   for key in self.phase_keys]
        o_all = ca.vertcat(*[ca.vec(o) for o in outputs])
        f, g = self.assemble(z, p, *outputs)
        coefficients = ca.vertcat(ca.jacobian(f, o_all), ca.jacobian(g, o_all))
        if ca.depends_on(coefficients, ca.vertcat(z, p, o_all)):
            raise ValueError("the NLP's f and g must be linear in the instants' outputs")
        coefficients = ca.sparsify(ca.evalf(coefficients))
        return coefficients[0, :], coefficients[1:, :]

    @cached_property
    def row_identities(self) -> list:
        """What each constraint row is, comparable across the kinds of step of one robot
        and options (multipliers.carried_multipliers). A path-constraint row: its family
        and what it reads of the instants' outputs, (phase, tau, output row, coefficient)
        in E. A row of the direct part (lifting, dense joint bounds, junctions): its
        family, which run of that family it lies in, its place there, the run's length."""
        columns = []
        for key in self.phase_keys:
            n_out = self.instant[self.phase_model[key]].size1_out(0)
            columns += [(key, round(float(t), 12), r) for t in self.lifted[key]["tau"] for r in range(n_out)]
        e = sp.csr_matrix(self.output_coefficients[1].sparse())
        identities, runs, run_start = [], {}, None
        for row, family in enumerate(self.g_family.tolist()):
            part = slice(e.indptr[row], e.indptr[row + 1])
            reads = tuple((columns[c], round(float(v), 9)) for c, v in zip(e.indices[part], e.data[part]))
            if reads:
                identities.append((family, reads))
                run_start = None
                continue
            if run_start is None or identities[run_start][0] != family:
                runs[family] = runs.get(family, -1) + 1
                run_start = row
            identities.append((family, runs[family], row - run_start))
        lengths: dict = {}
        for identity in identities:
            if len(identity) == 3:
                lengths[identity[:2]] = lengths.get(identity[:2], 0) + 1
        return [identity + (lengths[identity[:2]],) if len(identity) == 3 else identity for identity in identities]

    def instant_arguments(self, z, p) -> dict:
        """Per phase, the instants' arguments a = (Y column, T, geometry), one column
        each; affine in z."""
        data, durations, l_rear, l_s = self.spline_data(z[: self.n_w], p)
        args = {}
        for key, duration in zip(self.phase_keys, durations):
            n = self.lifted[key]["n"]
            y = self._lifted(key, self._control_points(z, key))
            args[key] = ca.vertcat(y, ca.repmat(duration, 1, n),
                                   *[ca.repmat(g, 1, n) for g in self.geometry(key, l_rear, l_s)])
        return args

    def _instant_function(self, phase: str):
        """O = instant(a): a phase's point-function outputs at a = (y, T, geometry), stacked.

        y = (q, dq/dtau, d2q/dtau2) of the splined coordinates; the geometry is the rear
        foot's step length in double support, (l_s, l_rear) in single support, l_s alone
        in a cycle's (see :meth:`geometry`). Besides POINT_OUTPUTS the rows hold the cost
        density T (u^T W u (+ the closure penalty, eq. 17)), whose Gauss sum is the
        phase's criterion (eq. 59), and, with the paper's ``swing_clearance="obstacle"``,
        the swing heel's and toe's heights above the virtual obstacle (eq. 35) in single
        support.
        """
        r, o = self.robot, self.options
        f = getattr(self.phases, phase)
        dim = f.size1_in(0)
        single = phase == "single_support"
        # a cycle's take-off point is l_F - l_s: its single support has no l_rear argument
        # (the same compiled blocks, and the same iterates, as before walks existed)
        takeoff = single and not self.kind.periodic
        a = ca.SX.sym("a", 3 * dim + (3 if takeoff else 2))
        duration, l_s = a[3 * dim], a[3 * dim + 1]
        y = a[: 3 * dim]
        out = dict(zip(POINT_OUTPUTS, f(y[:dim], y[dim:2 * dim] / duration, y[2 * dim:] / duration**2, l_s)))
        u = out["u"]
        integrand = ca.dot(u, ca.mtimes(ca.DM(self.dyn.W), u))
        if phase == "double_support" and o.closure == "penalty":
            integrand += o.closure_weight * ca.sumsqr(self.closure_residual(out["feet"], l_s))
        out["cost"] = duration * integrand
        if single and o.swing_clearance == "obstacle":
            feet, l_f, l_rear = out["feet"], r.foot_geometry.sole_length, a[3 * dim + 2] if takeoff else l_s
            # swing heel A9 (lands at the end), swing toe B9 (leaves at the start)
            out["obstacle"] = ca.vertcat(*[
                feet[y_row] - obstacle_height(feet[x_row], l_s, l_f, r.obstacle_height, l_rear)
                for x_row, y_row in ((4, 5), (6, 7))]) / OBSTACLE_SCALE
        names = list(out)
        self.output_rows[phase] = _row_slices(names, [out[k].numel() for k in names])
        return ca.Function("instant_" + phase, [a], [ca.vertcat(*out.values())], ["a"], ["O"])

    def _assemble(self, z, p, outputs):
        """J, J_DS, J_SS and g from z and the instants' outputs O (linear in O)."""
        r = self.robot
        o = self.options
        data, durations, l_rear, l_s = self.spline_data(z[: self.n_w], p)
        g = _Constraints()
        evaluated, integrals = {}, {phase: 0 for phase in PHASES}
        for key in self.phase_keys:
            info, model = self.lifted[key], self.phase_model[key]
            c = self._control_points(z, key)
            g.add("spline_lifting", ca.mtimes(ca.DM(info["control_map"]), c) - data[key], 0.0, 0.0)
            out = {k: outputs[key][rows, :] for k, rows in self.output_rows[model].items()}
            evaluated[key] = out
            self._add_dense_joint_bounds(g, model, c)
            # Criterion (eqs. 58-59): Gauss-Legendre quadrature on each spline interval.
            integrals[model] += ca.mtimes(out["cost"][:, list(info["gauss"])], ca.DM(info["weights"]))
        j_ds, j_ss = integrals["double_support"], integrals["single_support"]
        j = (1.0 - r.xi) * j_ds + r.xi * j_ss
        # The path constraints are shared by every kind of step: each model's phases side
        # by side (a step has one single support; a stop step two double supports).
        ds, ss = ({name: ca.horzcat(*[evaluated[key][name] for key in self.phase_keys
                                      if self.phase_model[key] == phase])
                   for name in self.output_rows[phase]} for phase in PHASES)
        ds_sizes = [self.lifted[key]["n"] for key in self.phase_keys if self.phase_model[key] == "double_support"]
        self._add_path_constraints(g, ds, ss, ds_sizes)
        self._add_switch_constraints(g, evaluated, p)
        if self.kind.periodic:  # elsewhere l_s is given by the step's neighbours
            g.add("step_length", l_s, o.min_step_length, o.max_step_length)
        g_expr, self.lbg, self.ubg, self.g_family = g.stack()
        return j, j_ds, j_ss, g_expr

    def closure_residual(self, feet, l_s):
        """(phi_F, phi_R) of eq. (10) from the feet points: front heel, rear toe."""
        l_f = self.robot.foot_geometry.sole_length
        return ca.vertcat(feet[0:2, :], feet[6, :] - (l_f - l_s), feet[7, :])

    def _control_points(self, z, key: str):
        """C of a phase from z: one row per control point, one column per coordinate."""
        info = self.lifted[key]
        return ca.reshape(z[info["control"]], info["control_map"].shape[0], info["dim"])

    def _lifted(self, key: str, c):
        """Y of a phase: (q, dq/dtau, d2q/dtau2) at each instant, one column per instant."""
        info = self.lifted[key]
        n = info["n"]
        values = ca.mtimes(ca.DM(info["basis"]), c)  # rows: q(tau), q'(tau), q''(tau)
        return ca.vertcat(*[values[k * n:(k + 1) * n, :].T for k in range(3)])

    def _build_lift_function(self):
        w, p = ca.SX.sym("w", self.n_w), ca.SX.sym("p", self.n_p)
        data, *_ = self.spline_data(w, p)
        parts = [w]
        for key in self.phase_keys:
            parts.append(ca.vec(ca.mtimes(ca.DM(np.linalg.inv(self.lifted[key]["control_map"])), data[key])))
        return ca.Function("lift", [w, p], [ca.vertcat(*parts)], ["w", "p"], ["z"])

    def within_bounds(self, w) -> np.ndarray:
        """The core unknowns ``w`` (a guess, or the head of an earlier optimum z) clipped
        into their bounds."""
        return np.clip(np.asarray(w, dtype=float)[: self.n_w], self.lbz[: self.n_w], self.ubz[: self.n_w])

    def lift(self, w, p) -> np.ndarray:
        """The full unknown z from the core unknowns w and the parameter (speed or boundary)."""
        return np.array(self.lift_function(np.asarray(w, dtype=float).ravel(), p)).ravel()

    def swing_clearance(self, ss: dict, tau, spare: float = 0.0):
        """Margins, m, of the swing heel (row 0) and toe (row 1) above the height they must
        keep, from single-support outputs ``ss`` at normalised times ``tau``: the virtual
        obstacle (eq. 35) or the clearance profile (``clearance_profile``) raised by
        ``spare`` (the NLP's clearance_backoff, so that the heights between its check
        instants keep the profile)."""
        o = self.options
        if o.swing_clearance == "obstacle":
            return ss["obstacle"] * OBSTACLE_SCALE
        required = clearance_profile(tau, o.clearance_height + spare, o.clearance_window)
        return ss["feet"][[5, 7], :] - np.vstack([required, required])  # A9, B9 heights

    def normal_force(self, phase: dict):
        """Total normal ground force of a phase's outputs, per instant, N."""
        forces = phase["forces"]
        return forces[1, :] + forces[3, :] + forces[5, :] + forces[7, :]

    def _add_path_constraints(self, g, ds, ss, ds_sizes):
        """``ds_sizes``: the instants of each double support, side by side in ``ds``."""
        r, o = self.robot, self.options
        lim = r.limits
        f = r.friction
        weight = r.weight
        spare = o.contact_backoff / weight  # back-off of the force constraints, in weights
        u_max = np.array(lim.torque)[:, None]
        joint_lo, joint_hi = (np.array(b)[:, None] for b in lim.joint_bounds)
        inf = np.inf
        for phase in (ds, ss):
            g.add("torque", phase["u"] / u_max, -1.0, 1.0)  # eq. (30)
        if self.options.closure == "exact":
            # the rear leg in double support is placed by inverse kinematics: its joints
            # are bounded at the instants; splined legs on the dense grid (below)
            rear, n = slice(3, 6), ds["joints"].shape[1]
            g.add("joint_bounds", ds["joints"][rear, :], np.repeat(joint_lo[rear], n, 1),
                  np.repeat(joint_hi[rear], n, 1))

        # Double support (eqs. 27, 31): rows 0-1 front heel F_F, rows 6-7 rear toe F_R.
        # F_F(0) = 0 and F_R(T_DS) = 0 are equalities (below), so skip those ends of
        # every double support here (a stop step has two side by side): with the
        # back-off, the inequality at such an end would contradict the equality.
        # The checks just inside those ends (non-periodic steps, _instants) keep the
        # back-off in proportion to their distance from the end, where the force is 0.
        ends = np.cumsum(ds_sizes)
        starts = ends - np.asarray(ds_sizes)
        after_start = [k for k in range(ends[-1]) if k not in set(starts)]
        before_end = [k for k in range(ends[-1]) if k not in set(ends - 1)]
        near = (set(starts + 1), set(ends - 2)) if not self.kind.periodic else (set(), set())
        forces = ds["forces"] / weight
        for fx, fy, cols, inset in ((forces[0, after_start], forces[1, after_start], after_start, near[0]),
                                    (forces[6, before_end], forces[7, before_end], before_end, near[1])):
            lb = np.array([spare * SWITCH_CHECK if k in inset else spare for k in cols])
            g.add("unilaterality", fy, lb, inf)
            g.add("friction", ca.vertcat(f * fy - fx, f * fy + fx), np.vstack([lb, lb]), inf)
        feet = ds["feet"]
        g.add("foot_ground", feet[3, before_end], 0.0, inf)  # front toe B6 (flat at T_DS)
        g.add("foot_ground", feet[5, after_start], 0.0, inf)   # rear heel A9 (flat at 0)

        # Single support (eqs. 28, 32, 35). At both ends continuity makes one of the
        # stance forces vanish (MODEL.md), so eq. (28) is imposed inside the phase.
        forces = ss["forces"] / weight
        tangential, heel, toe = forces[0, :], forces[1, :], forces[3, :]
        g.add("unilaterality", ca.vertcat(heel[1:-1], toe[1:-1]), spare, inf)
        normal = heel + toe
        g.add("friction", ca.vertcat(f * normal - tangential, f * normal + tangential), spare, inf)
        # the swing toe leaves the ground at the start, the heel lands at the end
        margin = self.swing_clearance(ss, self.lifted["single_support"]["tau"], o.clearance_backoff) / OBSTACLE_SCALE
        g.add("swing_clearance", ca.horzcat(margin[0, :-1], margin[1, 1:]), 0.0, inf)
        if o.max_normal_force > 0.0:
            for phase in (ds, ss):
                g.add("normal_force", self.normal_force(phase) / weight, -inf, o.max_normal_force - spare)

    def _add_dense_joint_bounds(self, g, phase: str, c):
        """Joint bounds (eq. 34) of the splined legs on a dense grid, linear in C.

        Relative angles of splined coordinates are linear in the spline data, so they
        are checked on DENSE_JOINT_CHECKS instants per interval at almost no cost; the
        rear leg in double support (placed by inverse kinematics) is checked at the
        lifted instants only.
        """
        lim = self.robot.limits
        spline = self.spline_ds if phase == "double_support" else self.spline_ss
        coords = self.ds_coords if phase == "double_support" else SS_COORDS
        tau = np.linspace(0.0, 1.0, (spline.n_knots - 1) * DENSE_JOINT_CHECKS + 1)
        q = ca.mtimes(ca.DM(spline.local_basis(tau)), c)  # (n_tau, len(coords))
        column = {c: q[:, k] for k, c in enumerate(coords)}
        foot1 = column.get(5, 0.0)  # the stance foot is flat in single support
        legs = [(3, 4, foot1)]
        if 6 in column:  # leg 2 is splined (single support, or DS with penalty closure)
            legs.append((6, 7, column[8]))
        for thigh, shin, foot in legs:
            rel = ca.horzcat(column[thigh] - column[2] + np.pi, column[shin] - column[thigh],
                             foot - column[shin] - np.pi / 2)
            for k, bounds in enumerate((lim.hip, lim.knee, lim.ankle)):
                g.add("joint_bounds", rel[:, k], bounds[0], bounds[1])

    def _toe_off_continuity(self, ds, ss) -> list:
        """(m), eq. (53): end of DS = start of SS. The front foot stops rotating (ddq6 = 0);
        the other angles' accelerations agree; the hip's then agree by kinematics."""
        ddq_ds, ddq_ss = ds["ddq"], ss["ddq"]
        rows = [ddq_ds[5, -1]] + [ddq_ds[k, -1] - ddq_ss[k, 0] for k in SS_COORDS]
        if self.options.closure == "penalty":  # the hip is splined too: match it explicitly
            rows += [ddq_ds[k, -1] - ddq_ss[k, 0] for k in (0, 1)]
        return rows

    def _heel_strike_continuity(self, ss, ds) -> list:
        """(f) -> (i), eqs. (41), (53): end of SS = start of the next DS, legs swapped."""
        ddq_ds, ddq_ss = ds["ddq"], ss["ddq"]
        swapped_pairs = ((2, 2), (3, 6), (4, 7), (5, 8), (6, 3), (7, 4))
        rows = [ddq_ds[8, 0]] + [ddq_ds[a, 0] - ddq_ss[b, -1] for a, b in swapped_pairs]
        if self.options.closure == "penalty":
            rows += [ddq_ds[k, 0] - ddq_ss[k, -1] for k in (0, 1)]
        return rows

    def _add_switch_constraints(self, g, evaluated, p):
        """Acceleration continuity (eq. 53) and the vanishing switch forces at every
        junction; at a non-periodic step's ends, the given boundary accelerations."""
        weight = self.robot.weight
        keys = self.phase_keys
        accel, heel, toe = [], [], []
        # Torque continuity with the pseudo-inverse split: the arriving front heel
        # carries nothing at (i), the leaving rear toe nothing at (m).
        junctions = list(zip(keys[:-1], keys[1:])) + ([(keys[-1], keys[0])] if self.kind.periodic else [])
        for a, b in junctions:
            if self.phase_model[a] == "double_support":
                accel += self._toe_off_continuity(evaluated[a], evaluated[b])
                toe.append(evaluated[a]["forces"][6:8, -1])
            else:
                accel += self._heel_strike_continuity(evaluated[a], evaluated[b])
                heel.append(evaluated[b]["forces"][0:2, 0])
        if not self.kind.periodic:
            # Given ends: matching q, dq (spline data) and ddq here makes torques and forces
            # equal to the neighbour's, which met the switch conditions already.
            b = self.boundary(p)
            first, last = evaluated[keys[0]]["ddq"], evaluated[keys[-1]]["ddq"]
            accel += [first[c, 0] - b["ddq_entry"][c] for c in self.ds_coords]
            if self.phase_model[keys[-1]] == "single_support":
                ddq_f = b["ddq_exit"][list(SWAP)]
                accel += [last[c, -1] - ddq_f[c] for c in SS_COORDS]
            else:
                accel += [last[c, -1] - b["ddq_exit"][c] for c in self.ds_coords]
        g.add("acceleration_continuity", ca.vertcat(*accel) / ACCEL_SCALE, 0.0, 0.0)
        g.add("switch_forces", ca.vertcat(*heel, *toe) / weight, 0.0, 0.0)

    def _variable_bounds(self):
        o = self.options
        half_pi = np.pi / 2
        lo = np.full(self.n_z, -np.inf)
        hi = np.full(self.n_z, np.inf)
        durations = {"double_support": (o.min_double_support, 0.8), "single_support": (0.1, 3.0)}  # s
        for k, key in enumerate(self.phase_keys):
            lo[k], hi[k] = durations[self.phase_model[key]]
        if len(self.phase_keys) > 2:  # coming to rest takes longer than a weight transfer
            hi[2] = SETTLE_MAX_DURATION
        # x_B: postures in a broad anthropomorphic box, rates bounded
        xb_lo = np.array([half_pi - 0.6, -half_pi - 1.0, -half_pi - 1.6, 0.0,
                          half_pi - 0.6, -half_pi - 1.0, -half_pi - 1.6, -1.2] + [-4.0] * 6)
        xb_hi = np.array([half_pi + 0.6, -half_pi + 1.2, -half_pi + 0.8, 0.8,
                          half_pi + 0.6, -half_pi + 1.2, -half_pi + 0.8, 0.0] + [4.0] * 6)
        for name, index in (("x_b", slice(None)), ("x_m", list(X_M)), ("x_i", list(X_I))):
            if name in self.slices:
                lo[self.slices[name]], hi[self.slices[name]] = xb_lo[index], xb_hi[index]
        box = {2: (half_pi - 0.8, half_pi + 0.8), 5: (-1.2, 1.0), 8: (-1.2, 1.0)}
        leg = (-half_pi - 1.6, -half_pi + 1.6)
        box.update({0: (-1.0, 1.0), 1: (0.5, 1.0)})  # hip, when splined (penalty closure)
        for key in self.phase_keys:
            b = np.array([box.get(c, leg) for c in self.coords(key)])
            lo[self.slices[self.knot_slice(key)]] = np.tile(b[:, 0], self.spline(key).n_knots - 2)
            hi[self.slices[self.knot_slice(key)]] = np.tile(b[:, 1], self.spline(key).n_knots - 2)
        return lo, hi
