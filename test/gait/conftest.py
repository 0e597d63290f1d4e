"""Shared fixtures of the gait tests: the cold solves at the paper's two speeds."""
import subprocess
import sys

import pytest

SPEEDS = (0.4, 1.3)


@pytest.fixture(scope="session")
def solved(tmp_path_factory):
    """{speed: (exit code, stdout, stderr, output dir)} of `bipgait solve --no-seeds` (cold,
    from guess.py) at 0.4 and 1.3 m/s, both in parallel in their own processes."""
    root = tmp_path_factory.mktemp("solve")
    procs = {v: subprocess.Popen([sys.executable, "-m", "bipgait_ros.cli", "solve", "--speed", str(v),
                                  "--no-seeds", "--out", str(root / f"v{v}")],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for v in SPEEDS}
    out = {}
    for v, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=1500)
        out[v] = (proc.returncode, stdout, stderr, root / f"v{v}")
    return out
