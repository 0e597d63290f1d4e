"""The figures of a closed-loop run (sim.json), from a :class:`~.simulate.SimRun`.

A foot (or one of its heel/toe spheres) is *loaded* when its ground normal force exceeds
``LOAD_THRESHOLD`` of the robot's weight: below that a soft contact's brushing is not
support. Slip is the distance the loaded spheres' material contact points travel along
the ground. Contact timing compares each foot's loaded intervals with the reference's
contact schedule (touch-down and lift-off instants of its DS/SS); a *scuff* is a loaded
interval of a foot the reference has in the air, away from its lift-off and touch-down
(more than ``SCUFF_EDGE`` of the single support from both; early touch-downs and late
lift-offs are in the contact timing instead), loaded intervals less than ``SCUFF_GAP``
apart counting as one.
"""
from __future__ import annotations

import numpy as np

from bipgait_ros.export.ros_convention import JOINT_NAMES
from bipgait_ros.sim.model import CONTACT_POINTS
from bipgait_ros.sim.simulate import SimRun

LOAD_THRESHOLD = 0.02
"""Fraction of the weight above which a normal force counts as contact (about 21 N)."""
SCUFF_EDGE = 0.1
"""Share of the single support at each end of a swing not counted as mid-swing."""
SCUFF_GAP = 0.005
"""s: loaded intervals closer than this are one scuff (a bouncing soft contact)."""
FEET = ("left", "right")


def _intervals(flag: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges where ``flag`` is true."""
    f = np.concatenate([[False], flag.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(f.astype(int)))
    return list(zip(edges[::2], edges[1::2]))


def _merge(intervals: list[tuple[int, int]], gap: int) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for a, b in intervals:
        if out and a - out[-1][1] < gap:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def _mid_swing(contact: np.ndarray, edge: int) -> np.ndarray:
    """The reference's swing samples more than ``edge`` samples from any contact sample."""
    swing = ~contact.astype(bool)
    near = np.convolve(contact.astype(float), np.ones(2 * edge + 1), mode="same") > 0
    return swing & ~near


def _events(flag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices where ``flag`` rises (touch-down) and falls (lift-off), interior only."""
    df = np.diff(flag.astype(int))
    return np.flatnonzero(df == 1) + 1, np.flatnonzero(df == -1) + 1


def _timing(sim_idx: np.ndarray, ref_idx: np.ndarray, dt: float, window: float) -> dict:
    """Each reference event matched with the nearest simulated one within ``window`` s."""
    offsets, missed = [], 0
    for i in ref_idx:
        if sim_idx.size == 0:
            missed += 1
            continue
        j = sim_idx[np.argmin(np.abs(sim_idx - i))]
        if abs(j - i) * dt <= window:
            offsets.append((j - i) * dt)
        else:
            missed += 1
    off = np.asarray(offsets)
    return {
        "reference_events": int(ref_idx.size), "matched": int(off.size), "missed": missed,
        "mean_offset_s": float(off.mean()) if off.size else None,
        "max_abs_offset_s": float(np.abs(off).max()) if off.size else None,
    }


def _saturated(run: SimRun) -> np.ndarray:
    """(K, 6) steps where the commanded torque reaches the limit."""
    return np.abs(run.tau_cmd) >= run.biped.torque_limits()


def step_metrics(run: SimRun, slip_speed: np.ndarray, scuffs: list[dict]) -> list[dict]:
    """Per step of the reference (a walk's steps): when it runs, whether the robot got
    through it, its joint tracking errors, slip, mid-swing scuffs and saturated steps."""
    ref, dt, n = run.reference, run.dt, run.t.shape[0]
    ends = np.append(ref.step_starts[1:], ref.period.period)
    saturated = _saturated(run).any(axis=1)
    rows = []
    for k, (a, b) in enumerate(zip(ref.step_starts, ends)):
        i, j = int(round(a / dt)), min(n, int(round(b / dt)))
        step = ref.steps[k]
        row = {"index": k, "kind": ref.kinds[k], "from_speed": step.from_speed, "to_speed": step.to_speed,
               "start_s": float(a), "end_s": float(b),
               "completed": bool(run.duration >= b - 0.5 * dt)}  # a run ends at its fall
        if j > i:
            err = run.qpos[i:j, 3:] - run.ref.qpos[i:j, 3:]
            row |= {"max_abs_error_rad": float(np.abs(err).max()),
                    "rms_error_rad": float(np.sqrt(np.mean(err ** 2))),
                    "trunk_pitch_max_abs_rad": float(np.abs(run.qpos[i:j, 2] - run.ref.qpos[i:j, 2]).max()),
                    "slip_m": float(slip_speed[i:j].sum() * dt),
                    "scuffs": sum(1 for s in scuffs if a <= s["start_s"] < b),
                    "saturated_steps": int(saturated[i:j].sum())}
        rows.append(row)
    return rows


def run_metrics(run: SimRun) -> dict:
    """sim.json's figures of ``run`` (see the module docstring and docs/SIMULATION.md)."""
    dt, reference, period = run.dt, run.reference, run.period
    weight = reference.robot.weight
    t_ss = reference.t_ss
    t_run = run.duration
    ref, n = run.ref, run.t.shape[0]
    periods_done = t_run / period.period

    # speed: over the whole periods walked (all of the run when less than one)
    whole = int(np.floor(periods_done + 1e-9))
    k_end = min(n - 1, int(round(whole * period.period / dt))) if whole >= 1 else n - 1
    span = max(k_end * dt, dt)
    speed = (run.qpos[k_end, 0] - run.qpos[0, 0]) / span
    ref_speed = (ref.qpos[k_end, 0] - ref.qpos[0, 0]) / span

    err = run.qpos[:, 3:] - ref.qpos[:, 3:]
    abs_err = np.abs(err)
    per_joint = {
        name: {"max_abs_rad": float(abs_err[:, j].max()),
               "rms_rad": float(np.sqrt(np.mean(err[:, j] ** 2)))}
        for j, name in enumerate(JOINT_NAMES)
    }

    fz = run.point_force[:, :, 2]
    loaded_point = fz > LOAD_THRESHOLD * weight
    foot_fz = np.stack([fz[:, 0] + fz[:, 1], fz[:, 2] + fz[:, 3]], axis=1)
    loaded = foot_fz > LOAD_THRESHOLD * weight
    slip_speed = run.point_slip_speed * loaded_point  # (K, 4) of the loaded spheres
    slip = {p: float(np.sum(slip_speed[:, j]) * dt) for j, p in enumerate(CONTACT_POINTS)}

    contact, scuffs = {}, []
    window = 0.5 * t_ss
    for f, foot in enumerate(FEET):
        sim_td, sim_lo = _events(loaded[:, f])
        ref_td, ref_lo = _events(ref.contact[:, f])
        contact[foot] = {
            "agreement": float(np.mean(loaded[:, f] == ref.contact[:, f])),
            "touch_down": _timing(sim_td, ref_td, dt, window),
            "lift_off": _timing(sim_lo, ref_lo, dt, window),
        }
        swing = _mid_swing(ref.contact[:, f], int(round(SCUFF_EDGE * t_ss / dt)))
        for a, b in _merge(_intervals(loaded[:, f] & swing), int(round(SCUFF_GAP / dt))):
            scuffs.append({"foot": foot, "start_s": a * dt, "duration_s": (b - a) * dt,
                           "impulse_Ns": float(foot_fz[a:b, f].sum() * dt),
                           "peak_normal_N": float(foot_fz[a:b, f].max())})
    both = loaded.all(axis=1)
    ref_both = ref.contact.astype(bool).all(axis=1)

    limits = run.biped.torque_limits()
    saturated = _saturated(run)
    power = np.abs(run.tau * run.qvel[:, 3:])
    energy = float(power.sum() * dt)
    distance = float(run.qpos[-1, 0] - run.qpos[0, 0])
    steps_done = len(reference.steps) * periods_done
    scuffs.sort(key=lambda s: s["start_s"])
    out = {
        "fell": run.fell,
        "fall_time_s": run.fall_time,
        "fall_period": None if run.fall_time is None else run.fall_time / period.period,
        "fall_reason": run.fall_reason or None,
        "periods_commanded": run.settings.periods,
        "periods_walked": periods_done,
        "simulated_time_s": t_run,
        "speed": {"commanded_m_s": reference.speed, "achieved_m_s": float(speed),
                  "reference_m_s": float(ref_speed), "over_s": span,
                  "ratio": float(speed / reference.speed)},
        "tracking": {"max_abs_rad": float(abs_err.max()),
                     "rms_rad": float(np.sqrt(np.mean(err ** 2))),
                     "worst_joint": JOINT_NAMES[int(abs_err.max(axis=0).argmax())],
                     "per_joint": per_joint,
                     "trunk_pitch_max_abs_rad": float(np.abs(run.qpos[:, 2] - ref.qpos[:, 2]).max()),
                     "hip_height_max_abs_m": float(np.abs(run.qpos[:, 1] - ref.qpos[:, 1]).max())},
        "slip": {"total_m": float(sum(slip.values())), "per_point_m": slip,
                 "per_period_m": float(sum(slip.values()) / max(periods_done, 1e-9))},
        "contact": {
            "load_threshold_N": LOAD_THRESHOLD * weight,
            "feet": contact,
            "double_support_share": {"simulated": float(both.mean()),
                                     "reference": float(ref_both.mean())},
            "scuffs": {"count": len(scuffs),
                       "first_s": scuffs[0]["start_s"] if scuffs else None,
                       "max_impulse_Ns": max((s["impulse_Ns"] for s in scuffs), default=0.0),
                       "events": scuffs[:50]},
            "peak_normal_force_ratio": {"simulated": float(foot_fz.sum(axis=1).max() / weight),
                                        "reference": float(
                                            reference.forces[:, 1::2].sum(axis=1).max() / weight)},
        },
        "torque": {
            "peak_abs_Nm": dict(zip(JOINT_NAMES, map(float, np.abs(run.tau).max(axis=0)))),
            "reference_peak_abs_Nm": dict(zip(JOINT_NAMES, map(float, np.abs(ref.ctrl).max(axis=0)))),
            "limits_Nm": dict(zip(JOINT_NAMES, map(float, limits))),
            "saturated_share": dict(zip(JOINT_NAMES, map(float, saturated.mean(axis=0)))),
            "saturated_steps": int(saturated.any(axis=1).sum()),
        },
        "energy": {"total_J": energy,
                   "per_step_J": energy / max(steps_done, 1e-9),
                   "per_meter_J_m": energy / distance if distance > 0 else None,
                   "reference_per_step_J": reference.energy_per_step},
        "wall_time_s": run.wall_time_s,
    }
    if not reference.loop:
        out["steps"] = step_metrics(run, slip_speed.sum(axis=1), scuffs)
    return out
