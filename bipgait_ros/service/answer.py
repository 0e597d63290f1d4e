"""The answer to "give me the gait at this speed", as plain data.

:func:`answer_gait_request` is what the node's ``~/get_gait`` calls: it checks the
request and hands a valid one to :func:`solve_gait`. Until the optimiser exists,
:func:`solve_gait` answers that it cannot solve; it never pretends to return a gait.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from bipgait_ros.service.requests import InvalidRequest, check_speed, fmt_speed
from bipgait_ros.service.settings import ServiceSettings

NO_OPTIMISER = "no optimiser is installed yet"


@dataclass
class GaitAnswer:
    """What the service answers. ``success`` False: nothing but ``message`` is a result.

    ``figures`` holds the gait.json figures by name (``step_length``, ``step_time``,
    ...), ``peak_torque`` the peak |u| per ROS joint name, ``cycle`` the solved
    GaitCycle (None unless ``success``).
    """

    success: bool
    message: str
    speed: float = math.nan
    from_cache: bool = False
    warm_started: bool = False
    bag_path: str = ""
    figures: dict[str, float] = field(default_factory=dict)
    peak_torque: dict[str, float] = field(default_factory=dict)
    cycle: Any = None


def answer_gait_request(
    speed: float, recompute: bool, settings: ServiceSettings
) -> GaitAnswer:
    """Check the request against ``settings`` and solve it, or say what is wrong."""
    try:
        v = check_speed(speed, settings.min_speed, settings.max_speed)
    except InvalidRequest as exc:
        return GaitAnswer(success=False, message=str(exc), speed=_as_float(speed))
    return solve_gait(v, recompute=recompute, settings=settings)


def solve_gait(speed: float, *, recompute: bool, settings: ServiceSettings) -> GaitAnswer:
    """Solve (or fetch from the cache) the optimal gait at a valid ``speed``.

    Placeholder until the optimiser lands: always answers ``success`` False.
    """
    return GaitAnswer(
        success=False,
        message=(
            f"{NO_OPTIMISER}: speed {fmt_speed(speed)} m/s is valid, but this build of "
            "bipgait_ros has no gait optimiser, so it cannot compute a gait"
        ),
        speed=speed,
    )


def _as_float(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan
