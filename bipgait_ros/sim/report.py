"""What ``bipgait simulate`` writes: sim.json, joints.png, ground_forces.png, animation.gif.

Figures are drawn on the Agg canvas (no pyplot, as :mod:`bipgait_ros.export.plots`)
and every file is written atomically.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from bipgait_ros.export.files import atomic_write, atomic_write_text
from bipgait_ros.export.plots import DPI, LEG_COLOURS, two_step_period
from bipgait_ros.export.ros_convention import JOINT_NAMES
from bipgait_ros.sim.model import CONTACT_POINTS, BipedModel
from bipgait_ros.sim.simulate import SimRun

SIM_FILE = "sim.json"
JOINTS_FILE = "joints.png"
FORCES_FILE = "ground_forces.png"
ANIMATION_FILE = "animation.gif"
SIDE_COLOURS = {"r": LEG_COLOURS[1], "l": LEG_COLOURS[2]}  # as the gait plots: right = leg 1
SIDE_NAMES = {"l": "left", "r": "right"}


def _save_png(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    try:
        atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=DPI), binary=True)
    finally:
        fig.clf()
    return path


def _caption(run: SimRun, metrics: dict) -> str:
    s = run.settings
    g = s.gains
    fate = (f"FELL at {metrics['fall_time_s']:.2f} s (period {metrics['fall_period']:.1f})"
            if run.fell else f"walked {s.periods} periods")
    return (f"V = {run.cycle.speed:.3f} m/s, {fate}; Kp {g.kp}, Kd {g.kd}, trunk "
            f"({g.trunk_kp:g}, {g.trunk_kd:g}); dt {s.model.timestep * 1e3:g} ms, solref "
            f"{s.model.solref}, {s.model.cone} cone")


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
    axes[0, 0].legend(fontsize=8, loc="upper right")
    tr = metrics["tracking"]
    fig.suptitle("Reference vs simulated joints (ROS sign convention)\n" + _caption(run, metrics)
                 + f"\nmax tracking error {tr['max_abs_rad']:.3f} rad ({tr['worst_joint']}), "
                 f"RMS {tr['rms_rad']:.4f} rad", fontsize=10)
    return fig


def reference_foot_forces(run: SimRun) -> np.ndarray:
    """(K, 2, 2) reference ground force (x, z) on the (left, right) foot at the run's
    instants, world axes (the cycle's heel + toe forces, period looped)."""
    tp = two_step_period(run.cycle)
    local = np.mod(run.t, tp.t[-1])
    f = tp.forces  # "f1" right foot, "f2" left foot
    col = lambda c: np.interp(local, tp.t, f[:, c])  # noqa: E731
    left = np.stack([col(4) + col(6), col(5) + col(7)], axis=1)
    right = np.stack([col(0) + col(2), col(1) + col(3)], axis=1)
    return np.stack([left, right], axis=1)


def forces_figure(run: SimRun, metrics: dict) -> Figure:
    ref = reference_foot_forces(run)
    f = run.point_force
    sim = np.stack([f[:, 0] + f[:, 1], f[:, 2] + f[:, 3]], axis=1)  # (K, 2 feet, 3)
    weight = run.cycle.robot.weight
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
    c = metrics["contact"]
    fig.suptitle("Ground reaction on each foot: reference vs simulated (world axes; weight "
                 "dashed)\n" + _caption(run, metrics)
                 + f"\nmid-swing scuffs {c['scuffs']['count']} (largest impulse "
                 f"{c['scuffs']['max_impulse_Ns']:.1f} N s), slip {metrics['slip']['total_m']:.3f} m",
                 fontsize=10)
    return fig


STICK_POINTS = ("hip", "trunk_top") + tuple(
    f"{s}_{p}" for s in ("l", "r") for p in ("knee", "ankle", "heel", "toe"))


def stick_points(biped: BipedModel, qpos: np.ndarray) -> dict[str, np.ndarray]:
    """(K, 2) world (x, z) of every drawn point for each row of ``qpos``, from MuJoCo's
    own forward kinematics of the generated model."""
    import mujoco

    m = biped.model
    d = mujoco.MjData(m)
    where = {"hip": ("body", "trunk"), "trunk_top": ("site", "trunk_top")}
    for s in ("l", "r"):
        where.update({f"{s}_knee": ("body", f"{s}_shin"), f"{s}_ankle": ("body", f"{s}_foot"),
                      f"{s}_heel": ("site", f"{s}_heel"), f"{s}_toe": ("site", f"{s}_toe")})
    out = {name: np.zeros((qpos.shape[0], 2)) for name in STICK_POINTS}
    for k, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for name, (kind, obj) in where.items():
            p = d.xpos[biped.body(obj)] if kind == "body" else d.site_xpos[biped.site(obj)]
            out[name][k] = p[[0, 2]]
    return out


ANIMATION_FPS = 20
ANIMATION_MAX_PERIODS = 2


def animation_frames(run: SimRun) -> np.ndarray:
    """Run indices of the animation's frames: real time at ANIMATION_FPS over the first
    ANIMATION_MAX_PERIODS periods, or over the last ones before a fall."""
    span = ANIMATION_MAX_PERIODS * run.period.period
    t_end = run.duration
    t0 = max(0.0, t_end - span) if run.fell else 0.0
    times = np.arange(t0, min(t_end, t0 + span), 1.0 / ANIMATION_FPS)
    return np.unique(np.clip(np.round(times / run.dt).astype(int), 0, run.t.shape[0] - 1))


def _draw_robot(ax, pts: dict, k: int, alpha: float = 1.0) -> None:
    hip = pts["hip"][k]
    ax.plot(*np.stack([hip, pts["trunk_top"][k]]).T, color="0.25", lw=2.4, alpha=alpha)
    for s in ("l", "r"):
        chain = np.stack([hip, pts[f"{s}_knee"][k], pts[f"{s}_ankle"][k], pts[f"{s}_heel"][k],
                          pts[f"{s}_toe"][k], pts[f"{s}_ankle"][k]])
        ax.plot(*chain.T, color=SIDE_COLOURS[s], lw=2.0, alpha=alpha, solid_joinstyle="round")


def write_animation(run: SimRun, path: Path) -> Path:
    """animation.gif: the simulated robot (left panel, with the ground forces on its heel
    and toe spheres as arrows) beside the reference stick figure (right panel), both
    followed by a camera on the reference's hip."""
    from PIL import Image

    idx = animation_frames(run)
    sim_pts = stick_points(run.biped, run.qpos[idx])
    ref_pts = stick_points(run.biped, run.ref.qpos[idx])
    ref_f = reference_foot_forces(run)[idx]
    scale = 0.4 / run.cycle.robot.weight  # m of arrow per N: the weight is 0.4 m
    fig = Figure(figsize=(8.0, 4.4), dpi=80)
    canvas = FigureCanvasAgg(fig)
    frames = []
    for i, k in enumerate(idx):
        fig.clf()
        axes = fig.subplots(1, 2)
        centre = ref_pts["hip"][i, 0]
        for ax, pts, title in ((axes[0], sim_pts, "MuJoCo, tracking"), (axes[1], ref_pts, "reference")):
            ax.axhline(0.0, color="k", lw=1.0)
            ax.axhspan(-0.2, 0.0, color="0.9", lw=0)
            _draw_robot(ax, pts, i)
            ax.set_xlim(centre - 0.8, centre + 0.8)
            ax.set_ylim(-0.1, 1.6)
            ax.set_aspect("equal")
            ax.set_title(title, fontsize=9)
            ax.tick_params(labelsize=7)
        for j, p in enumerate(CONTACT_POINTS):
            fx, _, fz = run.point_force[k, j]
            if fz > 1.0:
                x, z = sim_pts[p][i]
                axes[0].arrow(x, z, fx * scale, fz * scale, width=0.004, color="tab:green",
                              length_includes_head=True)
        for f, side in enumerate(("l", "r")):
            fx, fz = ref_f[i, f]
            if fz > 1.0:
                x = 0.5 * (ref_pts[f"{side}_heel"][i, 0] + ref_pts[f"{side}_toe"][i, 0])
                axes[1].arrow(x, 0.0, fx * scale, fz * scale, width=0.004, color="tab:green",
                              length_includes_head=True)
        fig.suptitle(f"t = {run.t[k]:.2f} s, V = {run.cycle.speed:.2f} m/s"
                     + (f" (falls at {run.fall_time:.2f} s)" if run.fell else ""), fontsize=9)
        canvas.draw()
        frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3]).quantize(64))
    fig.clf()

    def write(fh):
        frames[0].save(fh, format="GIF", save_all=True, append_images=frames[1:],
                       duration=int(1000 / ANIMATION_FPS), loop=0)
    atomic_write(path, write, binary=True)
    return path


def write_outputs(run: SimRun, metrics: dict, out_dir, extra: dict | None = None,
                  animation: bool = True) -> list[Path]:
    """sim.json (``metrics`` plus the settings and ``extra``), the plots and the GIF."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"speed": float(run.cycle.speed), "settings": run.settings.as_dict(),
           "robot_sha256": run.biped.robot_sha256, **(extra or {}), "result": metrics}
    atomic_write_text(out / SIM_FILE, json.dumps(doc, indent=2) + "\n")
    paths = [out / SIM_FILE, _save_png(joints_figure(run, metrics), out / JOINTS_FILE),
             _save_png(forces_figure(run, metrics), out / FORCES_FILE)]
    if animation:
        paths.append(write_animation(run, out / ANIMATION_FILE))
    return paths
