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
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from bipgait_ros.gait.phases import POINT_OUTPUTS, SS_COORDS, Phases, obstacle_height
from bipgait_ros.gait.splines import ClampedSpline, gauss_legendre_points
from bipgait_ros.gait.transitions import X_B_NAMES, transition_postures
from bipgait_ros.model.dynamics import BipedDynamics
from bipgait_ros.model.robot import RobotParams

DENSE_JOINT_CHECKS = 16
"""Instants per spline interval at which the splined legs' joint bounds are imposed."""

FORMULATION = 2
"""Version of the unknowns' layout z; stored solutions of another version do not fit."""

PHASES = ("double_support", "single_support")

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
    """The NLP for one robot and one set of options; solvable at any speed."""

    def __init__(self, robot: RobotParams, options: GaitOptions = GaitOptions(), dyn: BipedDynamics | None = None):
        if options.knots_ds < 3 or options.knots_ss < 3:
            raise ValueError("each phase needs at least 3 knots (one free interior knot)")
        self.robot = robot
        self.options = options
        self.dyn = dyn or BipedDynamics(robot)
        self.phases = Phases(self.dyn, options.force_split, options.closure)
        self.ds_coords = self.phases.ds_coords
        self.spline_ds = ClampedSpline(options.knots_ds)
        self.spline_ss = ClampedSpline(options.knots_ss)
        self.output_rows = {}
        n_ds_free = (options.knots_ds - 2) * len(self.ds_coords)
        n_ss_free = (options.knots_ss - 2) * len(SS_COORDS)
        self.n_w = 2 + len(X_B_NAMES) + n_ds_free + n_ss_free
        self.slices = {
            "t_ds": slice(0, 1),
            "t_ss": slice(1, 2),
            "x_b": slice(2, 2 + len(X_B_NAMES)),
            "ds_knots": slice(16, 16 + n_ds_free),
            "ss_knots": slice(16 + n_ds_free, self.n_w),
        }
        self._build()

    # -- spline data from the unknowns ----------------------------------------------
    def spline_data(self, w, speed):
        """(P_DS, P_SS, T_DS, T_SS, l_s): knot values and end slopes of both phases."""
        o = self.options
        t_ds, t_ss = w[0], w[1]
        l_s = speed * (t_ds + t_ss)  # eq. (52)
        x_b = w[self.slices["x_b"]]
        tp = transition_postures(self.dyn.kin, x_b, l_s)
        ds_inner = ca.reshape(w[self.slices["ds_knots"]], len(self.ds_coords), o.knots_ds - 2).T
        ss_inner = ca.reshape(w[self.slices["ss_knots"]], len(SS_COORDS), o.knots_ss - 2).T

        def data(inner, coords, q0, dq0, q1, dq1, duration):
            # rows: y_0, interior knots, y_end, then the end slopes dq/dtau = T dq/dt
            def pick(v):
                return ca.horzcat(*[v[c] for c in coords])

            return ca.vertcat(pick(q0), inner, pick(q1), duration * pick(dq0), duration * pick(dq1))

        p_ds = data(ds_inner, self.ds_coords, tp.q_i, tp.dq_i, tp.q_m, tp.dq_m, t_ds)
        p_ss = data(ss_inner, SS_COORDS, tp.q_m, tp.dq_m, tp.q_f, tp.dq_f, t_ss)
        return p_ds, p_ss, t_ds, t_ss, l_s

    def phase_at(self, phase: str, p, duration, l_s, tau):
        """The phase's instant outputs (POINT_OUTPUTS, the cost density and, in single
        support, the obstacle margins) at normalised times tau, from spline data p."""
        spline = self.spline_ds if phase == "double_support" else self.spline_ss
        n = len(np.atleast_1d(tau))
        y = ca.vertcat(*[ca.mtimes(ca.DM(spline.basis(tau, d)), p).T for d in (0, 1, 2)])
        out = self.instant[phase].map(n)(ca.vertcat(y, ca.repmat(duration, 1, n), ca.repmat(l_s, 1, n)))
        return {k: out[rows, :] for k, rows in self.output_rows[phase].items()}

    # -- the NLP --------------------------------------------------------------------
    def _instants(self, knots, checks_per_interval):
        """Instants of a phase, sorted: uniform checks and the Gauss nodes.

        Returns (tau, indices of the Gauss nodes in tau, Gauss weights). Every instant
        carries the path constraints; the Gauss nodes also carry the criterion.
        """
        o = self.options
        checks = np.linspace(0.0, 1.0, (knots - 1) * checks_per_interval + 1)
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
        # unknowns (spline data P(w) = K C as equality constraints), z = (w, C_DS, C_SS):
        # an instant's spline values Y = N(tau) C depend on four control points, so the
        # constraint Jacobian and the Lagrangian Hessian are sparse and the KKT matrix
        # banded (issue 6), with only the transition parameters coupling everything.
        w_sx, speed_sx = ca.SX.sym("w", self.n_w), ca.SX.sym("speed")
        self.spline_data_function = ca.Function(
            "spline_data", [w_sx, speed_sx], list(self.spline_data(w_sx, speed_sx)),
            ["w", "speed"], ["p_ds", "p_ss", "t_ds", "t_ss", "l_s"],
        )
        self.lifted = {}
        offset = self.n_w
        for phase, spline, dim, checks in (
                ("double_support", self.spline_ds, len(self.ds_coords), o.checks_per_interval_ds),
                ("single_support", self.spline_ss, len(SS_COORDS), o.checks_per_interval_ss)):
            tau, gauss, weights = self._instants(spline.n_knots, checks)
            basis = np.vstack([spline.local_basis(tau, d) for d in (0, 1, 2)])  # (3N, n+2)
            n_c = spline.n_params * dim
            self.lifted[phase] = dict(control=slice(offset, offset + n_c), dim=dim, n=len(tau), tau=tau,
                                      gauss=gauss, weights=weights, basis=basis,
                                      control_map=spline.control_map())
            offset += n_c
        self.n_z = offset

        z = ca.SX.sym("z", self.n_z)
        speed = ca.SX.sym("speed")
        scale_j = (r.weight * r.leg_length) ** 2  # (M g L)^2, makes J O(1e-2)
        # Every constraint and the criterion are linear in the instants' outputs O
        # (``instant`` functions: point-function outputs, the cost density and the
        # obstacle margins), given z; derivatives.py uses that to assemble exact
        # derivatives from per-instant blocks.
        self.instant = {phase: self._instant_function(phase) for phase in PHASES}
        outputs = {phase: ca.SX.sym("O_" + phase, self.instant[phase].size1_out(0), self.lifted[phase]["n"])
                   for phase in PHASES}
        j, j_ds, j_ss, g_expr = self._assemble(z, speed, outputs)
        self.assemble = ca.Function("assemble", [z, speed, *outputs.values()], [j / scale_j, g_expr],
                                    ["z", "speed", *("O_" + ph for ph in PHASES)], ["f", "g"])
        args = self.instant_arguments(z, speed)
        evaluated = [self.instant[ph].map(self.lifted[ph]["n"])(args[ph]) for ph in PHASES]
        j, j_ds, j_ss, g_expr = (ca.Function("parts", [z, speed, *outputs.values()], [j, j_ds, j_ss, g_expr])
                                 (z, speed, *evaluated))
        self.nlp = {"x": z, "p": speed, "f": j / scale_j, "g": g_expr}
        self.cost_scale = scale_j
        self.criteria = ca.Function("criteria", [z, speed], [j, j_ds, j_ss], ["z", "speed"], ["J", "J_ds", "J_ss"])
        self.constraints = ca.Function("constraints", [z, speed], [g_expr])
        self.lbz, self.ubz = self._variable_bounds()
        self.lift_function = self._build_lift_function()

    def instant_arguments(self, z, speed) -> dict:
        """Per phase, the instants' arguments a = (Y column, T, l_s), one column each; linear in z."""
        p_ds, p_ss, t_ds, t_ss, l_s = self.spline_data_function(z[: self.n_w], speed)
        args = {}
        for phase, duration in (("double_support", t_ds), ("single_support", t_ss)):
            n = self.lifted[phase]["n"]
            y = self._lifted(phase, self._control_points(z, phase))
            args[phase] = ca.vertcat(y, ca.repmat(duration, 1, n), ca.repmat(l_s, 1, n))
        return args

    def _instant_function(self, phase: str):
        """O = instant(a): a phase's point-function outputs at a = (y, T, l_s), stacked.

        y = (q, dq/dtau, d2q/dtau2) of the splined coordinates. Besides POINT_OUTPUTS the
        rows hold the cost density T (u^T W u (+ the closure penalty, eq. 17)), whose
        Gauss sum is the phase's criterion (eq. 59), and, with the paper's
        ``swing_clearance="obstacle"``, the swing heel's and toe's heights above the
        virtual obstacle (eq. 35) in single support.
        """
        r, o = self.robot, self.options
        f = getattr(self.phases, phase)
        dim = f.size1_in(0)
        a = ca.SX.sym("a", 3 * dim + 2)
        duration, l_s = a[3 * dim], a[3 * dim + 1]
        y = a[: 3 * dim]
        out = dict(zip(POINT_OUTPUTS, f(y[:dim], y[dim:2 * dim] / duration, y[2 * dim:] / duration**2, l_s)))
        u = out["u"]
        integrand = ca.dot(u, ca.mtimes(ca.DM(self.dyn.W), u))
        if phase == "double_support" and o.closure == "penalty":
            integrand += o.closure_weight * ca.sumsqr(self.closure_residual(out["feet"], l_s))
        out["cost"] = duration * integrand
        if phase == "single_support" and o.swing_clearance == "obstacle":
            feet, l_f = out["feet"], r.foot_geometry.sole_length
            # swing heel A9 (lands at the end), swing toe B9 (leaves at the start)
            out["obstacle"] = ca.vertcat(*[feet[y_row] - obstacle_height(feet[x_row], l_s, l_f, r.obstacle_height)
                                           for x_row, y_row in ((4, 5), (6, 7))]) / OBSTACLE_SCALE
        names = list(out)
        self.output_rows[phase] = _row_slices(names, [out[k].numel() for k in names])
        return ca.Function("instant_" + phase, [a], [ca.vertcat(*out.values())], ["a"], ["O"])

    def _assemble(self, z, speed, outputs):
        """J, J_DS, J_SS and g from z and the instants' outputs O (linear in O)."""
        r = self.robot
        o = self.options
        w = z[: self.n_w]
        p_ds, p_ss, t_ds, t_ss, l_s = self.spline_data_function(w, speed)
        g = _Constraints()
        evaluated, integrals = {}, {}
        for phase, p in (("double_support", p_ds), ("single_support", p_ss)):
            info = self.lifted[phase]
            c = self._control_points(z, phase)
            g.add("spline_lifting", ca.mtimes(ca.DM(info["control_map"]), c) - p, 0.0, 0.0)
            out = {k: outputs[phase][rows, :] for k, rows in self.output_rows[phase].items()}
            evaluated[phase] = out
            self._add_dense_joint_bounds(g, phase, c)
            # Criterion (eqs. 58-59): Gauss-Legendre quadrature on each spline interval.
            integrals[phase] = ca.mtimes(out["cost"][:, list(info["gauss"])], ca.DM(info["weights"]))
        j_ds, j_ss = integrals["double_support"], integrals["single_support"]
        j = (1.0 - r.xi) * j_ds + r.xi * j_ss
        ds, ss = evaluated["double_support"], evaluated["single_support"]
        self._add_path_constraints(g, ds, ss)
        self._add_switch_constraints(g, ds, ss)
        g.add("step_length", l_s, o.min_step_length, o.max_step_length)
        g_expr, self.lbg, self.ubg, self.g_family = g.stack()
        return j, j_ds, j_ss, g_expr

    def closure_residual(self, feet, l_s):
        """(phi_F, phi_R) of eq. (10) from the feet points: front heel, rear toe."""
        l_f = self.robot.foot_geometry.sole_length
        return ca.vertcat(feet[0:2, :], feet[6, :] - (l_f - l_s), feet[7, :])

    def _control_points(self, z, phase: str):
        """C of a phase from z: one row per control point, one column per coordinate."""
        info = self.lifted[phase]
        return ca.reshape(z[info["control"]], info["control_map"].shape[0], info["dim"])

    def _lifted(self, phase: str, c):
        """Y of a phase: (q, dq/dtau, d2q/dtau2) at each instant, one column per instant."""
        info = self.lifted[phase]
        n = info["n"]
        values = ca.mtimes(ca.DM(info["basis"]), c)  # rows: q(tau), q'(tau), q''(tau)
        return ca.vertcat(*[values[k * n:(k + 1) * n, :].T for k in range(3)])

    def _build_lift_function(self):
        w, speed = ca.SX.sym("w", self.n_w), ca.SX.sym("speed")
        p_ds, p_ss, *_ = self.spline_data_function(w, speed)
        parts = [w]
        for phase, p in (("double_support", p_ds), ("single_support", p_ss)):
            parts.append(ca.vec(ca.mtimes(ca.DM(np.linalg.inv(self.lifted[phase]["control_map"])), p)))
        return ca.Function("lift", [w, speed], [ca.vertcat(*parts)], ["w", "speed"], ["z"])

    def lift(self, w, speed: float) -> np.ndarray:
        """The full unknown z from the core unknowns w (spline values at the instants)."""
        return np.array(self.lift_function(np.asarray(w, dtype=float).ravel(), speed)).ravel()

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

    def _add_path_constraints(self, g, ds, ss):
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
        # F_F(0) = 0 and F_R(T_DS) = 0 are equalities (below), so skip those ends here.
        forces = ds["forces"] / weight
        front, rear = forces[0:2, 1:], forces[6:8, :-1]
        for fx, fy in ((front[0, :], front[1, :]), (rear[0, :], rear[1, :])):
            g.add("unilaterality", fy, spare, inf)
            g.add("friction", ca.vertcat(f * fy - fx, f * fy + fx), spare, inf)
        feet = ds["feet"]
        g.add("foot_ground", feet[3, :-1], 0.0, inf)  # front toe B6 (flat at T_DS)
        g.add("foot_ground", feet[5, 1:], 0.0, inf)   # rear heel A9 (flat at 0)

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

    def _add_switch_constraints(self, g, ds, ss):
        weight = self.robot.weight
        ddq_ds, ddq_ss = ds["ddq"], ss["ddq"]
        # (m): end of DS = start of SS. The front foot stops rotating (ddq6 = 0); the
        # other angles' accelerations agree; the hip's then agree by kinematics.
        at_m = [ddq_ds[5, -1]] + [ddq_ds[k, -1] - ddq_ss[k, 0] for k in SS_COORDS]
        # (i)/(f): start of DS = end of SS with the legs swapped (eqs. 41, 53).
        swapped_pairs = ((2, 2), (3, 6), (4, 7), (5, 8), (6, 3), (7, 4))
        at_i = [ddq_ds[8, 0]] + [ddq_ds[a, 0] - ddq_ss[b, -1] for a, b in swapped_pairs]
        if self.options.closure == "penalty":
            # the hip is splined too, so its accelerations must be matched explicitly
            at_m += [ddq_ds[k, -1] - ddq_ss[k, 0] for k in (0, 1)]
            at_i += [ddq_ds[k, 0] - ddq_ss[k, -1] for k in (0, 1)]
        g.add("acceleration_continuity", ca.vertcat(*at_m, *at_i) / ACCEL_SCALE, 0.0, 0.0)
        # Torque continuity with the pseudo-inverse split: the arriving front heel
        # carries nothing at (i), the leaving rear toe nothing at (m).
        g.add("switch_forces", ca.vertcat(ds["forces"][0:2, 0], ds["forces"][6:8, -1]) / weight, 0.0, 0.0)

    def _variable_bounds(self):
        o = self.options
        half_pi = np.pi / 2
        lo = np.full(self.n_z, -np.inf)
        hi = np.full(self.n_z, np.inf)
        lo[0], hi[0] = o.min_double_support, 0.8  # T_DS, s
        lo[1], hi[1] = 0.1, 3.0      # T_SS, s
        # x_B: postures in a broad anthropomorphic box, rates bounded
        xb_lo = [half_pi - 0.6, -half_pi - 1.0, -half_pi - 1.6, 0.0,
                 half_pi - 0.6, -half_pi - 1.0, -half_pi - 1.6, -1.2] + [-4.0] * 6
        xb_hi = [half_pi + 0.6, -half_pi + 1.2, -half_pi + 0.8, 0.8,
                 half_pi + 0.6, -half_pi + 1.2, -half_pi + 0.8, 0.0] + [4.0] * 6
        lo[self.slices["x_b"]], hi[self.slices["x_b"]] = xb_lo, xb_hi
        box = {2: (half_pi - 0.8, half_pi + 0.8), 5: (-1.2, 1.0), 8: (-1.2, 1.0)}
        leg = (-half_pi - 1.6, -half_pi + 1.6)
        box.update({0: (-1.0, 1.0), 1: (0.5, 1.0)})  # hip, when splined (penalty closure)
        for key, coords, knots in (("ds_knots", self.ds_coords, o.knots_ds), ("ss_knots", SS_COORDS, o.knots_ss)):
            b = np.array([box.get(c, leg) for c in coords])
            lo[self.slices[key]] = np.tile(b[:, 0], knots - 2)
            hi[self.slices[key]] = np.tile(b[:, 1], knots - 2)
        return lo, hi
