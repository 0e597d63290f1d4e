"""bipgait sweep interrupted (Ctrl-C) and started again with the same arguments solves only
what is missing (issue 15). One variant, five speeds, one worker, gait plots on: the
interrupt lands after the cold middle speed, while the next one is solved or plotted."""
import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd

ARGS = ["sweep", "--vary", "limits.torque.hip=380", "--speeds", "0.8:1.2:0.1", "--knots-ds", "4",
        "--knots-ss", "6", "--formulation", "paper", "--workers", "1"]
"""The paper's formulation: the machinery of a resumed sweep is under test, and cold solves
at 0.9-1.1 m/s with the gait-quality defaults made this test take 380 s at load 5-7. Its
solves take about a second, so five speeds: with three, all had settled before the
interrupt landed."""


def _start(out, **kw):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "bipgait_ros.cli", *ARGS, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, **kw)


def _rows(out):
    return {p.parent.name: p for p in out.glob("variants/*/v*/row.json")}


def test_an_interrupted_sweep_resumes_with_only_the_missing_speeds(tmp_path):
    out = tmp_path / "out"
    proc = _start(out)
    deadline = time.monotonic() + 600
    while not _rows(out):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no speed settled within 600 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)  # Ctrl-C
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted; every settled speed is kept" in err
    before = {name: (p.stat().st_mtime_ns, p.read_text()) for name, p in _rows(out).items()}
    assert "v1.000" in before and len(before) < 5  # the cold middle speed first
    table = pd.read_parquet(out / "sweep.parquet")
    assert len(table) == 5
    assert set(table.loc[~table["verified"], "failure_reason"]) == {"missing"}

    proc = _start(out)
    stdout, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err
    assert f"5 of 5 verified; solved {5 - len(before)} this run" in stdout
    after = _rows(out)
    assert set(after) == {"v0.800", "v0.900", "v1.000", "v1.100", "v1.200"}
    for name, (mtime, text) in before.items():  # settled speeds were not solved again
        assert after[name].stat().st_mtime_ns == mtime and after[name].read_text() == text
    rows = {name: json.loads(p.read_text()) for name, p in after.items()}
    assert all(r["verified"] for r in rows.values())
    assert rows["v0.900"]["warm_from"] == 1.0  # warm from the speed the first run solved
    # every gait directory as `bipgait solve` writes it, and no debris of the killed writes
    for gdir in (p.parent for p in after.values()):
        assert {p.name for p in gdir.iterdir()} == {"gait.json", "samples.csv", "solution.json", "row.json",
                                                     "stick_diagram.png", "torques.png", "ground_forces.png"}
    table = pd.read_parquet(out / "sweep.parquet")
    assert table["verified"].all() and len(table) == 5
    assert (out / "sweep_vs_speed.png").is_file()
