"""PNG figures of a solved step, after figures 10-16 of Saidouni & Bessonnet (2003).

:func:`write_plots` writes, into one directory:

* ``stick_diagram.png`` (Fig. 10/14): the biped at regular time intervals over one
  step, double-support (DS) frames in thick lines, leg 1 and leg 2 in two colours, the
  ground, the virtual obstacle (eq. 35) and the swing foot's heel and toe paths.
* ``torques.png`` (Fig. 11/15): the six joint torques over one gait period (two steps),
  per physical leg, DS intervals shaded.
* ``ground_forces.png`` (Fig. 13/16): normal and tangential ground reactions of each
  foot over the period, the total normal force and the robot's weight, DS shaded.

Legs over a period (:func:`two_step_period`): step 1 is the cycle as solved, step 2 the
same with the legs swapped and the world shifted forward by ``step_length``. The
"right" leg is leg 1 of step 1 (stance leg of step 1, swing leg of step 2) and the
"left" leg is leg 2 of step 1, as in :mod:`bipgait_ros.export.ros_convention`.
Quantities are in paper coordinates and the paper's sign conventions (MODEL.md): a
positive torque drives the child link counter-clockwise relative to its parent.

Figures are drawn on the Agg canvas directly (``matplotlib.figure.Figure`` +
``FigureCanvasAgg``), never through ``pyplot``: no display is needed, the caller's
global backend is untouched and no figure is registered anywhere, so nothing leaks.
Every file is written to a temporary name in the target directory and renamed.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from bipgait_ros.export.files import atomic_write
from bipgait_ros.gait.cycle import DOUBLE_SUPPORT, GaitCycle
from bipgait_ros.gait.phases import obstacle_height
from bipgait_ros.model.kinematics import Kinematics, unit

DPI = 150
STICK_FILE = "stick_diagram.png"
TORQUE_FILE = "torques.png"
FORCE_FILE = "ground_forces.png"

# Column permutations of step 2 (legs swapped), in the period's physical-leg order.
Q_SWAP = (0, 1, 2, 6, 7, 8, 3, 4, 5)
U_SWAP = (3, 4, 5, 0, 1, 2)
F_SWAP = (4, 5, 6, 7, 0, 1, 2, 3)

LEG_COLOURS = {1: "tab:blue", 2: "tab:red"}      # leg 1 / right, leg 2 / left
TRUNK_COLOUR = "0.25"
DS_SHADE = dict(color="0.85", alpha=0.6, lw=0)
JOINTS = ("hip", "knee", "ankle")


@dataclass(frozen=True)
class TwoStepPeriod:
    """One gait period (two steps) with the columns in physical-leg order.

    ``t`` (M,) from 0 to 2 T with M = 2 N - 1 (the junction sample is kept once, from
    step 1); ``phase`` (M,); ``step`` (M,) 0 or 1. ``q`` (M, 9): q1, q2, q3, then the
    right leg's thigh, shin, foot, then the left leg's, with q1 shifted by
    ``step_length`` in step 2. ``u`` (M, 6): right hip, knee, ankle, left hip, knee,
    ankle. ``forces`` (M, 8): the FORCE_NAMES layout with "f1" the right foot and "f2"
    the left foot. ``ds_intervals``: the (start, end) times of the two DS phases.
    """

    t: np.ndarray
    phase: np.ndarray
    step: np.ndarray
    q: np.ndarray
    u: np.ndarray
    forces: np.ndarray
    step_time: float
    ds_intervals: tuple[tuple[float, float], ...]


def _check(cycle: GaitCycle) -> int:
    t = np.asarray(cycle.t, dtype=float)
    n = t.shape[0]
    if t.ndim != 1 or n < 2:
        raise ValueError("GaitCycle.t must be a 1-D array of at least 2 samples")
    for name, shape in {"phase": (n,), "q": (n, 9), "u": (n, 6), "forces": (n, 8)}.items():
        got = np.shape(getattr(cycle, name))
        if got != shape:
            raise ValueError(f"GaitCycle.{name} has shape {got}, expected {shape}")
        if name != "phase" and not np.all(np.isfinite(getattr(cycle, name))):
            raise ValueError(f"GaitCycle.{name} holds non-finite values")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("GaitCycle.t must be strictly increasing")
    return n


def two_step_period(cycle: GaitCycle) -> TwoStepPeriod:
    """Step 1 as solved, step 2 with the legs swapped and x shifted by ``step_length``."""
    _check(cycle)
    t = np.asarray(cycle.t, dtype=float) - float(cycle.t[0])
    step_time = float(t[-1])
    q = np.asarray(cycle.q, dtype=float)
    u = np.asarray(cycle.u, dtype=float)
    f = np.asarray(cycle.forces, dtype=float)
    phase = np.asarray(cycle.phase).astype(int)

    q2 = q[:, Q_SWAP].copy()
    q2[:, 0] += float(cycle.step_length)
    t_ds = float(cycle.t_ds)
    return TwoStepPeriod(
        t=np.concatenate([t, t[1:] + step_time]),
        phase=np.concatenate([phase, phase[1:]]),
        step=np.concatenate([np.zeros(len(t), int), np.ones(len(t) - 1, int)]),
        q=np.concatenate([q, q2[1:]]),
        u=np.concatenate([u, u[1:, U_SWAP]]),
        forces=np.concatenate([f, f[1:, F_SWAP]]),
        step_time=step_time,
        ds_intervals=((0.0, t_ds), (step_time, step_time + t_ds)),
    )


# -- geometry: every point from Kinematics, evaluated for all frames at once ---------------
_POINTS = ("hip", "trunk_top", "knee1", "ankle1", "heel1", "toe1",
           "knee2", "ankle2", "heel2", "toe2")


def _point_function(kin: Kinematics) -> ca.Function:
    q = ca.SX.sym("q", 9)
    pts = [kin.hip(q), kin.hip(q) + kin.robot.trunk.length * unit(q[2])]
    for leg in (1, 2):
        pts += [kin.knee(q, leg), kin.ankle(q, leg), kin.heel(q, leg), kin.toe(q, leg)]
    return ca.Function("biped_points", [q], [ca.vertcat(*pts)])


def body_points(robot, q: np.ndarray) -> dict[str, np.ndarray]:
    """Every drawn point of the biped for each row of ``q`` (K, 9): name -> (K, 2)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    f = _point_function(Kinematics(robot)).map(q.shape[0])
    flat = np.array(f(q.T)).T            # (K, 2 * len(_POINTS))
    return {name: flat[:, 2 * i:2 * i + 2] for i, name in enumerate(_POINTS)}


# -- file output ----------------------------------------------------------------------
def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    try:
        atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=DPI), binary=True)
    finally:
        fig.clf()
    return path


def _gait_caption(cycle: GaitCycle) -> str:
    step_time = float(cycle.t_ds + cycle.t_ss)
    share = 100.0 * float(cycle.t_ds) / step_time
    return (f"V = {cycle.speed:.3f} m/s, step length {cycle.step_length:.3f} m, "
            f"step time {step_time:.3f} s (DS {share:.1f} %)")


def _shade_ds(ax, period: TwoStepPeriod) -> None:
    """Shade both DS intervals; dashed line at the step junction."""
    for a, b in period.ds_intervals:
        ax.axvspan(a, b, **DS_SHADE)
    ax.axvline(period.step_time, color="0.4", lw=0.8, ls="--")


def _step_labels(ax, period: TwoStepPeriod) -> None:
    for k, name in enumerate(("step 1: right leg stance", "step 2: left leg stance")):
        ax.text((k + 0.5) * period.step_time, 1.01, name, transform=ax.get_xaxis_transform(),
                ha="center", va="bottom", fontsize=8, color="0.3")


# -- 1. stick diagram -------------------------------------------------------------------
MAX_FRAMES = 24


def _frame_indices(cycle: GaitCycle, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Sample indices of the drawn frames, whether each is a DS frame, the interval.

    Frames at regular intervals over the step, both ends included; the interval is
    short enough for about two intervals in DS, but no more than MAX_FRAMES + 1 frames
    are drawn. The end of DS (configuration (m), t = t_ds) is always added. DS frames
    are those with t <= t_ds.
    """
    step_time = float(t[-1] - t[0])
    t_ds = float(cycle.t_ds)
    interval = step_time / 16.0
    if t_ds > 0:
        interval = min(interval, t_ds / 2.0)
    n = int(np.clip(round(step_time / max(interval, 1e-9)), 8, MAX_FRAMES))
    times = np.append(t[0] + np.linspace(0.0, step_time, n + 1), t[0] + t_ds)
    nearest = np.abs(t[None, :] - times[:, None]).argmin(axis=1)
    idx = np.unique(nearest)
    tol = 0.5 * float(np.min(np.diff(t)))
    return idx, t[idx] - t[0] <= t_ds + tol, step_time / n


def stick_figure(cycle: GaitCycle) -> Figure:
    robot = cycle.robot
    t = np.asarray(cycle.t, dtype=float)
    phase = np.asarray(cycle.phase).astype(int)
    idx, ds_frame, dt_frames = _frame_indices(cycle, t)
    pts = body_points(robot, np.asarray(cycle.q, dtype=float))   # all samples: paths too

    l_s = float(cycle.step_length)
    sole = robot.foot_geometry.sole_length
    apex = float(robot.obstacle_height)
    all_x = np.concatenate([p[:, 0] for p in pts.values()])
    all_y = np.concatenate([p[:, 1] for p in pts.values()])
    x_lo, x_hi = min(all_x.min(), sole - l_s) - 0.06, max(all_x.max(), l_s) + 0.06
    y_lo, y_hi = min(-0.04, all_y.min() - 0.02), all_y.max() + 0.06
    width = float(np.clip(5.6 * (x_hi - x_lo) / (y_hi - y_lo) + 1.4, 8.0, 16.0))
    fig = Figure(figsize=(width, 9.0), layout="constrained")
    ax, ax_c = fig.subplots(2, 1, gridspec_kw={"height_ratios": [4.5, 1.3]})

    xo = np.linspace(sole - l_s, l_s, 200)
    yo = np.array(obstacle_height(xo, l_s, sole, apex)).ravel()
    ss = phase != DOUBLE_SUPPORT
    for a in (ax, ax_c):
        a.axhline(0.0, color="k", lw=1.2, zorder=1)
        a.axhspan(-1.0, 0.0, color="0.9", lw=0, zorder=0)
        a.fill_between(xo, 0.0, yo, color="tab:orange", alpha=0.35, lw=0, zorder=1)
        a.plot(xo, yo, color="tab:orange", lw=1.2, zorder=1,
               label=f"virtual obstacle (apex {1000 * apex:.0f} mm)" if a is ax else None)
        a.grid(True, lw=0.4, alpha=0.5)
        a.set_xlim(x_lo, x_hi)

    # swing foot and hip paths over the whole step
    ax.plot(*pts["heel2"].T, color=LEG_COLOURS[2], lw=0.8, ls=":", zorder=2,
            label="leg 2 heel and toe paths")
    ax.plot(*pts["toe2"].T, color=LEG_COLOURS[2], lw=0.8, ls=":", zorder=2)
    ax.plot(*pts["hip"].T, color=TRUNK_COLOUR, lw=0.8, ls=":", zorder=2, label="hip path")

    for k, ds in zip(idx, ds_frame):
        lw, alpha, z = (2.4, 1.0, 4) if ds else (0.9, 0.7, 3)
        hip = pts["hip"][k]
        ax.plot(*np.stack([hip, pts["trunk_top"][k]]).T, color=TRUNK_COLOUR, lw=lw,
                alpha=alpha, zorder=z, solid_capstyle="round")
        for leg in (1, 2):
            chain = np.stack([hip, pts[f"knee{leg}"][k], pts[f"ankle{leg}"][k],
                              pts[f"heel{leg}"][k], pts[f"toe{leg}"][k],
                              pts[f"ankle{leg}"][k]])
            ax.plot(*chain.T, color=LEG_COLOURS[leg], lw=lw, alpha=alpha, zorder=z,
                    solid_joinstyle="round")

    # legend proxies for the link styles
    ax.plot([], [], color=LEG_COLOURS[1], lw=1.2, label="leg 1 (front, then stance)")
    ax.plot([], [], color=LEG_COLOURS[2], lw=1.2, label="leg 2 (rear, then swing)")
    ax.plot([], [], color=TRUNK_COLOUR, lw=1.2, label="trunk")
    ax.plot([], [], color="k", lw=2.4, label="double-support frames")
    ax.plot([], [], color="k", lw=0.9, label="single-support frames")

    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal")
    ax.set_ylabel("y (m), up")
    fig.suptitle(f"Stick diagram of one step, frames every {1000 * dt_frames:.0f} ms, "
                 f"DS (t = 0 to {1000 * float(cycle.t_ds):.0f} ms) thick\n" + _gait_caption(cycle), fontsize=11)
    fig.legend(handles=ax.get_legend_handles_labels()[0], loc="outside lower center",
               ncol=3, fontsize=8)

    # swing foot clearance, vertical scale exaggerated
    heel, toe = pts["heel2"], pts["toe2"]
    ax_c.plot(heel[ss, 0], heel[ss, 1], color=LEG_COLOURS[2], lw=1.4)
    ax_c.plot(toe[ss, 0], toe[ss, 1], color=LEG_COLOURS[2], lw=1.4, ls="--")
    text = []
    if np.any(ss):
        for name, p in (("heel", heel[ss]), ("toe", toe[ss])):
            clear = p[:, 1] - np.array(obstacle_height(p[:, 0], l_s, sole, apex)).ravel()
            text.append(f"{name} {round(1000 * float(clear.min()), 1) + 0.0:.1f} mm")
        ax_c.text(0.01, 0.95, "min clearance in SS: " + ", ".join(text),
                  transform=ax_c.transAxes, va="top", fontsize=8,
                  bbox=dict(facecolor="white", edgecolor="none", alpha=0.8))
        top = max(float(heel[ss, 1].max()), float(toe[ss, 1].max()), 3 * apex)
        bottom = min(float(heel[ss, 1].min()), float(toe[ss, 1].min()), 0.0)
        ax_c.set_ylim(bottom - 0.1 * (top - bottom) - 0.005, top * 1.15 + 0.005)
    ax_c.set_xlabel("x (m), forward")
    ax_c.set_ylabel("y (m)")
    ax_c.set_title("Swing foot in single support: heel (solid), toe (dashed); "
                   "vertical scale exaggerated", fontsize=9)
    _align_below(fig, ax, ax_c)
    return fig


def _align_below(fig: Figure, ax_equal, ax_below) -> None:
    """Lay the figure out once, then freeze it and give the panel below the
    equal-aspect axes the same horizontal extent, so their x axes line up."""
    FigureCanvasAgg(fig).draw()
    top = ax_equal.get_position()
    below = ax_below.get_position()
    fig.set_layout_engine("none")
    ax_equal.set_position(top)
    ax_below.set_position([top.x0, below.y0, top.width, below.height])


# -- 2. torques -------------------------------------------------------------------------
def _period_legend(fig: Figure, ax, extra=(), names=("right leg (leg 1 of step 1)",
                                                      "left leg (leg 2 of step 1)")) -> None:
    handles = [
        Line2D([], [], color=LEG_COLOURS[1], lw=1.6, label=names[0]),
        Line2D([], [], color=LEG_COLOURS[2], lw=1.6, label=names[1]),
        *extra,
        Patch(label="double support", **{k: v for k, v in DS_SHADE.items() if k != "lw"}),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9)


def torque_figure(cycle: GaitCycle, period: TwoStepPeriod | None = None) -> Figure:
    period = period or two_step_period(cycle)
    fig = Figure(figsize=(10.0, 8.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for j, (ax, joint) in enumerate(zip(axes, JOINTS)):
        _shade_ds(ax, period)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.plot(period.t, period.u[:, j], color=LEG_COLOURS[1], lw=1.5)
        ax.plot(period.t, period.u[:, 3 + j], color=LEG_COLOURS[2], lw=1.5)
        ax.set_ylabel(f"{joint} torque (N m)")
        ax.grid(True, lw=0.4, alpha=0.5)
    _step_labels(axes[0], period)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(period.t[0], period.t[-1])
    fig.suptitle("Joint torques over one gait period (two steps)\n" + _gait_caption(cycle)
                 + "\npaper sign convention: positive drives the child link "
                 "counter-clockwise relative to its parent", fontsize=10)
    _period_legend(fig, axes[-1], names=(
        "right leg: u4-u6 in step 1, u7-u9 in step 2",
        "left leg: u7-u9 in step 1, u4-u6 in step 2"))
    return fig


# -- 3. ground reaction forces -------------------------------------------------------------
def force_figure(cycle: GaitCycle, period: TwoStepPeriod | None = None) -> Figure:
    period = period or two_step_period(cycle)
    f = period.forces
    weight = float(cycle.robot.weight)
    normal = {"right": f[:, 1] + f[:, 3], "left": f[:, 5] + f[:, 7]}
    tangential = {"right": f[:, 0] + f[:, 2], "left": f[:, 4] + f[:, 6]}
    colours = {"right": LEG_COLOURS[1], "left": LEG_COLOURS[2]}

    fig = Figure(figsize=(10.0, 7.5), layout="constrained")
    ax_n, ax_t = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for ax in (ax_n, ax_t):
        _shade_ds(ax, period)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.grid(True, lw=0.4, alpha=0.5)
    total_n = normal["right"] + normal["left"]
    total_t = tangential["right"] + tangential["left"]
    ax_n.axhline(weight, color="k", lw=1.0, ls="--")
    ax_n.plot(period.t, total_n, color="k", lw=2.2, alpha=0.8, zorder=2)
    ax_t.plot(period.t, total_t, color="k", lw=2.2, alpha=0.8, zorder=2)
    for side in ("right", "left"):
        ax_n.plot(period.t, normal[side], color=colours[side], lw=1.5, zorder=3)
        ax_t.plot(period.t, tangential[side], color=colours[side], lw=1.5, zorder=3)
    ax_n.set_ylabel("normal (vertical) force (N)")
    ax_t.set_ylabel("tangential (horizontal)\nforce (N), + forward")
    ax_t.set_xlabel("time (s)")
    ax_t.set_xlim(period.t[0], period.t[-1])
    ax_n.set_ylim(bottom=min(0.0, float(total_n.min())) - 0.05 * weight,
                  top=max(float(total_n.max()), weight) * 1.15)
    sec = ax_n.secondary_yaxis("right", functions=(lambda v: 100.0 * v / weight,
                                                   lambda p: p * weight / 100.0))
    sec.set_ylabel("% of weight")
    k = int(np.argmax(total_n))
    peak = float(total_n[k])
    ax_n.plot([float(period.t[k])], [peak], "v", color="k", ms=7, zorder=4, clip_on=False)
    ax_n.text(0.995, weight, f"weight {weight:.0f} N ", transform=ax_n.get_yaxis_transform(),
              ha="right", va="bottom", fontsize=8,
              bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1))
    _step_labels(ax_n, period)
    fig.suptitle("Ground reaction forces over one gait period (two steps)\n"
                 + _gait_caption(cycle) + "\nforces of the ground on each foot (heel + toe, "
                 f"world axes); peak total normal force {peak:.0f} N = "
                 f"{100 * peak / weight:.0f} % of weight (marked)", fontsize=10)
    _period_legend(fig, ax_t, names=("right foot (leg 1 of step 1)",
                                     "left foot (leg 2 of step 1)"), extra=(
        Line2D([], [], color="k", lw=2.2, alpha=0.8, label="total (both feet)"),
        Line2D([], [], color="k", lw=1.0, ls="--", label="robot weight"),
    ))
    return fig


def write_plots(cycle: GaitCycle, out_dir) -> list[Path]:
    """Write stick_diagram.png, torques.png and ground_forces.png into ``out_dir``
    (created if missing); return their paths in that order."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    period = two_step_period(cycle)
    return [
        _save(stick_figure(cycle), out / STICK_FILE),
        _save(torque_figure(cycle, period), out / TORQUE_FILE),
        _save(force_figure(cycle, period), out / FORCE_FILE),
    ]


# -- gait atlas -------------------------------------------------------------------------
ATLAS_FILE = "atlas.png"
ATLAS_PANELS = (
    ("step_length", "step length (m)", 1.0),
    ("step_time", "step time (s)", 1.0),
    ("ds_share", "double-support share (%)", 100.0),
    ("energy_per_meter", "energy per metre (J/m)", 1.0),
)


def atlas_figure(rows: list[dict]) -> Figure:
    """Step length, step time, DS share, energy per metre and peak torques against speed.

    ``rows`` are :meth:`bipgait_ros.gait.atlas.Atlas.rows`; speeds that did not solve are
    marked with a red cross on every panel's speed axis.
    """
    ok = [r for r in rows if r["verified"]]
    failed = [r["speed"] for r in rows if not r["verified"]]
    speeds = np.array([r["speed"] for r in ok])
    fig = Figure(figsize=(10, 11), constrained_layout=True)
    axes = fig.subplots(len(ATLAS_PANELS) + 1, 1, sharex=True)
    for ax, (key, label, scale) in zip(axes, ATLAS_PANELS):
        ax.plot(speeds, [scale * r[key] for r in ok], "o-", color="tab:blue")
        ax.set_ylabel(label)
    ax = axes[-1]
    for k, (name, colour) in enumerate(zip(("u4", "u5", "u6", "u7", "u8", "u9"),
                                           ("C0", "C1", "C2", "C3", "C4", "C5"))):
        joint = ("hip", "knee", "ankle")[k % 3] + (" 1" if k < 3 else " 2")
        ax.plot(speeds, [r["peak_torque"][name] for r in ok], "o-", color=colour, ms=3,
                label=f"{name} ({joint})")
    ax.set_ylabel("peak |torque| (N m)")
    ax.set_xlabel("walking speed (m/s)")
    ax.legend(ncol=3, fontsize=8)
    for a in axes:
        a.grid(True, alpha=0.4)
        for v in failed:
            a.plot([v], [a.get_ylim()[0]], "x", color="red", ms=9, mew=2, clip_on=False)
    title = "Gait atlas: optimal steps against speed"
    if failed:
        title += f"  (x: no verified optimum at {', '.join(f'{v:g}' for v in failed)} m/s)"
    fig.suptitle(title)
    return fig


def write_atlas_plot(rows: list[dict], out_dir) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return _save(atlas_figure(rows), out / ATLAS_FILE)


WALK_FILE = "walk.png"


def walk_figure(rows: list[dict], period) -> Figure:
    """A walk: commanded and mean speed and step length per step, then the joint angles,
    torques and normal ground forces over the whole walk, junctions marked.

    ``rows``: :meth:`bipgait_ros.gait.walk.Walk.summary`; ``period``: the walk as one
    :class:`~bipgait_ros.export.ros_convention.RosPeriod` (ROS joints, signs and legs:
    joint positions and efforts are the negated paper relative angles and torques).
    """
    fig = Figure(figsize=(12, 13), constrained_layout=True)
    axes = fig.subplots(5, 1)
    index = np.array([r["index"] for r in rows])
    ax = axes[0]
    ax.step(index, [r["to_speed"] for r in rows], where="mid", color="0.5", label="target speed of the step")
    ax.plot(index, [r["mean_speed"] for r in rows], "o", color="tab:blue", label="mean speed (l_s / step time)")
    for r in rows:
        ax.annotate(r["kind"][0].upper(), (r["index"], r["mean_speed"]), textcoords="offset points",
                    xytext=(0, 6), ha="center", fontsize=7)
    ax.set_ylabel("speed (m/s)")
    ax.legend(fontsize=8, loc="upper left")
    ax = axes[1]
    ax.bar(index, [r["step_length"] for r in rows], color="tab:green")
    ax.set_ylabel("step length (m)")
    ax.set_xlabel("step index (S start, C cycle, T transition, P stop)")
    junctions = [r["start_time"] for r in rows[1:]]
    t = period.t
    for ax, values, label in ((axes[2], period.position, "joint position (rad, ROS)"),
                              (axes[3], period.effort, "joint effort (N m, ROS)")):
        for k, name in enumerate(period.joint_names):
            ax.plot(t, values[:, k], lw=0.9, label=name, color=f"C{k}")
        ax.set_ylabel(label)
        ax.legend(ncol=6, fontsize=7, loc="upper right")
    ax = axes[4]
    ax.plot(t, period.l_wrench[:, 2], lw=0.9, label="left sole force z", color="tab:red")
    ax.plot(t, period.r_wrench[:, 2], lw=0.9, label="right sole force z", color="tab:blue")
    ax.set_ylabel("normal force (N)")
    ax.set_xlabel("walk time (s); dotted: junctions between steps")
    ax.legend(fontsize=8, loc="upper right")
    for a in axes[2:]:
        for tj in junctions:
            a.axvline(tj, color="0.6", ls=":", lw=0.7)
    for a in axes:
        a.grid(True, alpha=0.4)
    fig.suptitle(f"Walk of {len(rows)} steps, {period.t[-1]:.2f} s")
    return fig


def write_walk_plot(rows: list[dict], period, out_dir) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return _save(walk_figure(rows, period), out / WALK_FILE)
