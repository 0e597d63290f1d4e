"""The simulation tests need the optional extra 'sim' (mujoco) and served gaits."""
from __future__ import annotations

import pytest

pytest.importorskip("mujoco")


@pytest.fixture(scope="session")
def served(walk_planner):
    """speed -> the verified gait with the default options (GaitResult), as ``bipgait
    solve`` and the node get it: re-solved from the packaged seed table's entry (0-1
    iterations) and re-verified on the 1 kHz grid; solved once per speed and session, by
    the session's walk planner (test/conftest.py), whose cycles are these."""
    return walk_planner.cycle


@pytest.fixture(scope="session")
def cycle_04(served):
    """The verified 0.4 m/s gait (default options)."""
    return served(0.4).cycle
