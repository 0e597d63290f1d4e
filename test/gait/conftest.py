"""Shared fixtures of the gait tests: the cold solves at the paper's two speeds, the
0.4 m/s solve with the paper's formulation, and a solver with the packaged seed table."""
import subprocess
import sys

import pytest

from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.seeds import find_seed_table
from bipgait_ros.gait.solve import GaitSolver
from bipgait_ros.model.robot import load_robot
from bipgait_ros.service.settings import packaged_robot_file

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


@pytest.fixture(scope="module")
def solver():
    """A solver of the packaged robot with the default options (a module may define its own)."""
    return GaitSolver(load_robot(packaged_robot_file()), GaitOptions())


@pytest.fixture(scope="module")
def table(solver):
    """The packaged seed table (gait/seeds.py) for ``solver``."""
    table, note = find_seed_table(solver.robot.source_sha256, solver.options, solver.nlp)
    assert table is not None, f"the packaged seed table does not fit config/bip.yaml and the default options " \
                              f"({note}): regenerate it with `bipgait seeds --out bipgait_ros/data/seeds`"
    return table
