"""Shared fixtures of the gait tests: the cold solves at the paper's two speeds, and the
0.4 m/s solve with the paper's formulation."""
import subprocess
import sys

import pytest

SPEEDS = (0.4, 1.3)
PAPER = "paper"
"""The third run of the session: 0.4 m/s with --formulation paper."""


@pytest.fixture(scope="session")
def solved(tmp_path_factory):
    """{run: (exit code, stdout, stderr, output dir)} of `bipgait solve` at 0.4 m/s cold
    (--no-seeds, from guess.py) with the defaults and with the paper's formulation (key
    PAPER), and at 1.3 m/s from the packaged seed table, all in parallel in their own
    processes. 1.3 m/s is not solved cold here: with the gait-quality defaults that solve
    took over 10 minutes of CPU on an idle core (2026-12-17), and two cold runs end in
    different local optima (RESULTS.md); 0.4 m/s cold takes 1-2 minutes."""
    root = tmp_path_factory.mktemp("solve")
    runs = {0.4: ("--speed", "0.4", "--no-seeds"), 1.3: ("--speed", "1.3"),
            PAPER: ("--speed", "0.4", "--formulation", "paper", "--no-seeds")}
    procs = {v: subprocess.Popen([sys.executable, "-m", "bipgait_ros.cli", "solve", *args,
                                  "--out", str(root / f"v{v}")],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for v, args in runs.items()}
    out = {}
    for v, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=1500)
        out[v] = (proc.returncode, stdout, stderr, root / f"v{v}")
    return out
