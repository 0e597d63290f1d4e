"""Fine-grid verification and figures of a solved step (what the paper's section 6 reports).

The optimiser enforces path constraints at a few instants per spline interval; here
every constraint is re-evaluated on a uniform grid of at least 1 kHz, together with the
closure drift (eq. 10), the jumps of state, torques and contact wrenches across both
phase switches ((m), and (f) -> (i) with the legs swapped, which is also the period's
end), and the accuracy of the criterion's quadrature. A solution whose worst violation
of any family exceeds its tolerance is reported as failed, never as optimal. Families
the NLP imposes with a back-off (GaitOptions.contact_backoff: unilaterality, friction,
normal force; clearance_backoff: the swing clearance profile) are judged at zero
tolerance: any violation at all on the grid fails the solution.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bipgait_ros.gait.cycle import DOUBLE_SUPPORT, SINGLE_SUPPORT, GaitCycle
from bipgait_ros.gait.nlp import BACKED_OFF, GaitNLP
from bipgait_ros.gait.solve import GaitSolution
from bipgait_ros.gait.splines import gauss_legendre_points
from bipgait_ros.gait.transitions import SWAP
from bipgait_ros.model.dynamics import joint_power_terms

TOLERANCES = {
    # family: (tolerance, unit)
    "unilaterality": (2.0, "N"),
    "friction": (2.0, "N"),
    "torque": (0.5, "N m"),
    "joint_bounds": (2e-3, "rad"),
    "swing_clearance": (5e-4, "m"),
    "normal_force": (2.0, "N"),
    "foot_ground": (5e-4, "m"),
    "step_length": (1e-6, "m"),
    "closure_drift": (1e-7, "m"),
    "state_jump": (1e-6, "rad, m, rad/s, m/s"),
    "acceleration_jump": (1e-3, "rad/s^2, m/s^2"),
    "torque_jump": (0.5, "N m"),
    "force_jump": (2.0, "N, N m"),
    "quadrature": (1e-3, "relative change of J on doubling the Gauss points"),
}

BACKED_OFF_TOLERANCE = (0.0, "N (zero: the NLP imposes these with GaitOptions.contact_backoff to spare)")
BACKED_OFF_CLEARANCE_TOLERANCE = (0.0, "m (zero: the NLP imposes the profile with GaitOptions.clearance_backoff to spare)")

PENALTY_CLOSURE_TOLERANCE = (1e-3, "m (the penalty of eqs. 17-18 cannot close the loop exactly)")

SWITCH_RESOLUTION = 1e-6
"""Share of a phase within which a sample counts as the phase switch itself: the switch
times are the solver's T_DS, T_SS, known to ~1e-8 s (a T_DS on its bound of 0.08 s put
the first single-support sample at tau = 2e-8, where the toe force is 0 to solver
precision, -5e-9 N)."""

U_SWAP = (3, 4, 5, 0, 1, 2)
"""Permutation of u = (u4..u9) exchanging the legs."""


@dataclass
class Verification:
    """Worst violation per family on the fine grid, and whether all are within tolerance."""

    max_violation: dict
    passed: bool
    failures: list
    worst_fraction: float   # max over families of violation / tolerance (< 1 when passed)
    worst_family: str


def _np(x) -> np.ndarray:
    return np.array(x, dtype=float)


def _phase_samples(nlp: GaitNLP, phase: str, p, duration: float, l_s: float, tau):
    out = nlp.phase_at(phase, p, duration, l_s, tau)
    return {k: _np(v) for k, v in out.items()}


def foot_wrenches(forces: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """Per foot (net x force, net y force, moment about the heel point), columns."""
    cols = []
    for foot in (0, 1):
        f = forces[4 * foot: 4 * foot + 4]
        heel, toe = feet[4 * foot: 4 * foot + 2], feet[4 * foot + 2: 4 * foot + 4]
        arm = toe - heel
        moment = arm[0] * f[3] - arm[1] * f[2]
        cols += [f[0] + f[2], f[1] + f[3], moment]
    return np.array(cols)


def sample_and_verify(nlp: GaitNLP, solution: GaitSolution, rate_hz: float = 1000.0) -> GaitCycle:
    """The step on a uniform grid (both ends included) with figures and verification."""
    r = nlp.robot
    speed = solution.speed
    p_ds, p_ss, t_ds, t_ss, l_s = (_np(v) for v in nlp.spline_data_function(solution.z[: nlp.n_w], speed))
    t_ds, t_ss, l_s = t_ds.item(), t_ss.item(), l_s.item()
    step_time = t_ds + t_ss
    n = max(int(round(step_time * rate_hz)) + 1, 3)
    t = np.linspace(0.0, step_time, n)
    in_ds = t < t_ds
    ds = _phase_samples(nlp, "double_support", p_ds, t_ds, l_s, t[in_ds] / t_ds)
    ss = _phase_samples(nlp, "single_support", p_ss, t_ss, l_s, (t[~in_ds] - t_ds) / t_ss)
    cols = {k: np.concatenate([ds[k], ss[k]], axis=1).T for k in ("q", "dq", "ddq", "u", "forces", "joints", "feet")}
    phase = np.where(in_ds, DOUBLE_SUPPORT, SINGLE_SUPPORT)

    violations = _path_violations(nlp, ds, ss, l_s, t[in_ds] / t_ds, (t[~in_ds] - t_ds) / t_ss)
    violations["step_length"] = max(nlp.options.min_step_length - l_s, l_s - nlp.options.max_step_length, 0.0)
    violations.update(_switch_jumps(nlp, p_ds, p_ss, t_ds, t_ss, l_s))
    j, j_ds, j_ss = (float(v) for v in nlp.criteria(solution.z, speed))
    violations["quadrature"] = abs(_refined_criterion(nlp, p_ds, p_ss, t_ds, t_ss, l_s) - j) / max(abs(j), 1e-12)

    tolerances = dict(TOLERANCES)
    if nlp.options.closure == "penalty":
        tolerances["closure_drift"] = PENALTY_CLOSURE_TOLERANCE
    if nlp.options.contact_backoff > 0.0:
        tolerances.update(dict.fromkeys(BACKED_OFF, BACKED_OFF_TOLERANCE))
    if nlp.options.swing_clearance == "profile" and nlp.options.clearance_backoff > 0.0:
        tolerances["swing_clearance"] = BACKED_OFF_CLEARANCE_TOLERANCE
    failures = [f"{k}: {v:.3g} > {tolerances[k][0]:.3g} {tolerances[k][1]}"
                for k, v in violations.items() if v > tolerances[k][0]]
    # a family judged at zero tolerance counts as a whole tolerance once violated at all
    fractions = {k: v / tolerances[k][0] if tolerances[k][0] > 0 else float(v > 0) for k, v in violations.items()}
    worst = max(fractions, key=fractions.get)
    verification = Verification(violations, passed=not failures, failures=failures,
                                worst_fraction=float(fractions[worst]), worst_family=worst)

    power = joint_power_terms(cols["dq"], cols["u"])
    energy = float(np.trapezoid(power.sum(axis=1), t))
    vertical = cols["forces"][:, [1, 3, 5, 7]].sum(axis=1)
    figures = {
        "speed": speed,
        "step_length": l_s,
        "step_time": step_time,
        "t_ds": t_ds,
        "t_ss": t_ss,
        "ds_share": t_ds / step_time,
        "J": j,
        "J_ds": j_ds,
        "J_ss": j_ss,
        "J_normalized": j / ((r.weight * r.leg_length) ** 2 * step_time),
        "energy_per_step": energy,
        "mean_power": energy / step_time,
        "energy_per_meter": energy / l_s,
        "peak_torque": dict(zip(("u4", "u5", "u6", "u7", "u8", "u9"), np.abs(cols["u"]).max(axis=0).tolist())),
        "peak_normal_force_ratio": float(vertical.max() / r.weight),
    }
    return GaitCycle(
        robot=r, speed=speed, step_length=l_s, t_ds=t_ds, t_ss=t_ss, t=t, phase=phase,
        q=cols["q"], dq=cols["dq"], ddq=cols["ddq"], u=cols["u"], forces=cols["forces"],
        figures=figures, verification=verification.__dict__,
    )


def _excess(values, lo=-np.inf, hi=np.inf) -> float:
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return 0.0
    lo_arr = np.broadcast_to(np.asarray(lo, dtype=float), values.shape)
    hi_arr = np.broadcast_to(np.asarray(hi, dtype=float), values.shape)
    return float(max(np.max(lo_arr - values), np.max(values - hi_arr), 0.0))


def _path_violations(nlp: GaitNLP, ds: dict, ss: dict, l_s: float, tau_ds, tau_ss) -> dict:
    """Worst violation per path-constraint family on the samples (phases' normalised times
    tau_ds, tau_ss). As in the NLP, a contact point's unilaterality and friction are not
    judged at the switch where its force vanishes by an equality (the arriving front heel
    at the start of DS, the leaving rear toe at its end, the stance toe at the start of SS
    and the stance heel at its end): there the force is zero to the solver's tolerance,
    of either sign, and the switch checks (force_jump) judge it. A sample within
    SWITCH_RESOLUTION of a switch is that switch."""
    r = nlp.robot
    lim = r.limits
    f = r.friction
    u_max = np.array(lim.torque)[:, None]
    joint_lo, joint_hi = (np.array(b)[:, None] for b in lim.joint_bounds)
    out = {k: 0.0 for k in ("unilaterality", "friction", "torque", "joint_bounds", "swing_clearance",
                            "foot_ground", "normal_force")}
    for phase in (ds, ss):
        out["torque"] = max(out["torque"], _excess(phase["u"], -u_max, u_max))
        out["joint_bounds"] = max(out["joint_bounds"], _excess(phase["joints"], joint_lo, joint_hi))
    after, before = tau_ds > SWITCH_RESOLUTION, tau_ds < 1.0 - SWITCH_RESOLUTION
    forces = ds["forces"]
    for fx, fy in ((forces[0][after], forces[1][after]),     # front heel
                   (forces[6][before], forces[7][before])):  # rear toe
        out["unilaterality"] = max(out["unilaterality"], _excess(fy, 0.0))
        out["friction"] = max(out["friction"], _excess(f * fy - np.abs(fx), 0.0))
    out["foot_ground"] = _excess(ds["feet"][[3, 5]], 0.0)
    tangential, normal = ss["forces"][0], ss["forces"][1] + ss["forces"][3]
    after, before = tau_ss > SWITCH_RESOLUTION, tau_ss < 1.0 - SWITCH_RESOLUTION
    out["unilaterality"] = max(out["unilaterality"], _excess(ss["forces"][1][before], 0.0),
                               _excess(ss["forces"][3][after], 0.0))
    out["friction"] = max(out["friction"], _excess(f * normal - np.abs(tangential), 0.0))
    # swing heel and toe, m; as in the NLP not where they touch the ground by the
    # transitions (the toe leaves at the start, the heel lands at the end)
    margins = nlp.swing_clearance(ss, tau_ss)
    out["swing_clearance"] = max(_excess(margins[0][before], 0.0), _excess(margins[1][after], 0.0))
    if nlp.options.max_normal_force > 0.0:
        bound = nlp.options.max_normal_force * r.weight
        out["normal_force"] = max(_excess(nlp.normal_force(phase), hi=bound) for phase in (ds, ss))
    l_f = r.foot_geometry.sole_length
    # Closure (eq. 10) and the stance foot: contact points stay on their ground points.
    rear_toe = np.array([l_f - l_s, 0.0])[:, None]
    drift = [np.abs(ds["feet"][0:2]).max(), np.abs(ds["feet"][6:8] - rear_toe).max(),
             np.abs(ss["feet"][0:2]).max(), np.abs(ss["feet"][2:4] - np.array([[l_f], [0.0]])).max()]
    out["closure_drift"] = float(max(drift))
    return out


def _switch_jumps(nlp: GaitNLP, p_ds, p_ss, t_ds, t_ss, l_s) -> dict:
    ends = np.array([0.0, 1.0])
    ds = _phase_samples(nlp, "double_support", p_ds, t_ds, l_s, ends)
    ss = _phase_samples(nlp, "single_support", p_ss, t_ss, l_s, ends)
    shift = np.zeros(9)
    shift[0] = l_s
    # (m): DS end vs SS start; (i): DS start vs SS end with legs swapped, shifted back.
    pairs_state = [
        (ds["q"][:, 1], ss["q"][:, 0]), (ds["dq"][:, 1], ss["dq"][:, 0]),
        (ds["q"][:, 0], ss["q"][list(SWAP), 1] - shift), (ds["dq"][:, 0], ss["dq"][list(SWAP), 1]),
    ]
    pairs_accel = [(ds["ddq"][:, 1], ss["ddq"][:, 0]), (ds["ddq"][:, 0], ss["ddq"][list(SWAP), 1])]
    pairs_torque = [(ds["u"][:, 1], ss["u"][:, 0]), (ds["u"][:, 0], ss["u"][list(U_SWAP), 1])]
    w_ds = foot_wrenches(ds["forces"], ds["feet"])
    w_ss = foot_wrenches(ss["forces"], ss["feet"])
    swap_feet = [3, 4, 5, 0, 1, 2]
    pairs_force = [(w_ds[:, 1], w_ss[:, 0]), (w_ds[:, 0], w_ss[swap_feet, 1])]

    def worst(pairs):
        return float(max(np.abs(a - b).max() for a, b in pairs))

    return {
        "state_jump": worst(pairs_state),
        "acceleration_jump": worst(pairs_accel),
        "torque_jump": worst(pairs_torque),
        "force_jump": worst(pairs_force),
    }


def _refined_criterion(nlp: GaitNLP, p_ds, p_ss, t_ds, t_ss, l_s) -> float:
    """J with twice the Gauss points per interval (the quadrature-accuracy check)."""
    o = nlp.options
    parts = []
    for phase, p, duration, knots in (("double_support", p_ds, t_ds, o.knots_ds),
                                      ("single_support", p_ss, t_ss, o.knots_ss)):
        nodes, weights = gauss_legendre_points(knots - 1, 2 * o.quadrature_per_interval)
        # the NLP's own cost density (eqs. 59, 17-18), only the quadrature differs
        cost = _phase_samples(nlp, phase, p, duration, l_s, nodes)["cost"]
        parts.append(float(cost.ravel() @ weights))
    xi = nlp.robot.xi
    return (1.0 - xi) * parts[0] + xi * parts[1]
