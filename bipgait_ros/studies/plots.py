"""Plots of a design study, from its table rows (:func:`bipgait_ros.studies.store.table_rows`).

* ``sweep_vs_speed.png``: energy per metre, step length and the peak hip, knee and ankle
  torques (the larger of the two legs') against speed, one line per variant; speeds
  without a verified optimum are left out of a variant's line.
* ``heatmap_energy_per_meter_v0.800.png``: energy per metre at one speed over the first
  two varied fields, one panel per combination of the other varied fields; cells without
  a verified optimum are grey and marked x.

Drawn on the Agg canvas and written atomically, as :mod:`bipgait_ros.export.plots`.
"""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bipgait_ros.export.plots import _save
from bipgait_ros.studies.store import gait_dir_name

SPEED_FILE = "sweep_vs_speed.png"
JOINT_PEAKS = (("hip", "u4", "u7"), ("knee", "u5", "u8"), ("ankle", "u6", "u9"))


def heatmap_file(speed: float) -> str:
    return f"heatmap_energy_per_meter_{gait_dir_name(speed)}.png"


def _label(params: dict) -> str:
    return ", ".join(f"{'.'.join(p.split('.')[-2:])}={v:g}" for p, v in params.items())


def speed_figure(rows: list[dict], paths: list[str]) -> Figure:
    """Energy per metre, step length and peak torques against speed, a line per variant."""
    panels = [("energy_per_meter", "energy per metre (J/m)"), ("step_length", "step length (m)")]
    panels += [(joint, f"peak |{joint} torque| (N m)") for joint, _, _ in JOINT_PEAKS]
    fig = Figure(figsize=(10, 13), constrained_layout=True)
    axes = fig.subplots(len(panels), 1, sharex=True)
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    # colour, marker and dash all vary, so that variants with the same optimum stay visible
    styles = [(f"C{k % 10}", "osD^v<>ph*"[k % 10], ("-", "--", ":", "-.")[k % 4]) for k in range(len(variants))]
    for variant, (colour, marker, dash) in zip(variants, styles):
        ok = sorted((r for r in rows if r["variant"] == variant and r["verified"]), key=lambda r: r["speed"])
        if not ok:
            continue
        speeds = [r["speed"] for r in ok]
        label = _label({p: ok[0][p] for p in paths})
        for ax, (key, _) in zip(axes, panels):
            peaks = next(((a, b) for j, a, b in JOINT_PEAKS if j == key), None)
            values = ([max(r[f"peak_torque.{peaks[0]}"], r[f"peak_torque.{peaks[1]}"]) for r in ok]
                      if peaks else [r[key] for r in ok])
            ax.plot(speeds, values, linestyle=dash, marker=marker, color=colour, ms=4, label=label)
    for ax, (_, ylabel) in zip(axes, panels):
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("walking speed (m/s)")
    if axes[0].lines:
        axes[0].legend(fontsize=7, ncol=2)
    n_ok, n = sum(bool(r["verified"]) for r in rows), len(rows)
    fig.suptitle(f"Design study: {len(variants)} variants, {n_ok} of {n} (variant, speed) verified")
    return fig


def heatmap_figure(rows: list[dict], axes_values: list[tuple[str, list[float]]], speed: float) -> Figure:
    """Energy per metre at ``speed`` over the first two varied fields (x, y), one panel
    per combination of the others. ``axes_values``: (dotted path, its values) per field."""
    (xp, xs), (yp, ys), *others = axes_values
    at_speed = [r for r in rows if gait_dir_name(r["speed"]) == gait_dir_name(speed)]
    combos = list(itertools.product(*(vals for _, vals in others))) or [()]
    fig = Figure(figsize=(5.5 * len(combos), 4.8), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(1, len(combos)))
    grids = []
    for combo in combos:
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in at_speed:
            if r["verified"] and all(r[p] == v for (p, _), v in zip(others, combo)):
                grid[ys.index(r[yp]), xs.index(r[xp])] = r["energy_per_meter"]
        grids.append(grid)
    finite = np.concatenate([g[np.isfinite(g)] for g in grids])
    vmin, vmax = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
    for ax, combo, grid in zip(axes, combos, grids):
        ax.set_facecolor("0.8")
        image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", vmin=vmin, vmax=vmax,
                          extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5))
        for (i, j), value in np.ndenumerate(grid):
            ax.text(j, i, "x" if np.isnan(value) else f"{value:.0f}", ha="center", va="center",
                    color="red" if np.isnan(value) else "white", fontsize=8)
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
        ax.set_xlabel(xp)
        ax.set_ylabel(yp)
        if combo:
            ax.set_title(", ".join(f"{p}={v:g}" for (p, _), v in zip(others, combo)), fontsize=9)
    fig.colorbar(image, ax=list(axes), label="energy per metre (J/m)")
    fig.suptitle(f"Energy per metre at {speed:.3f} m/s (x: no verified optimum)")
    return fig


def write_study_plots(rows: list[dict], study, heatmap_speed: float | None = None) -> list[Path]:
    """sweep_vs_speed.png, and the heat map if two or more fields are varied."""
    out = Path(study.out)
    paths = [v.path for v in study.varies]
    written = [_save(speed_figure(rows, paths), out / SPEED_FILE)]
    if len(study.varies) >= 2:
        speed = study.start_speed if heatmap_speed is None else heatmap_speed
        axes_values = [(v.path, list(v.values)) for v in study.varies]
        written.append(_save(heatmap_figure(rows, axes_values, speed), out / heatmap_file(speed)))
    return written
