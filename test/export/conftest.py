"""Fixtures of the export tests: the synthetic cycle of synthetic_gait.py and its period."""
from __future__ import annotations

import pytest

from synthetic_gait import make_cycle


@pytest.fixture(scope="session")
def cycle():
    return make_cycle()


@pytest.fixture(scope="session")
def period(cycle):
    from bipgait_ros.export.ros_convention import ros_period_from_cycle

    return ros_period_from_cycle(cycle)
