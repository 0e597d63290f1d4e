"""The node's settings as plain data: defaults, checks and where the files are.

The ROS parameters of ``config/bipgait_node.yaml`` map one to one onto
:class:`ServiceSettings`; the command line can build the same value without ROS.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, fields
from pathlib import Path

from bipgait_ros.resources import (  # noqa: F401 - re-exported for the service's users
    PACKAGE,
    packaged_config_candidates,
    packaged_config_file,
    packaged_robot_file,
)


class InvalidSettings(ValueError):
    """Settings the service cannot run with; ``str()`` says which and what is valid."""


QUALITY_FIELDS = ("formulation", "swing_clearance", "clearance_height", "clearance_window",
                  "clearance_backoff", "contact_backoff", "min_double_support", "max_normal_force")
"""Settings that choose the NLP's gait-quality constraints (GaitOptions fields and the preset)."""

FORMULATIONS = ("quality", "paper")

PERIOD_SAMPLE_RATE_HZ = 1000.0
"""The rate a served gait period is sampled at (the 1 kHz verification grid of
``gait.verify.sample_and_verify``): the highest ``trajectory_rate_hz``."""


MAX_SPEED = 10.0
"""The fastest max_speed accepted, m/s (the atlas reaches 1.6 m/s; walking ends near 3)."""
MAX_STREAM_RATE_HZ = 10_000.0
"""The fastest stream served (ten times the period's 1 kHz samples, interpolated)."""
MAX_BAG_PERIODS = 100
"""The most periods one bag records (100 periods at 1 kHz: about 650 000 messages)."""


@dataclass(frozen=True)
class ServiceSettings:
    """What the node is configured with (same names as its ROS parameters).

    Empty strings mean "the default": ``robot_file`` the packaged ``config/bip.yaml``,
    ``cache_dir`` ``$XDG_CACHE_HOME/bipgait_ros`` (``~/.cache/bipgait_ros``),
    ``bag_dir`` ``<cache_dir>/bags``. Use the ``resolved_*`` methods for real paths.
    ``stream_rate_hz`` is the rate of the streams and of the bags' stream topics,
    ``trajectory_rate_hz`` the point rate of the served JointTrajectory (response,
    latched ``~/trajectory`` and the bags' ``trajectory``).
    """

    min_speed: float = 0.1
    max_speed: float = 2.0
    robot_file: str = ""
    cache_dir: str = ""
    bag_dir: str = ""
    stream_rate_hz: float = 200.0
    trajectory_rate_hz: float = 100.0
    knots_ds: int = 5
    knots_ss: int = 9
    max_iter: int = 3000
    # The gait-quality options of GaitOptions (docs/MODEL.md); formulation "paper"
    # replaces the fields PAPER_FORMULATION names by the paper's constraints.
    formulation: str = "quality"
    swing_clearance: str = "profile"
    clearance_height: float = 0.02
    clearance_window: float = 0.25
    clearance_backoff: float = 0.003
    contact_backoff: float = 5.0
    min_double_support: float = 0.05
    max_normal_force: float = 2.0
    solver_workers: int = 1
    prewarm_speeds: tuple = ()
    stream_on_success: bool = True
    bag_periods: int = 1
    max_queued_solves: int = 16
    seed_dir: str = ""  # a `bipgait sweep` output: its gaits of this robot file seed the cache
    # Walking (docs/WALKING.md): the walk's worker (its step NLPs built) started with the
    # node, not by the first speed command; transitions from these speeds to their 0.1 m/s
    # neighbours are solved (or read from <cache_dir>/steps) at start-up; the largest speed
    # change one transition step is asked to make; how long a speed command may wait for its steps.
    walk_worker_at_start: bool = True
    walk_prewarm_speeds: tuple = ()
    walk_max_speed_change: float = 0.2
    walk_solve_timeout_s: float = 600.0

    # Parameters that define the solver, files or worker processes: fixed at start-up
    # (ROS read_only); the others may change while the node runs.
    READ_ONLY = ("robot_file", "cache_dir", "bag_dir", "knots_ds", "knots_ss", "max_iter",
                 "solver_workers", "prewarm_speeds", "seed_dir", "walk_worker_at_start", "walk_prewarm_speeds",
                 "walk_max_speed_change", "walk_solve_timeout_s") + QUALITY_FIELDS

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def check(self) -> "ServiceSettings":
        """Return self if usable, else raise :class:`InvalidSettings`."""
        for name in ("min_speed", "max_speed", "stream_rate_hz"):
            value = getattr(self, name)
            if not _positive_finite(value):
                raise InvalidSettings(f"{name} = {value!r} must be a positive finite number")
        if self.max_speed > MAX_SPEED:
            raise InvalidSettings(f"max_speed = {self.max_speed!r} is above {MAX_SPEED:g} m/s, "
                                  f"beyond any walking gait; 0 < min_speed <= max_speed <= "
                                  f"{MAX_SPEED:g}")
        if self.stream_rate_hz > MAX_STREAM_RATE_HZ:
            raise InvalidSettings(f"stream_rate_hz = {self.stream_rate_hz!r} is above "
                                  f"{MAX_STREAM_RATE_HZ:g} Hz; 0 < stream_rate_hz <= "
                                  f"{MAX_STREAM_RATE_HZ:g}")
        rate = self.trajectory_rate_hz
        if not (_positive_finite(rate) and rate <= PERIOD_SAMPLE_RATE_HZ):
            raise InvalidSettings(
                f"trajectory_rate_hz = {rate!r} is out of range: it must be a number with "
                f"0 < trajectory_rate_hz <= {PERIOD_SAMPLE_RATE_HZ:g} Hz (at most the "
                "period's own sample rate)")
        if self.min_speed > self.max_speed:
            raise InvalidSettings(
                f"min_speed = {self.min_speed} is above max_speed = {self.max_speed}; "
                "min_speed must not exceed max_speed")
        for name, low in (("knots_ds", 1), ("knots_ss", 1), ("max_iter", 1),
                          ("solver_workers", 1), ("bag_periods", 1),
                          ("max_queued_solves", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise InvalidSettings(f"{name} = {value!r} must be an integer >= {low}")
        if self.bag_periods > MAX_BAG_PERIODS:
            raise InvalidSettings(f"bag_periods = {self.bag_periods} is above {MAX_BAG_PERIODS}; "
                                  f"1 <= bag_periods <= {MAX_BAG_PERIODS}")
        if not isinstance(self.stream_on_success, bool):
            raise InvalidSettings(
                f"stream_on_success = {self.stream_on_success!r} must be true or false")
        if self.formulation not in FORMULATIONS:
            raise InvalidSettings(f"formulation = {self.formulation!r} must be one of {FORMULATIONS}")
        try:
            self.gait_options()
        except ValueError as exc:
            raise InvalidSettings(str(exc)) from exc
        for name in ("prewarm_speeds", "walk_prewarm_speeds"):
            for v in getattr(self, name):
                if not (isinstance(v, (int, float)) and math.isfinite(v)
                        and self.min_speed <= v <= self.max_speed):
                    raise InvalidSettings(
                        f"{name} holds {v!r}; each must lie in [min_speed, max_speed] = "
                        f"[{self.min_speed}, {self.max_speed}] m/s")
        for name in ("walk_max_speed_change", "walk_solve_timeout_s"):
            if not _positive_finite(getattr(self, name)):
                raise InvalidSettings(f"{name} = {getattr(self, name)!r} must be a positive finite number")
        return self

    def gait_options(self):
        """The solver options these settings name (a ``GaitOptions``)."""
        from bipgait_ros.gait.nlp import PAPER_FORMULATION, GaitOptions

        quality = {name: getattr(self, name) for name in QUALITY_FIELDS[1:]}
        if self.formulation == "paper":
            quality.update(PAPER_FORMULATION)
        return GaitOptions(knots_ds=self.knots_ds, knots_ss=self.knots_ss, max_iter=self.max_iter, **quality)

    def resolved_robot_file(self) -> Path:
        return Path(self.robot_file).expanduser() if self.robot_file else packaged_robot_file()

    def resolved_cache_dir(self) -> Path:
        if self.cache_dir:
            return Path(self.cache_dir).expanduser()
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        return Path(base) / PACKAGE

    def resolved_bag_dir(self) -> Path:
        return Path(self.bag_dir).expanduser() if self.bag_dir else self.resolved_cache_dir() / "bags"


def _positive_finite(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0)


def load_robot_for(settings: ServiceSettings):
    """Load and validate the robot the settings name (a ``RobotParams``)."""
    from bipgait_ros.model import load_robot

    return load_robot(settings.resolved_robot_file())
