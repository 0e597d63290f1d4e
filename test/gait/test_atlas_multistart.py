"""The gait atlas on a short sweep and the multi-start search, through the CLI (issue 6)."""
import json
import os
import subprocess
import sys

import pytest

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _bipgait(*args, timeout=900):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "bipgait_ros.cli", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


@pytest.fixture(scope="module")
def atlas(tmp_path_factory):
    out = tmp_path_factory.mktemp("atlas")
    # The paper's formulation: with the defaults (issue 11) a warm start of this sweep fell
    # back to a cold solve (all three verified; 2026-12-15, open, docs/RESULTS.md), which
    # is not what this test checks (that the sweep goes outward with warm starts).
    proc = _bipgait("atlas", "--speeds", "1.1:1.3:0.1", "--start-speed", "1.2", "--out", str(out),
                    "--formulation", "paper")
    assert proc.returncode == 0, proc.stderr
    return out, json.loads((out / "atlas.json").read_text())


def _rows(data):
    return data["rows"] if isinstance(data, dict) else data


def test_atlas_solves_the_sweep_outward_with_warm_starts(atlas):
    _, data = atlas
    rows = _rows(data)
    assert [round(r["speed"], 3) for r in rows] == [1.1, 1.2, 1.3]
    assert all(r["verified"] for r in rows)
    by_speed = {round(r["speed"], 3): r for r in rows}
    assert by_speed[1.2]["warm_from"] is None  # the cold start
    assert by_speed[1.1]["warm_from"] == pytest.approx(1.2)
    assert by_speed[1.3]["warm_from"] == pytest.approx(1.2)
    for r in rows:
        assert r["step_length"] == pytest.approx(r["speed"] * r["step_time"], rel=1e-9)  # eq. (52)
        assert r["step_time"] == pytest.approx(r["t_ds"] + r["t_ss"], rel=1e-9)
        assert r["solver"]["initial_guess"].startswith("warm" if r["warm_from"] else "cold")
    # faster walking costs more per metre in this range (atlas: minimum near 0.3-0.4 m/s)
    energy = [r["energy_per_meter"] for r in rows]
    assert energy[0] < energy[1] < energy[2]


def test_atlas_writes_its_plot(atlas):
    out, _ = atlas
    png = (out / "atlas.png").read_bytes()
    assert png.startswith(PNG_SIGNATURE) and len(png) > 20_000


def test_multistart_keeps_the_best_verified_start_and_reports_the_spread(tmp_path):
    # The paper's formulation at coarse knots: the search's bookkeeping is under test, and
    # six cold starts with the gait-quality defaults took 130 s at load 3-5.
    proc = _bipgait("solve", "--speed", "1.3", "--multistart", "--formulation", "paper",
                    "--knots-ds", "4", "--knots-ss", "6", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    gait = json.loads((tmp_path / "gait.json").read_text())
    ms = gait["multistart"]
    starts = ms["starts"]
    assert len(starts) == ms["spread"]["starts"] == 6
    verified = [s for s in starts if s["verified"]]
    assert ms["spread"]["verified"] == len(verified) >= 1
    best = min(s["J"] for s in verified)
    assert gait["J"] == pytest.approx(best, rel=1e-12)
    assert ms["spread"]["J_min"] == pytest.approx(best, rel=1e-12)
    assert ms["spread"]["J_max"] >= ms["spread"]["J_min"]
    assert {(s["guess"]["step_length"], s["guess"]["ds_share"]) for s in starts} == {
        (ls, ds) for ls in (0.35, 0.5, 0.65) for ds in (0.05, 0.15)}
