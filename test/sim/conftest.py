"""The simulation tests need the optional extra 'sim' (mujoco) and served gaits."""
from __future__ import annotations

import pytest

pytest.importorskip("mujoco")


@pytest.fixture(scope="session")
def served(robot):
    """speed -> the verified gait with the default options (GaitResult), as ``bipgait
    solve`` and the node get it: re-solved from the packaged seed table's entry (0-1
    iterations) and re-verified on the 1 kHz grid; solved once per speed and session."""
    from bipgait_ros.gait.nlp import GaitOptions
    from bipgait_ros.gait.pipeline import solve_and_verify
    from bipgait_ros.gait.seeds import find_seed_table
    from bipgait_ros.gait.solve import GaitSolver

    solver = GaitSolver(robot, GaitOptions())
    table, _ = find_seed_table(robot.source_sha256, solver.options, solver.nlp)
    results = {}

    def get(speed: float):
        if speed not in results:
            results[speed] = solve_and_verify(solver, speed, seeds=table)
        return results[speed]
    return get


@pytest.fixture(scope="session")
def cycle_04(served):
    """The verified 0.4 m/s gait (default options)."""
    return served(0.4).cycle
