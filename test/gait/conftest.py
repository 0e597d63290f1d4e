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
    """{run: (exit code, stdout, stderr, output dir)} of `bipgait solve --no-seeds` (cold,
    from guess.py) at 0.4 and 1.3 m/s with the defaults and at 0.4 m/s with the paper's
    formulation (key PAPER), all in parallel in their own processes."""
    root = tmp_path_factory.mktemp("solve")
    runs = {**{v: ("--speed", str(v)) for v in SPEEDS}, PAPER: ("--speed", "0.4", "--formulation", "paper")}
    procs = {v: subprocess.Popen([sys.executable, "-m", "bipgait_ros.cli", "solve", *args,
                                  "--no-seeds", "--out", str(root / f"v{v}")],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for v, args in runs.items()}
    out = {}
    for v, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=1500)
        out[v] = (proc.returncode, stdout, stderr, root / f"v{v}")
    return out
