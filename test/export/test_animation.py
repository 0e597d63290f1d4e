"""animation.gif: real time (frame count and total delay equal the gait's period at the
chosen fps), several walkers in one picture, clear errors on bad input."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from bipgait_ros.export.animation import (ANIMATION_FILE, Walker, frame_schedule, gif_delays,
                                          walker_from_cycle, write_animation,
                                          write_gait_animation)


def _gif_frames(path):
    """(number of frames, total delay in ms, frame size) as a GIF reader sees them."""
    delays = gif_delays(path)
    with Image.open(path) as im:
        return len(delays), sum(delays), im.size


def test_gait_animation_lasts_one_period_in_real_time(cycle, tmp_path):
    info = write_gait_animation(cycle, tmp_path, fps=25)
    period = 2.0 * cycle.step_time
    n, total_ms, size = _gif_frames(tmp_path / ANIMATION_FILE)
    assert n == info.n_frames == round(period * 25)
    assert total_ms == pytest.approx(1000.0 * period, abs=5.0)
    # frames at k / fps from the period's start, the last one before its end
    assert np.allclose(info.times, np.arange(n) / 25.0)
    assert info.times[-1] < period
    assert size[0] == 640


@pytest.mark.parametrize("duration, fps, frames, total_ms", [
    (0.884, 25, 22, 880),      # 1.3 m/s-like period: 22 frames of 40 ms
    (2.52, 25, 63, 2520),
    (0.91, 20, 19, 910),      # the last frame shortened: 18 x 50 ms + 10 ms
    (1.0, 50, 50, 1000),
])
def test_frame_schedule_is_real_time_to_the_centisecond(duration, fps, frames, total_ms):
    times, delays = frame_schedule(duration, fps)
    assert len(delays) == len(times) == frames
    assert sum(delays) == total_ms
    assert all(d % 10 == 0 and 0 < d <= 1000 // fps for d in delays)
    assert np.allclose(np.diff(times), 1.0 / fps)


def test_two_walkers_drawn_together(cycle, tmp_path):
    ref = walker_from_cycle(cycle, label="reference")
    # a second biped: the same motion 0.3 m behind, no forces, its own time grid and phase
    t2 = np.linspace(0.0, 0.6, 31)
    q2 = np.column_stack([np.interp(t2, ref.t, ref.q[:, j]) for j in range(9)])
    q2[:, 0] -= 0.3
    sim = Walker(t=t2, q=q2, label="simulated", phase=np.array(["slipping"] * 31))
    path = tmp_path / "two.gif"
    view = (-0.8, 1.8, -0.1, 1.6)
    info = write_animation(path, cycle.robot, [ref, sim], fps=10, duration=1.0, view=view)
    n, total_ms, _ = _gif_frames(path)
    assert n == info.n_frames == 10 and total_ms == 1000
    # the second walker's pixels differ from a picture with the reference alone
    write_animation(tmp_path / "one.gif", cycle.robot, [ref], fps=10, duration=1.0, view=view)
    with Image.open(path) as a, Image.open(tmp_path / "one.gif") as b:
        a.seek(3)
        b.seek(3)
        diff = np.asarray(a.convert("RGB"), dtype=int) - np.asarray(b.convert("RGB"), dtype=int)
    assert np.count_nonzero(np.abs(diff).sum(axis=2)) > 500


def test_bad_input_is_refused_with_what_is_valid(cycle, tmp_path):
    ref = walker_from_cycle(cycle)
    with pytest.raises(ValueError, match="fps must divide 100"):
        write_animation(tmp_path / "x.gif", cycle.robot, [ref], fps=30)
    with pytest.raises(ValueError, match=r"q must have shape .* = \(3, 9\)"):
        Walker(t=[0.0, 0.1, 0.2], q=np.zeros((3, 7)))
    with pytest.raises(ValueError, match="strictly increasing"):
        Walker(t=[0.0, 0.0], q=np.zeros((2, 9)))
    with pytest.raises(ValueError, match="forces must have shape"):
        Walker(t=[0.0, 0.1], q=np.zeros((2, 9)), forces=np.zeros((2, 6)))
    with pytest.raises(ValueError, match="at least one Walker"):
        write_animation(tmp_path / "x.gif", cycle.robot, [])
    assert not (tmp_path / "x.gif").exists()
