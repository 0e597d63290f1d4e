"""Shared fixtures of the gait tests: a solver with the packaged seed table, and the
paper's formulation at coarse knots solved at 1.3 m/s (the session's `bipgait solve`
runs, ``solved``, are in test/conftest.py)."""
import dataclasses

import pytest

from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.gait.pipeline import solve_and_verify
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


COARSE_PAPER = GaitOptions.paper(knots_ds=4, knots_ss=6, quadrature_per_interval=5)
"""The reference of test_variants.py and test_quality.py (their COARSE: longer intervals,
more Gauss points), solved once for both at 1.3 m/s."""


@pytest.fixture(scope="session")
def paper_coarse(robot):
    """The verified optimum (GaitResult) of COARSE_PAPER at 1.3 m/s from the cold guess:
    the baseline both test_variants.py and test_quality.py compare with (one solve for
    the two modules; each checks that its own COARSE options are these)."""
    return solve_and_verify(GaitSolver(robot, COARSE_PAPER), 1.3)


@pytest.fixture(scope="session")
def from_paper_coarse(paper_coarse):
    """``start(options)``: paper_coarse's optimum as the warm start of a solver of
    ``options``, COARSE_PAPER with one option changed (the same knots, so the same
    unknowns; its multipliers are dropped, as the constraints differ). Used where it
    reaches the optimum of the cold guess (the same J to 1e-9 in a fraction of the
    iterations; see the tests that use it); a failed warm start falls back to the cold
    guess (solve_and_verify's retry_cold)."""
    def start(options: GaitOptions):
        return dataclasses.replace(paper_coarse.solution, options=options, lam_x=None, lam_g=None)
    return start
