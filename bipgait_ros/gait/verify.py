"""Fine-grid verification and figures of a solved step (what the paper's section 6 reports).

The optimiser enforces path constraints at a few instants per spline interval; here
every constraint is re-evaluated on a uniform grid of at least 1 kHz, together with the
closure drift (eq. 10), the jumps of state, torques and contact wrenches across both
phase switches ((m), and (f) -> (i) with the legs swapped, which is also the period's
end), and the accuracy of the criterion's quadrature. A solution whose worst violation
of any family exceeds its tolerance is reported as failed, never as optimal. Families
the NLP imposes with a back-off (GaitOptions.contact_backoff: unilaterality, friction,
normal force; clearance_backoff: the swing clearance profile) are judged at zero
tolerance (to rounding: 1e-9 N, 1e-12 m): any violation on the grid fails the solution.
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

# Zero to rounding: a margin that is exactly zero where a foot touches the ground inside
# the clearance windows evaluates to -1e-16 m (seen at 0.2 m/s), which is no violation.
BACKED_OFF_TOLERANCE = (1e-9, "N (zero to rounding: the NLP imposes these with GaitOptions.contact_backoff to spare)")
BACKED_OFF_CLEARANCE_TOLERANCE = (1e-12, "m (zero to rounding: the NLP imposes the profile with GaitOptions.clearance_backoff to spare)")

PENALTY_CLOSURE_TOLERANCE = (1e-3, "m (the penalty of eqs. 17-18 cannot close the loop exactly)")

SWITCH_RESOLUTION = 1e-6
"""Share of a phase within which a sample counts as the phase switch itself: the switch
times are the solver's T_DS, T_SS, known to ~1e-8 s (a T_DS on its bound of 0.08 s put
the first single-support sample at tau = 2e-8, where the toe force is 0 to solver
precision, -5e-9 N)."""

U_SWAP = (3, 4, 5, 0, 1, 2)
"""Permutation of u = (u4..u9) exchanging the legs."""

FORCE_SWAP = (4, 5, 6, 7, 0, 1, 2, 3)
"""Permutation of the 8 force columns (and of the feet points A6, B6, A9, B9) exchanging the legs."""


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


def _phase_samples(nlp: GaitNLP, key: str, p, duration: float, geometry, tau):
    out = nlp.phase_at(key, p, duration, geometry, tau)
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


SAMPLED = ("q", "dq", "ddq", "u", "forces", "joints", "feet")


def _in_step_frame(values: dict, l_s: float) -> dict:
    """A phase sampled in the next step's frame (the double support after a heel strike
    inside a stop step) seen from the step's own frame: legs swapped, x shifted by l_s."""
    out = dict(values)
    for k in ("q", "dq", "ddq"):
        out[k] = values[k][list(SWAP)].copy()
    out["q"][0] += l_s
    out["u"], out["joints"] = values["u"][list(U_SWAP)], values["joints"][list(U_SWAP)]
    out["forces"] = values["forces"][list(FORCE_SWAP)]
    out["feet"] = values["feet"][list(FORCE_SWAP)].copy()
    out["feet"][0::2] += l_s
    return out


def sample_step(nlp: GaitNLP, z, p, rate_hz: float = 1000.0):
    """Any kind of step on a uniform grid (both ends included), verified.

    Returns (samples, figures, verification): samples has ``t``, ``phase`` and the
    (N, k) arrays of SAMPLED; figures the gait.json figures; verification the worst
    violation per family (a :class:`Verification` as a dict). For a non-periodic step
    the junction jumps are those against its given boundary states; torque and force
    continuity with its neighbours is checked on the walk (``walk.py``).
    """
    r = nlp.robot
    data, durations, l_rear, l_s = nlp.evaluate_spline_data(np.asarray(z)[: nlp.n_w], p)
    step_time = float(sum(durations))
    n = max(int(round(step_time * rate_hz)) + 1, 3)
    t = np.linspace(0.0, step_time, n)
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    per_phase, taus, phase_column = {}, {}, np.empty(n, dtype=int)
    for k, key in enumerate(nlp.phase_keys):
        last = k == len(nlp.phase_keys) - 1
        mask = (t >= starts[k]) & ((t <= starts[k + 1]) if last else (t < starts[k + 1]))
        tau = np.clip((t[mask] - starts[k]) / durations[k], 0.0, 1.0)
        per_phase[key] = _phase_samples(nlp, key, data[key], durations[k], nlp.geometry(key, l_rear, l_s), tau)
        taus[key] = tau
        phase_column[mask] = DOUBLE_SUPPORT if nlp.phase_model[key] == "double_support" else SINGLE_SUPPORT
    framed = {key: per_phase[key] if k == 0 or nlp.phase_model[nlp.phase_keys[k - 1]] == "double_support"
              else _in_step_frame(per_phase[key], l_s) for k, key in enumerate(nlp.phase_keys)}
    samples = {k: np.concatenate([framed[key][k] for key in nlp.phase_keys], axis=1).T for k in SAMPLED}
    samples["t"], samples["phase"] = t, phase_column

    l_f = r.foot_geometry.sole_length
    by_model = {m: [key for key in nlp.phase_keys if nlp.phase_model[key] == m] for m in ("double_support", "single_support")}
    ds, ss = ({k: np.concatenate([per_phase[key][k] for key in keys], axis=1) for k in per_phase[keys[0]]}
              for keys in by_model.values())
    rear_toe_x = np.concatenate([np.full(per_phase[key]["q"].shape[1], l_f - nlp.geometry(key, l_rear, l_s)[0])
                                 for key in by_model["double_support"]])
    tau_ds, tau_ss = (np.concatenate([taus[key] for key in keys]) for keys in by_model.values())
    violations = _path_violations(nlp, ds, ss, rear_toe_x, tau_ds, tau_ss)
    if nlp.kind.periodic:
        violations["step_length"] = max(nlp.options.min_step_length - l_s, l_s - nlp.options.max_step_length, 0.0)
    violations.update(_switch_jumps(nlp, data, durations, l_rear, l_s, p))
    j, j_ds, j_ss = (float(v) for v in nlp.criteria(z, p))
    violations["quadrature"] = abs(_refined_criterion(nlp, data, durations, l_rear, l_s) - j) / max(abs(j), 1e-12)

    tolerances = dict(TOLERANCES)
    if nlp.options.closure == "penalty":
        tolerances["closure_drift"] = PENALTY_CLOSURE_TOLERANCE
    if nlp.options.contact_backoff > 0.0:
        tolerances.update(dict.fromkeys(BACKED_OFF, BACKED_OFF_TOLERANCE))
    if nlp.options.swing_clearance == "profile" and nlp.options.clearance_backoff > 0.0:
        tolerances["swing_clearance"] = BACKED_OFF_CLEARANCE_TOLERANCE
    failures = [f"{k}: {v:.3g} > {tolerances[k][0]:.3g} {tolerances[k][1]}"
                for k, v in violations.items() if v > tolerances[k][0]]
    fractions = {k: v / tolerances[k][0] for k, v in violations.items()}
    worst = max(fractions, key=fractions.get)
    verification = Verification(violations, passed=not failures, failures=failures,
                                worst_fraction=float(fractions[worst]), worst_family=worst)

    power = joint_power_terms(samples["dq"], samples["u"])
    energy = float(np.trapezoid(power.sum(axis=1), t))
    vertical = samples["forces"][:, [1, 3, 5, 7]].sum(axis=1)
    figures = {
        "speed": l_s / step_time,
        "step_length": l_s,
        "step_time": step_time,
        "t_ds": float(sum(d for d, key in zip(durations, nlp.phase_keys) if key in by_model["double_support"])),
        "t_ss": float(sum(d for d, key in zip(durations, nlp.phase_keys) if key in by_model["single_support"])),
        "J": j,
        "J_ds": j_ds,
        "J_ss": j_ss,
        "J_normalized": j / ((r.weight * r.leg_length) ** 2 * step_time),
        "energy_per_step": energy,
        "mean_power": energy / step_time,
        "energy_per_meter": energy / l_s if l_s > 0 else None,
        "peak_torque": dict(zip(("u4", "u5", "u6", "u7", "u8", "u9"), np.abs(samples["u"]).max(axis=0).tolist())),
        "peak_normal_force_ratio": float(vertical.max() / r.weight),
    }
    figures["ds_share"] = figures["t_ds"] / step_time
    if len(durations) > 2:
        figures["phase_durations"] = [float(d) for d in durations]
    return samples, figures, verification.__dict__


def sample_and_verify(nlp: GaitNLP, solution: GaitSolution, rate_hz: float = 1000.0) -> GaitCycle:
    """A cycle step on a uniform grid (both ends included) with figures and verification."""
    samples, figures, verification = sample_step(nlp, solution.z, solution.speed, rate_hz)
    figures["speed"] = solution.speed  # eq. (52) holds exactly; keep the requested number
    ordered = {k: figures[k] for k in ("speed", "step_length", "step_time", "t_ds", "t_ss", "ds_share")}
    figures = {**ordered, **figures}
    return GaitCycle(
        robot=nlp.robot, speed=solution.speed, step_length=figures["step_length"], t_ds=figures["t_ds"],
        t_ss=figures["t_ss"], t=samples["t"], phase=samples["phase"], q=samples["q"], dq=samples["dq"],
        ddq=samples["ddq"], u=samples["u"], forces=samples["forces"], figures=figures, verification=verification,
    )


def _excess(values, lo=-np.inf, hi=np.inf) -> float:
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return 0.0
    lo_arr = np.broadcast_to(np.asarray(lo, dtype=float), values.shape)
    hi_arr = np.broadcast_to(np.asarray(hi, dtype=float), values.shape)
    return float(max(np.max(lo_arr - values), np.max(values - hi_arr), 0.0))


def _path_violations(nlp: GaitNLP, ds: dict, ss: dict, rear_toe_x: np.ndarray, tau_ds, tau_ss) -> dict:
    """Worst violation per path-constraint family on the samples (the phases' normalised
    times tau_ds, tau_ss, side by side as ds and ss; rear_toe_x: the rear toe's ground
    point at each double-support sample). As in the NLP, a contact point's unilaterality
    and friction are not judged at the switch where its force vanishes by an equality
    (the arriving front heel at the start of DS, the leaving rear toe at its end, the
    stance toe at the start of SS and the stance heel at its end): there the force is
    zero to the solver's tolerance, of either sign, and the switch checks (force_jump)
    judge it. A sample within SWITCH_RESOLUTION of a switch is that switch."""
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
    rear_toe = np.vstack([rear_toe_x, np.zeros_like(rear_toe_x)])
    drift = [np.abs(ds["feet"][0:2]).max(), np.abs(ds["feet"][6:8] - rear_toe).max(),
             np.abs(ss["feet"][0:2]).max(), np.abs(ss["feet"][2:4] - np.array([[l_f], [0.0]])).max()]
    out["closure_drift"] = float(max(drift))
    return out


def _switch_jumps(nlp: GaitNLP, data, durations, l_rear, l_s, p) -> dict:
    """Worst jumps of state, acceleration, torque and foot wrench across the step's
    junctions: (m), a heel strike inside the step, the period's end (legs swapped) of a
    cycle; state and acceleration against a non-periodic step's given ends."""
    ends = np.array([0.0, 1.0])
    keys = nlp.phase_keys
    at = {key: _phase_samples(nlp, key, data[key], d, nlp.geometry(key, l_rear, l_s), ends)
          for key, d in zip(keys, durations)}
    shift = np.zeros(9)
    shift[0] = l_s
    swap_feet = [3, 4, 5, 0, 1, 2]
    state, accel, torque, force = [], [], [], []
    junctions = list(zip(keys[:-1], keys[1:])) + ([(keys[-1], keys[0])] if nlp.kind.periodic else [])
    for a, b in junctions:
        before, after = at[a], at[b]
        wa, wb = foot_wrenches(before["forces"], before["feet"]), foot_wrenches(after["forces"], after["feet"])
        if nlp.phase_model[a] == "double_support":  # (m): DS end vs SS start
            state += [(before["q"][:, 1], after["q"][:, 0]), (before["dq"][:, 1], after["dq"][:, 0])]
            accel.append((before["ddq"][:, 1], after["ddq"][:, 0]))
            torque.append((before["u"][:, 1], after["u"][:, 0]))
            force.append((wa[:, 1], wb[:, 0]))
        else:  # heel strike: SS end vs the next DS start, legs swapped, shifted back
            state += [(after["q"][:, 0], before["q"][list(SWAP), 1] - shift),
                      (after["dq"][:, 0], before["dq"][list(SWAP), 1])]
            accel.append((after["ddq"][:, 0], before["ddq"][list(SWAP), 1]))
            torque.append((after["u"][:, 0], before["u"][list(U_SWAP), 1]))
            force.append((wb[:, 0], wa[swap_feet, 1]))
    if not nlp.kind.periodic:
        b = {k: np.array(v, dtype=float).ravel() for k, v in nlp.boundary(np.asarray(p, dtype=float)).items()}
        first, last = at[keys[0]], at[keys[-1]]
        state += [(first["q"][:, 0], b["q_entry"]), (first["dq"][:, 0], b["dq_entry"])]
        accel.append((first["ddq"][:, 0], b["ddq_entry"]))
        if nlp.phase_model[keys[-1]] == "single_support":  # exit given in the next frame
            state += [(last["q"][list(SWAP), 1] - shift, b["q_exit"]), (last["dq"][list(SWAP), 1], b["dq_exit"])]
            accel.append((last["ddq"][list(SWAP), 1], b["ddq_exit"]))
        else:
            state += [(last["q"][:, 1], b["q_exit"]), (last["dq"][:, 1], b["dq_exit"])]
            accel.append((last["ddq"][:, 1], b["ddq_exit"]))

    def worst(pairs):
        return float(max((np.abs(x - y).max() for x, y in pairs), default=0.0))

    return {
        "state_jump": worst(state),
        "acceleration_jump": worst(accel),
        "torque_jump": worst(torque),
        "force_jump": worst(force),
    }


def _refined_criterion(nlp: GaitNLP, data, durations, l_rear, l_s) -> float:
    """J with twice the Gauss points per interval (the quadrature-accuracy check)."""
    o = nlp.options
    parts = {"double_support": 0.0, "single_support": 0.0}
    for key, duration in zip(nlp.phase_keys, durations):
        nodes, weights = gauss_legendre_points(nlp.spline(key).n_knots - 1, 2 * o.quadrature_per_interval)
        # the NLP's own cost density (eqs. 59, 17-18), only the quadrature differs
        cost = _phase_samples(nlp, key, data[key], duration, nlp.geometry(key, l_rear, l_s), nodes)["cost"]
        parts[nlp.phase_model[key]] += float(cost.ravel() @ weights)
    xi = nlp.robot.xi
    return (1.0 - xi) * parts["double_support"] + xi * parts["single_support"]
