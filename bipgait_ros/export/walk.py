"""Everything ``bipgait walk`` writes for a walk (``gait.walk.Walk``).

* ``steps/step_NNN/gait.json`` and ``samples.csv``: each step as ``bipgait solve`` writes
  a cycle (same figures plus kind and speeds; samples in that step's paper coordinates);
* ``walk.json``: per step kind, speeds, step length, durations, J, energy, junction
  mismatches with the step before, solver figures; the walk's verification;
* ``walk_bag/``: one rosbag2 MCAP bag of the whole walk, one pass (not looping);
* ``walk.png``: speeds and step lengths per step, joints, efforts and normal forces over
  the walk with the junctions marked;
* ``animation.gif``: the whole walk in real time, drawn from the bag (what a replay
  streams), as ``bipgait animate`` draws a gait bag.
"""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from bipgait_ros.export.animation import ANIMATION_FILE, bag_walker, write_animation
from bipgait_ros.export.bag import write_gait_bag
from bipgait_ros.export.files import atomic_write_text, write_gait_json, write_samples_csv
from bipgait_ros.export.plots import write_walk_plot
from bipgait_ros.export.ros_convention import ros_period_from_walk

BAG_NAME = "walk_bag"


def write_walk(walk, out_dir, *, rate_hz: float = 200.0, extra: dict | None = None,
               animation: bool = True) -> dict:
    """Write the walk's files into ``out_dir`` (``animation``: also animation.gif);
    returns walk.json's content."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for k, step in enumerate(walk.steps):
        folder = out / "steps" / f"step_{k:03d}"
        folder.mkdir(parents=True, exist_ok=True)
        step.solution.notes.update({"kind": step.kind, "from_speed": step.from_speed, "to_speed": step.to_speed})
        write_gait_json(folder / "gait.json", step, step.solution)
        write_samples_csv(folder / "samples.csv", step)
    rows = walk.summary()
    period = ros_period_from_walk(walk.steps, walk.x_offsets)
    bag = write_gait_bag(period, out, BAG_NAME, rate_hz=rate_hz, start_time_ns=0, loop=False,
                         custom_data={"bipgait.walk_steps": str(len(walk.steps)),
                                      "bipgait.walk_kinds": " ".join(s.kind for s in walk.steps)})
    write_walk_plot(rows, period, out)
    if animation:
        robot = walk.steps[0].robot
        walker, _, _, duration = bag_walker(bag, robot)
        kinds = Counter(s.kind for s in walk.steps)
        write_animation(out / ANIMATION_FILE, robot, [walker], duration=duration,
                        title=f"walk of {len(walk.steps)} steps ("
                        + ", ".join(f"{n} {kind}" for kind, n in kinds.items()) + "), real time")
    content = {**(extra or {}), "verification": walk.verify(), "duration_s": walk.duration,
               "distance_m": float(walk.x_offsets[-1] + walk.steps[-1].step_length), "bag": str(bag),
               "model_sha256": walk.steps[0].robot.source_sha256, "steps": rows}
    atomic_write_text(out / "walk.json", json.dumps(content, indent=2) + "\n")
    return content
