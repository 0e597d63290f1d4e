"""The answer to "give me the gait at this speed", as plain data (no ROS).

:class:`~bipgait_ros.service.gait_service.GaitService` produces these; the ROS layer
copies them into ``GetGait.Response`` / ``ComputeGait.Result``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


@dataclass
class GaitAnswer:
    """What the service answers. ``success`` False: nothing but ``message`` is a result.

    ``figures`` holds the figures under their ROS field names (``step_length``,
    ``step_time``, ``j``, ``max_violation``, ``solve_time_s``, ...), ``peak_torque`` the
    peak |effort| per ROS joint name over the period, ``cycle`` the verified GaitCycle
    and ``period`` its RosPeriod (None unless ``success``), ``trajectory`` that period
    as the JointTrajectory serves it (resampled at ``trajectory_rate_hz``; the bag's
    ``trajectory`` topic holds the same), ``reason`` the failure's
    kind (``out_of_range``, ``infeasible``, ``solver_failure``, ``verification_failed``,
    ``cancelled``) when it failed.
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
    period: Any = None
    trajectory: Any = None
    key: Any = None
    reason: str = ""


def refusal(message: str, speed: Any = math.nan, reason: str = "") -> GaitAnswer:
    """A failed answer: nothing but the message (and the reason) is a result."""
    return GaitAnswer(success=False, message=message, speed=_as_float(speed), reason=reason)


def _as_float(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan
