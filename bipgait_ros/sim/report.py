"""What ``bipgait simulate`` writes: sim.json, joints.png, ground_forces.png, animation.gif
(the GIF drawn by :mod:`bipgait_ros.export.animation`).

Figures are drawn on the Agg canvas (no pyplot, as :mod:`bipgait_ros.export.plots`)
and every file is written atomically.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bipgait_ros.export.animation import ANIMATION_FILE, Walker, write_animation
from bipgait_ros.export.files import atomic_write_text
# _save: the gait plots' atomic PNG writer, shared rather than copied
from bipgait_ros.export.plots import LEG_COLOURS
from bipgait_ros.export.plots import _save as _save_png
from bipgait_ros.export.ros_convention import JOINT_NAMES
from bipgait_ros.sim.reference import paper_q
from bipgait_ros.sim.simulate import SimRun

SIM_FILE = "sim.json"
JOINTS_FILE = "joints.png"
FORCES_FILE = "ground_forces.png"
SIDE_COLOURS = {"r": LEG_COLOURS[1], "l": LEG_COLOURS[2]}  # as the gait plots: right = leg 1
SIDE_NAMES = {"l": "left", "r": "right"}


def _caption(run: SimRun, metrics: dict) -> str:
    s = run.settings
    g = s.gains
    if run.fell:
        fate = (f"FELL at {metrics['fall_time_s']:.2f} s" + (f" (period {metrics['fall_period']:.1f})"
                                                            if run.reference.loop else ""))
    else:
        fate = f"walked {s.periods} periods" if run.reference.loop else "walked it to the end"
    what = (f"V = {run.reference.speed:.3f} m/s, {fate}" if run.reference.loop else
            f"{run.reference.label}, mean {run.reference.speed:.3f} m/s, {fate}")
    return (f"{what}\nKp {g.kp}, Kd {g.kd}, trunk "
            f"({g.trunk_kp:g}, {g.trunk_kd:g}); dt {s.model.timestep * 1e3:g} ms, solref "
            f"{s.model.solref}, {s.model.cone} cone")


def _mark_steps(run: SimRun, axes) -> None:
    """A walk's step boundaries as thin vertical lines."""
    if not run.reference.loop:
        for ax in axes.ravel():
            for t in run.reference.step_starts[1:]:
                ax.axvline(t, color="0.6", lw=0.6, ls=":")


def joints_figure(run: SimRun, metrics: dict) -> Figure:
    fig = Figure(figsize=(12.0, 9.0), layout="constrained")
    axes = fig.subplots(4, 2, sharex=True)
    panels = [(3 + j, name, "rad") for j, name in enumerate(JOINT_NAMES)]
    panels = [panels[0], panels[3], panels[1], panels[4], panels[2], panels[5],
              (2, "base pitch", "rad"), (1, "hip height z", "m")]
    for ax, (col, name, unit) in zip(axes.ravel(), panels):
        ax.plot(run.t, run.ref.qpos[:, col], color="0.3", lw=1.0, label="reference")
        ax.plot(run.t, run.qpos[:, col], color="tab:green", lw=1.0, alpha=0.9, label="simulated")
        ax.set_ylabel(f"{name} ({unit})", fontsize=8)
        ax.grid(True, lw=0.4, alpha=0.5)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    _mark_steps(run, axes)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    tr = metrics["tracking"]
    fig.suptitle("Reference vs simulated joints (ROS sign convention)\n" + _caption(run, metrics)
                 + f"\nmax tracking error {tr['max_abs_rad']:.3f} rad ({tr['worst_joint']}), "
                 f"RMS {tr['rms_rad']:.4f} rad", fontsize=10)
    return fig


def reference_forces(run: SimRun) -> np.ndarray:
    """(K, 8) the reference's ground forces at the run's instants (a gait's period
    looped): the cycle's FORCE_NAMES layout with "f1" the right foot and "f2" the left
    (world axes)."""
    ref = run.reference
    t = ref.period.t
    local = np.mod(run.t, t[-1]) if ref.loop else run.t
    return np.column_stack([np.interp(local, t, ref.forces[:, c]) for c in range(8)])


def reference_foot_forces(run: SimRun) -> np.ndarray:
    """(K, 2, 2) reference ground force (x, z) on the (left, right) foot, heel + toe."""
    f = reference_forces(run)
    left = np.stack([f[:, 4] + f[:, 6], f[:, 5] + f[:, 7]], axis=1)
    right = np.stack([f[:, 0] + f[:, 2], f[:, 1] + f[:, 3]], axis=1)
    return np.stack([left, right], axis=1)


def forces_figure(run: SimRun, metrics: dict) -> Figure:
    ref = reference_foot_forces(run)
    f = run.point_force
    sim = np.stack([f[:, 0] + f[:, 1], f[:, 2] + f[:, 3]], axis=1)  # (K, 2 feet, 3)
    weight = run.reference.robot.weight
    fig = Figure(figsize=(12.0, 8.0), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    for i, side in enumerate(("l", "r")):
        for row, (comp, sim_comp, label) in enumerate(((1, 2, "normal (z)"), (0, 0, "tangential (x)"))):
            ax = axes[row, i]
            ax.plot(run.t, ref[:, i, comp], color="0.3", lw=1.0, label="reference")
            ax.plot(run.t, sim[:, i, sim_comp], color=SIDE_COLOURS[side], lw=0.8, alpha=0.9,
                    label="simulated")
            if row == 0:
                ax.axhline(weight, color="k", lw=0.8, ls="--")
            ax.set_title(f"{SIDE_NAMES[side]} foot, {label}", fontsize=9)
            ax.set_ylabel("N")
            ax.grid(True, lw=0.4, alpha=0.5)
            ax.legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    _mark_steps(run, axes)
    c = metrics["contact"]
    fig.suptitle("Ground reaction on each foot: reference vs simulated (world axes; weight "
                 "dashed)\n" + _caption(run, metrics)
                 + f"\nmid-swing scuffs {c['scuffs']['count']} (largest impulse "
                 f"{c['scuffs']['max_impulse_Ns']:.1f} N s), slip {metrics['slip']['total_m']:.3f} m",
                 fontsize=10)
    return fig


ANIMATION_MAX_PERIODS = 2
ANIMATION_MAX_S = 10.0
"""s of a walk drawn at most (its first ones, or the last before a fall)."""


def write_gif(run: SimRun, path: Path):
    """animation.gif (``export.animation``): the simulated robot (solid, its ground forces
    on the heel and toe spheres as arrows) over the reference (dashed, its forces), in
    real time over the first ANIMATION_MAX_PERIODS periods of a gait or ANIMATION_MAX_S
    of a walk, or the last ones before a fall."""
    ref = run.reference
    span = ANIMATION_MAX_PERIODS * run.period.period if ref.loop else min(run.period.period, ANIMATION_MAX_S)
    t_end = run.duration
    start = max(0.0, t_end - span) if run.fell else 0.0
    step = max(1, int(round(0.005 / run.dt)))  # 200 Hz is plenty for 25 frames/s
    k = np.arange(0, run.t.shape[0], step)
    f = run.point_force[k][:, :, [0, 2]]  # (K, 4 points, x z): l_heel l_toe r_heel r_toe
    sim_forces = np.concatenate([f[:, 2], f[:, 3], f[:, 0], f[:, 1]], axis=1)  # right first
    legs = ("right leg", "left leg")
    walkers = [
        Walker(t=run.t[k], q=paper_q(run.qpos[k]), label="MuJoCo", forces=sim_forces,
               leg_names=legs),
        Walker(t=run.t[k], q=paper_q(run.ref.qpos[k]), label="reference",
               forces=reference_forces(run)[k], leg_names=legs),
    ]
    fate = f", falls at {run.fall_time:.2f} s" if run.fell else ""
    return write_animation(path, ref.robot, walkers, start=start,
                           duration=min(span, t_end - start),
                           title=f"BIP tracking its {ref.label} in MuJoCo{fate} (real time)")


def write_outputs(run: SimRun, metrics: dict, out_dir, extra: dict | None = None,
                  animation: bool = True) -> list[Path]:
    """sim.json (``metrics`` plus the settings and ``extra``), the plots and the GIF."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"speed": run.reference.speed, "settings": run.settings.as_dict(),
           "robot_sha256": run.biped.robot_sha256, **(extra or {}), "result": metrics}
    atomic_write_text(out / SIM_FILE, json.dumps(doc, indent=2) + "\n")
    paths = [out / SIM_FILE, _save_png(joints_figure(run, metrics), out / JOINTS_FILE),
             _save_png(forces_figure(run, metrics), out / FORCES_FILE)]
    if animation:
        paths.append(write_gif(run, out / ANIMATION_FILE).path)
    return paths
