"""PNG figures of a solved step (bipgait_ros.export.plots) on the synthetic cycle."""
from __future__ import annotations

import dataclasses
import os

import matplotlib.image as mpimg
import numpy as np
import pytest

from bipgait_ros.export import files, plots
from bipgait_ros.model.kinematics import Kinematics

from synthetic_gait import (  # noqa: E402
    F1_HEEL, F1_TOE_SS, F2_TOE_DS, N, STEP_LENGTH, STEP_TIME, T_DS, U0,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
NAMES = ["stick_diagram.png", "torques.png", "ground_forces.png"]


@pytest.fixture(scope="module")
def written(cycle, tmp_path_factory):
    out = tmp_path_factory.mktemp("plots") / "nested" / "dir"     # created by write_plots
    return out, plots.write_plots(cycle, out)


def test_write_plots_returns_the_three_files_in_order(written):
    out, paths = written
    assert [p.name for p in paths] == NAMES
    assert all(p.parent == out and p.is_file() for p in paths)


def test_no_temporary_files_left(written):
    out, _ = written
    assert sorted(os.listdir(out)) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_valid_non_blank_png(written, name):
    out, _ = written
    path = out / name
    assert path.read_bytes()[:8] == PNG_MAGIC
    img = mpimg.imread(path)
    height, width = img.shape[:2]
    assert width > 500 and height > 300, img.shape
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    assert float(np.var(img[..., :3])) > 0.0
    # a real figure, not a near-empty canvas: a fair share of non-white pixels
    non_white = np.mean(np.any(img[..., :3] < 0.95, axis=-1))
    assert non_white > 0.02, non_white


def test_rewrite_replaces_files_and_leaks_no_figure(cycle, tmp_path):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    (tmp_path / "torques.png").write_bytes(b"old")
    paths = plots.write_plots(cycle, tmp_path)
    assert plt.get_fignums() == before
    assert (tmp_path / "torques.png").read_bytes()[:8] == PNG_MAGIC
    assert sorted(os.listdir(tmp_path)) == sorted(NAMES)
    assert [p.name for p in paths] == NAMES


def test_failed_write_leaves_no_temp_file_and_no_target(cycle, tmp_path, monkeypatch):
    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(files.os, "replace", boom)  # the shared atomic writer's rename
    with pytest.raises(OSError, match="disk full"):
        plots.write_plots(cycle, tmp_path)
    assert os.listdir(tmp_path) == []


def test_bad_cycle_shape_is_rejected(cycle, tmp_path):
    bad = dataclasses.replace(cycle, u=cycle.u[:, :5])
    with pytest.raises(ValueError, match="u has shape"):
        plots.write_plots(bad, tmp_path)


# -- the two-step period ----------------------------------------------------------------
def test_period_time_axis_and_ds_intervals(cycle):
    p = plots.two_step_period(cycle)
    assert p.t.shape == (2 * N - 1,)
    assert np.all(np.diff(p.t) > 0)
    assert p.t[0] == 0.0
    assert p.t[N - 1] == pytest.approx(STEP_TIME)
    assert p.t[-1] == pytest.approx(2 * STEP_TIME)
    assert p.step_time == pytest.approx(STEP_TIME)
    np.testing.assert_allclose(p.ds_intervals, [[0.0, T_DS], [STEP_TIME, STEP_TIME + T_DS]])
    assert list(p.step[:N]) == [0] * N and list(p.step[N:]) == [1] * (N - 1)
    np.testing.assert_array_equal(p.phase[N - 1 + 1:], np.asarray(cycle.phase)[1:])


def test_period_swaps_legs_and_shifts_x_in_step_2(cycle):
    p = plots.two_step_period(cycle)
    q, u, f = np.asarray(cycle.q), np.asarray(cycle.u), np.asarray(cycle.forces)
    # step 1 untouched
    np.testing.assert_array_equal(p.q[:N], q)
    np.testing.assert_array_equal(p.u[:N], u)
    np.testing.assert_array_equal(p.forces[:N], f)
    s2 = slice(N, None)                 # step 2 samples 1..N-1 of the cycle
    # trunk and hip height unchanged, hip x shifted by one step length
    np.testing.assert_allclose(p.q[s2, 0], q[1:, 0] + STEP_LENGTH)
    np.testing.assert_array_equal(p.q[s2, 1:3], q[1:, 1:3])
    # the right leg (leg 1 in step 1) is leg 2 in step 2, and vice versa
    np.testing.assert_array_equal(p.q[s2, 3:6], q[1:, 6:9])
    np.testing.assert_array_equal(p.q[s2, 6:9], q[1:, 3:6])
    np.testing.assert_array_equal(p.u[s2], u[1:][:, [3, 4, 5, 0, 1, 2]])
    np.testing.assert_array_equal(p.forces[s2, :4], f[1:, 4:8])
    np.testing.assert_array_equal(p.forces[s2, 4:], f[1:, 0:4])


def test_period_physical_meaning_on_synthetic_values(cycle):
    """Known synthetic values: right knee = u5 (mean 12) in step 1, u8 (mean 22) in step 2;
    the right foot carries leg 1's forces in step 1 and leg 2's in step 2."""
    p = plots.two_step_period(cycle)
    first, second = p.t < STEP_TIME - 1e-9, p.t > STEP_TIME + 1e-9
    # the synthetic torques are U0 (1 + 0.1 sin): means over a full step are U0
    assert np.mean(p.u[first, 1]) == pytest.approx(U0[1], rel=1e-2)
    assert np.mean(p.u[second, 1]) == pytest.approx(U0[4], rel=1e-2)
    assert np.mean(p.u[first, 3]) == pytest.approx(U0[3], rel=1e-2)
    assert np.mean(p.u[second, 3]) == pytest.approx(U0[0], rel=1e-2)
    ds2 = second & (p.t < STEP_TIME + T_DS - 1e-9)
    ss2 = second & (p.t > STEP_TIME + T_DS + 1e-9)
    # step 2 DS: right foot is the rear foot (leg 2): toe force only
    np.testing.assert_allclose(p.forces[ds2, 2:4], np.broadcast_to(F2_TOE_DS, (ds2.sum(), 2)))
    np.testing.assert_allclose(p.forces[ds2, 0:2], 0.0)
    # step 2 SS: right foot in the air, left foot (leg 1) heel + toe carry the load
    np.testing.assert_allclose(p.forces[ss2, 0:4], 0.0)
    left_normal = p.forces[ss2, 5] + p.forces[ss2, 7]
    np.testing.assert_allclose(left_normal, F1_HEEL[1] + F1_TOE_SS[1])


def test_body_points_come_from_kinematics(cycle):
    kin = Kinematics(cycle.robot)
    rows = [0, N // 3, N - 1]
    pts = plots.body_points(cycle.robot, np.asarray(cycle.q)[rows])
    for i, k in enumerate(rows):
        qk = np.asarray(cycle.q)[k]
        for leg in (1, 2):
            for name, fn in (("knee", kin.knee), ("ankle", kin.ankle), ("heel", kin.heel),
                             ("toe", kin.toe)):
                expect = np.array(fn(qk, leg)).ravel()
                np.testing.assert_allclose(pts[f"{name}{leg}"][i], expect, atol=1e-12)
        np.testing.assert_allclose(pts["hip"][i], qk[:2])
        top = qk[:2] + cycle.robot.trunk.length * np.array([np.cos(qk[2]), np.sin(qk[2])])
        np.testing.assert_allclose(pts["trunk_top"][i], top, atol=1e-12)


def test_stick_frames_are_regular_and_mark_double_support(cycle):
    t = np.asarray(cycle.t)
    idx, ds, interval = plots._frame_indices(cycle, t)
    assert idx[0] == 0 and idx[-1] == N - 1
    assert len(idx) <= plots.MAX_FRAMES + 2
    assert ds.sum() >= 2                           # at least two thick DS frames
    assert np.all(t[idx[ds]] <= T_DS + 1e-9) and np.all(t[idx[~ds]] > T_DS)
    regular = np.diff(t[idx[~ds]])
    np.testing.assert_allclose(regular, interval, atol=1.5e-3)
