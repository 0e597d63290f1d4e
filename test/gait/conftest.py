"""Shared fixtures of the gait tests: a solver with the packaged seed table (the
session's `bipgait solve` runs, ``solved``, are in test/conftest.py)."""
import pytest

from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.seeds import find_seed_table
from bipgait_ros.gait.solve import GaitSolver
from bipgait_ros.model.robot import load_robot
from bipgait_ros.service.settings import packaged_robot_file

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

