"""The simulation tests need the optional extra 'sim' (mujoco) and one served gait."""
from __future__ import annotations

import pytest

pytest.importorskip("mujoco")


@pytest.fixture(scope="session")
def cycle_04(robot):
    """The verified 0.4 m/s gait (default options), solved once for the session."""
    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.pipeline import solve_and_verify
    from bipgait_ros.gait.solve import GaitSolver

    return solve_and_verify(GaitSolver(robot, GaitOptions()), 0.4).cycle
