"""Real-time GIF animations of one or several bipeds walking (``animation.gif``).

The API takes motions, not solver objects, so that any source can be drawn: a solved
gait (:func:`walker_from_cycle`), a recorded bag (``bipgait animate BAG``) or a
simulation next to its reference::

    from bipgait_ros.export.animation import Walker, write_animation
    write_animation("animation.gif", robot, [
        Walker(t=t_ref, q=q_ref, label="reference", forces=f_ref, phase=phase_ref),
        Walker(t=t_sim, q=q_sim, label="simulated", forces=f_sim),
    ], obstacles=obstacle_polylines(robot, step_length, n_steps=2))

Each :class:`Walker` is a motion in the paper's planar coordinates (MODEL.md): ``q``
(N, 9) = (q1, q2 hip, q3 trunk, thigh/shin/foot of the first leg, then of the second),
absolute angles counter-clockwise from +x, sampled at its own times ``t`` (N,).
Optional: ``forces`` (N, 8) in ``cycle.FORCE_NAMES`` layout (the ground on the first
leg's heel and toe, then the second's, world axes, N), drawn as arrows at the heel and
toe points with a length of :data:`ARROW_M_PER_WEIGHT` metres per robot weight;
``phase`` (N,) either DOUBLE_SUPPORT / SINGLE_SUPPORT integers or free text (e.g.
``"slipping"``), shown beside the time.

Real time: frame k shows the instant t0 + k / fps (each walker interpolated linearly
between its samples, the phase taken from the sample at or before it; a walker whose
samples end earlier stays at its last pose). GIF frame delays are whole centiseconds,
so ``fps`` must divide 100 (10, 20, 25 or 50; 25 by default); the frames cover
[t0, t0 + duration) and the last frame's delay is shortened so that the GIF lasts
``duration`` rounded to 10 ms: a looping GIF then plays the period seamlessly.

Drawn on the Agg canvas (no pyplot, no display), written atomically.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from PIL import Image

from bipgait_ros.export.files import atomic_write
from bipgait_ros.export.plots import LEG_COLOURS, TRUNK_COLOUR, body_points, two_step_period
from bipgait_ros.export.scene import ARROW_M_PER_WEIGHT, MIN_ARROW_FORCE
from bipgait_ros.gait.cycle import DOUBLE_SUPPORT, SINGLE_SUPPORT, GaitCycle
from bipgait_ros.gait.phases import obstacle_height
from bipgait_ros.model.robot import RobotParams

ANIMATION_FILE = "animation.gif"
DEFAULT_FPS = 25
PHASE_NAMES = {DOUBLE_SUPPORT: "double support", SINGLE_SUPPORT: "single support"}
FORCE_COLOUR = "tab:green"
# Line styles of successive walkers: the first drawn solid, the others lighter, dashed.
_STYLES = ({"alpha": 1.0, "ls": "-", "lw": 2.6}, {"alpha": 0.55, "ls": "--", "lw": 2.0},
           {"alpha": 0.45, "ls": ":", "lw": 2.0})


@dataclass(frozen=True)
class Walker:
    """One biped to draw: its motion in paper coordinates (see the module docstring).

    ``leg_names`` name the two legs of ``q``'s columns in the legend (e.g. ("right",
    "left") for a two-step period in physical-leg order).
    """

    t: np.ndarray
    q: np.ndarray
    label: str = ""
    forces: np.ndarray | None = None
    phase: np.ndarray | None = None
    leg_names: tuple[str, str] = ("leg 1", "leg 2")

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        q = np.asarray(self.q, dtype=float)
        name = f"walker {self.label!r}"
        if t.ndim != 1 or t.shape[0] < 1:
            raise ValueError(f"{name}: t must be a 1-D array of at least one time, got shape {t.shape}")
        if q.shape != (t.shape[0], 9):
            raise ValueError(f"{name}: q must have shape (len(t), 9) = ({t.shape[0]}, 9) "
                             f"(paper q1..q9), got {q.shape}")
        if np.any(np.diff(t) <= 0.0) or not np.all(np.isfinite(t)):
            raise ValueError(f"{name}: t must be finite and strictly increasing")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{name}: q holds non-finite values")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        if self.forces is not None:
            f = np.asarray(self.forces, dtype=float)
            if f.shape != (t.shape[0], 8):
                raise ValueError(f"{name}: forces must have shape ({t.shape[0]}, 8) "
                                 f"(cycle.FORCE_NAMES), got {f.shape}")
            if not np.all(np.isfinite(f)):
                raise ValueError(f"{name}: forces hold non-finite values")
            object.__setattr__(self, "forces", f)
        if self.phase is not None:
            p = np.asarray(self.phase)
            if p.shape != t.shape:
                raise ValueError(f"{name}: phase must have shape ({t.shape[0]},), got {p.shape}")
            object.__setattr__(self, "phase", p)

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, list[str] | None]:
        """(q, forces, phase text) at ``times``: linear interpolation, clamped to the
        samples' span; the phase of the sample at or before each time."""
        times = np.clip(times, self.t[0], self.t[-1])
        q = np.column_stack([np.interp(times, self.t, self.q[:, j]) for j in range(9)])
        forces = None
        if self.forces is not None:
            forces = np.column_stack([np.interp(times, self.t, self.forces[:, j]) for j in range(8)])
        phase = None
        if self.phase is not None:
            idx = np.clip(np.searchsorted(self.t, times + 1e-12, side="right") - 1, 0, len(self.t) - 1)
            phase = [phase_text(self.phase[i]) for i in idx]
        return q, forces, phase


@dataclass(frozen=True)
class AnimationInfo:
    """What :func:`write_animation` wrote: the frames' instants and delays."""

    path: Path
    times: np.ndarray
    delays_ms: tuple[int, ...]

    @property
    def n_frames(self) -> int:
        return len(self.delays_ms)

    @property
    def duration_s(self) -> float:
        return sum(self.delays_ms) / 1000.0


def gif_delays(path) -> list[int]:
    """The delay (ms) of every frame of a GIF, as a reader sees it (for checks)."""
    with Image.open(path) as im:
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(int(im.info["duration"]))
    return delays


def phase_text(value) -> str:
    """DOUBLE_SUPPORT / SINGLE_SUPPORT as words; any other value as its text."""
    if isinstance(value, (int, np.integer)) and int(value) in PHASE_NAMES:
        return PHASE_NAMES[int(value)]
    return str(value)


def frame_schedule(duration: float, fps: int) -> tuple[np.ndarray, tuple[int, ...]]:
    """Frame instants (from 0) and GIF delays (ms) of a real-time animation of
    ``duration`` seconds: frames every 1 / fps over [0, duration), the delays summing to
    ``duration`` rounded to a centisecond (the GIF's resolution)."""
    if int(fps) != fps or fps <= 0 or 100 % int(fps) != 0 or fps > 50:
        raise ValueError(f"fps must divide 100 (GIF delays are whole centiseconds) and be at "
                         f"most 50 (browsers slow faster GIFs down): 10, 20, 25 or 50; got {fps!r}")
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    frame_cs = 100 // int(fps)
    total_cs = max(1, int(round(duration * 100.0)))
    n = -(-total_cs // frame_cs)
    delays = [frame_cs * 10] * n
    delays[-1] = (total_cs - (n - 1) * frame_cs) * 10
    return np.arange(n) / float(fps), tuple(delays)


def obstacle_polylines(robot: RobotParams, step_length: float, n_steps: int = 2,
                       samples: int = 60) -> list[np.ndarray]:
    """The virtual obstacle of eq. (35) of each step (step k shifted by k step lengths),
    as (samples, 2) polylines in paper world coordinates."""
    sole = robot.foot_geometry.sole_length
    x = np.linspace(sole - step_length, step_length, samples)
    y = np.array(obstacle_height(x, step_length, sole, robot.obstacle_height)).ravel()
    return [np.column_stack([x + k * step_length, y]) for k in range(n_steps)]


def walker_from_cycle(cycle: GaitCycle, label: str = "") -> Walker:
    """One gait period (two steps, legs in physical order: right, then left; see
    ``plots.two_step_period``) of a solved step as a :class:`Walker`, its phase text
    naming the stance leg."""
    period = two_step_period(cycle)
    stance = np.where(period.step == 0, "right", "left")
    phase = np.array([
        f"double support, {side} heel strikes" if ph == DOUBLE_SUPPORT
        else f"single support on the {side} foot"
        for ph, side in zip(period.phase, stance)
    ])
    return Walker(t=period.t, q=period.q, label=label, forces=period.forces, phase=phase,
                  leg_names=("right leg", "left leg"))


def _chains(pts: dict, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trunk and the two legs' polylines (hip, knee, ankle, heel, toe, ankle) at frame k."""
    hip = pts["hip"][k]
    legs = [np.stack([hip, pts[f"knee{leg}"][k], pts[f"ankle{leg}"][k], pts[f"heel{leg}"][k],
                      pts[f"toe{leg}"][k], pts[f"ankle{leg}"][k]]) for leg in (1, 2)]
    return np.stack([hip, pts["trunk_top"][k]]), legs[0], legs[1]


def _arrows(pts: dict, forces: np.ndarray | None, k: int, weight: float):
    """Arrow tails (4, 2) at heel1, toe1, heel2, toe2 and their vectors, masked below
    MIN_ARROW_FORCE."""
    tails = np.stack([pts[p][k] for p in ("heel1", "toe1", "heel2", "toe2")])
    if forces is None:
        vec = np.zeros((4, 2))
    else:
        vec = forces[k].reshape(4, 2) * (ARROW_M_PER_WEIGHT / weight)
    small = np.hypot(*(vec.T * weight / ARROW_M_PER_WEIGHT)) < MIN_ARROW_FORCE
    mask = np.column_stack([small, small])
    return tails, np.ma.masked_array(vec, mask=mask)


def write_animation(path, robot: RobotParams, walkers: Sequence[Walker], *,
                    fps: int = DEFAULT_FPS, duration: float | None = None,
                    start: float | None = None, obstacles: Sequence[np.ndarray] = (),
                    title: str = "", view: tuple[float, float, float, float] | None = None,
                    width_in: float = 8.0, dpi: int = 80) -> AnimationInfo:
    """Draw ``walkers`` together, in real time, into the GIF ``path`` and return what was
    written.

    ``start`` (default: the earliest walker time) and ``duration`` (default: up to the
    latest walker time) choose the instants shown; ``obstacles`` are polylines (K, 2) in
    paper world coordinates drawn over the ground (e.g. :func:`obstacle_polylines`).
    The view is fixed: ``view`` = (x_min, x_max, y_min, y_max) in metres, by default
    the box holding every walker over the whole animation. ``width_in`` and ``dpi`` set
    the picture's size (pixels = inches x dpi).
    """
    walkers = list(walkers)
    if not walkers:
        raise ValueError("write_animation needs at least one Walker")
    t0 = min(float(w.t[0]) for w in walkers) if start is None else float(start)
    if duration is None:
        duration = max(float(w.t[-1]) for w in walkers) - t0
    rel, delays = frame_schedule(float(duration), fps)
    times = t0 + rel
    weight = robot.weight

    states = []
    for w in walkers:
        q, forces, phase = w.at(times)
        states.append((w, body_points(robot, q), forces, phase))

    # fixed view holding every point of every frame and the obstacles (not the force
    # arrows: at 0.4 m per weight they rise from the ground within the body's height)
    if view is None:
        xs = [p[:, 0] for _, pts, _, _ in states for p in pts.values()] + [o[:, 0] for o in obstacles]
        ys = [p[:, 1] for _, pts, _, _ in states for p in pts.values()]
        view = (min(a.min() for a in xs) - 0.15, max(a.max() for a in xs) + 0.15,
                -0.12, max(a.max() for a in ys) + 0.12)
    x_lo, x_hi, y_lo, y_hi = (float(v) for v in view)
    if not (x_lo < x_hi and y_lo < y_hi):
        raise ValueError(f"view must be (x_min, x_max, y_min, y_max) with min < max, got {view!r}")
    height_in = float(np.clip(width_in * (y_hi - y_lo) / (x_hi - x_lo) + 0.9, 3.0, 2.0 * width_in))
    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.06, 0.09, 0.92, 0.78))
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal", adjustable="box")
    ax.axhspan(y_lo - 1.0, 0.0, color="0.88", lw=0, zorder=0)
    ax.axhline(0.0, color="k", lw=1.2, zorder=1)
    for o in obstacles:
        ax.fill_between(o[:, 0], 0.0, o[:, 1], color="tab:orange", alpha=0.35, lw=0, zorder=1)
        ax.plot(o[:, 0], o[:, 1], color="tab:orange", lw=1.0, zorder=1)
    ax.set_xlabel("x (m), forward", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, lw=0.3, alpha=0.5)

    artists, handles = [], []
    for n, (w, _pts, forces, _phase) in enumerate(states):
        style = _STYLES[min(n, len(_STYLES) - 1)]
        trunk, = ax.plot([], [], color=TRUNK_COLOUR, solid_capstyle="round", zorder=4, **style)
        legs = [ax.plot([], [], color=LEG_COLOURS[leg], solid_joinstyle="round", zorder=3, **style)[0]
                for leg in (1, 2)]
        quiver = None
        if forces is not None:
            quiver = ax.quiver(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4),
                               angles="xy", scale_units="xy", scale=1.0, color=FORCE_COLOUR,
                               alpha=style["alpha"], width=0.004, zorder=5)
        artists.append((trunk, legs, quiver))
        prefix = f"{w.label}: " if w.label else ""
        handles += [Line2D([], [], color=LEG_COLOURS[1], **style, label=prefix + w.leg_names[0]),
                    Line2D([], [], color=LEG_COLOURS[2], **style, label=prefix + w.leg_names[1])]
    if any(f is not None for _, _, f, _ in states):
        handles.append(Line2D([], [], color=FORCE_COLOUR, lw=2.0,
                              label=f"ground force ({ARROW_M_PER_WEIGHT:g} m = weight)"))
    ax.legend(handles=handles, loc="upper right", fontsize=7, ncol=2, framealpha=0.8)
    if title:
        fig.suptitle(title, fontsize=9, y=0.985)
    clock = fig.text(0.06, 0.90, "", fontsize=8, family="monospace", va="bottom")

    frames = []
    for k, t in enumerate(times):
        lines = [f"t = {t:6.3f} s"]
        for (w, pts, forces, phase), (trunk, legs, quiver) in zip(states, artists):
            chain_trunk, chain1, chain2 = _chains(pts, k)
            trunk.set_data(*chain_trunk.T)
            legs[0].set_data(*chain1.T)
            legs[1].set_data(*chain2.T)
            if quiver is not None:
                tails, vec = _arrows(pts, forces, k, weight)
                quiver.set_offsets(tails)
                quiver.set_UVC(vec[:, 0], vec[:, 1])
            if phase is not None:
                lines.append((f"{w.label}: " if w.label else "") + phase[k])
        clock.set_text("   ".join(lines))
        canvas.draw()
        rgb = np.asarray(canvas.buffer_rgba())[:, :, :3]
        frames.append(Image.fromarray(np.ascontiguousarray(rgb)))
    fig.clf()

    # one palette for all frames: stable colours and a small file
    palette = frames[0].quantize(colors=64, dither=Image.Dither.NONE)
    frames = [palette] + [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames[1:]]
    buf = io.BytesIO()
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:],
                   duration=list(delays), loop=0, disposal=1, optimize=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda fh: fh.write(buf.getvalue()), binary=True)
    return AnimationInfo(path=path, times=times, delays_ms=delays)


def write_gait_animation(cycle: GaitCycle, out_dir, *, fps: int = DEFAULT_FPS,
                         path=None, **kwargs) -> AnimationInfo:
    """``animation.gif`` of one gait period (two steps) of a solved step in ``out_dir``
    (or at ``path``): the robot in real time, its ground forces, the virtual obstacles,
    time and phase."""
    walker = walker_from_cycle(cycle)
    title = (f"BIP at {cycle.speed:.3f} m/s: step {cycle.step_length:.3f} m in "
             f"{cycle.step_time:.3f} s (DS {100 * cycle.t_ds / cycle.step_time:.1f} %), real time")
    kwargs.setdefault("title", title)
    path = Path(out_dir) / ANIMATION_FILE if path is None else Path(path)
    return write_animation(path, cycle.robot, [walker], fps=fps,
                           duration=2.0 * cycle.step_time,
                           obstacles=obstacle_polylines(cycle.robot, cycle.step_length, 2),
                           **kwargs)


def bag_walker(bag, robot: RobotParams) -> tuple[Walker, list[np.ndarray], str, float]:
    """(walker, obstacles, title, duration) of a gait bag (directory or .mcap) as
    ``export/bag.py`` writes it: the paper coordinates and heel/toe forces recovered from
    its joint states, odometry and foot wrenches (``scene.paper_q``,
    ``scene.paper_forces``), the phase from which feet carry load, the virtual obstacles
    from the step length in the bag's metadata. Raises ValueError for a bag recorded for
    another robot file or without those topics."""
    import yaml

    from bipgait_ros.export.bag import bag_files, read_bag
    from bipgait_ros.export.ros_convention import JOINT_NAMES
    from bipgait_ros.export.scene import paper_forces, paper_q

    files = bag_files(bag)          # raises for something that is not a bag
    custom = {}
    meta_path = Path(bag) / "metadata.yaml"
    if meta_path.is_file():
        info = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
        custom = info.get("custom_data") or {}
    recorded = custom.get("bipgait.model_sha256")
    if recorded and recorded != robot.source_sha256:
        raise ValueError(f"{bag} was recorded for another robot file (model hash differs); "
                         "give that file with --robot")
    series: dict[str, list] = {"joint_states": [], "base_odom": [], "l_foot_wrench": [],
                               "r_foot_wrench": []}
    stamps = []
    for message in read_bag(bag):
        kind = message.topic.rsplit("/", 1)[-1]
        if kind not in series:
            continue
        m = message.msg
        if kind == "joint_states":
            stamps.append(message.log_time_ns)
            series[kind].append(dict(zip(m.name, m.position)))
        elif kind == "base_odom":
            p, o = m.pose.pose.position, m.pose.pose.orientation
            series[kind].append((p.x, p.z, 2.0 * math.atan2(o.y, o.w)))
        else:
            w = m.wrench
            series[kind].append((w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z))
    n = {k: len(v) for k, v in series.items()}
    if min(n.values()) < 2 or len(set(n.values())) != 1:
        raise ValueError(f"{files[0]}: needs the same number (>= 2) of joint_states, base_odom and "
                         f"foot wrench messages, found {n}")
    t = (np.array(stamps) - stamps[0]) * 1e-9
    position = np.array([[js[name] for name in JOINT_NAMES] for js in series["joint_states"]])
    q = paper_q(np.array(series["base_odom"]), position)
    lw, rw = np.array(series["l_foot_wrench"]), np.array(series["r_foot_wrench"])
    forces = paper_forces(q, lw, rw, robot)
    loaded_l, loaded_r = np.any(lw != 0.0, axis=1), np.any(rw != 0.0, axis=1)
    phase = np.where(loaded_l & loaded_r, "double support",
                     np.where(loaded_r, "single support on the right foot",
                              np.where(loaded_l, "single support on the left foot", "no contact")))
    walker = Walker(t=t, q=q, label="", forces=forces, phase=phase, leg_names=("right leg", "left leg"))
    obstacles: list[np.ndarray] = []
    if "bipgait.step_length_m" in custom and "bipgait.step_time_s" in custom:
        l_s, step_time = float(custom["bipgait.step_length_m"]), float(custom["bipgait.step_time_s"])
        obstacles = obstacle_polylines(robot, l_s, int(math.ceil((t[-1] + 1e-9) / step_time)))
    speed = custom.get("bipgait.speed_m_s")
    title = f"{Path(bag).name}" + (f": BIP at {float(speed):.3f} m/s" if speed else "") + ", real time"
    # the stream is half-open: its last sample holds for one interval
    duration = float(t[-1] + np.median(np.diff(t)))
    return walker, obstacles, title, duration


__all__ = [
    "ANIMATION_FILE", "DEFAULT_FPS", "ARROW_M_PER_WEIGHT", "Walker", "AnimationInfo",
    "frame_schedule", "obstacle_polylines", "walker_from_cycle", "write_animation",
    "write_gait_animation", "bag_walker", "phase_text", "gif_delays",
]
