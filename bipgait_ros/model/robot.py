"""The robot as data, loaded from one YAML file (``config/bip.yaml``).

Like Pinocchio's ``Model``: constant, validated once, shared by every evaluation.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from bipgait_ros.resources import packaged_robot_file


class RobotConfigError(ValueError):
    """The robot file is missing a field or holds a value that makes no physical sense."""


@dataclass(frozen=True)
class Link:
    """One rigid link (Table I). ``com`` is (a, b) in the link frame."""

    length: float
    mass: float
    com: tuple[float, float]
    inertia_joint: float

    @property
    def inertia_com(self) -> float:
        """Moment of inertia about the centre of mass: I_G = I_joint - m (a^2 + b^2)."""
        a, b = self.com
        return self.inertia_joint - self.mass * (a * a + b * b)


@dataclass(frozen=True)
class FootGeometry:
    """Sole geometry relative to the ankle (MODEL.md, not in the paper)."""

    ankle_height: float
    heel_back: float
    toe_forward: float

    @property
    def sole_length(self) -> float:
        """l_F, heel A to toe B."""
        return self.heel_back + self.toe_forward


@dataclass(frozen=True)
class Limits:
    torque_hip: float
    torque_knee: float
    torque_ankle: float
    hip: tuple[float, float]
    knee: tuple[float, float]
    ankle: tuple[float, float]

    @property
    def torque(self) -> tuple[float, ...]:
        """Torque bounds in the order of u = (u4..u9): hip, knee, ankle of leg 1, then leg 2."""
        one_leg = (self.torque_hip, self.torque_knee, self.torque_ankle)
        return one_leg + one_leg

    @property
    def joint_bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(lower, upper) of the relative joint angles hip, knee, ankle of leg 1 then leg 2."""
        lower = (self.hip[0], self.knee[0], self.ankle[0])
        upper = (self.hip[1], self.knee[1], self.ankle[1])
        return lower + lower, upper + upper


@dataclass(frozen=True)
class RobotParams:
    """Everything constant about the robot and its environment."""

    name: str
    gravity: float
    trunk: Link
    thigh: Link
    shin: Link
    foot: Link
    foot_geometry: FootGeometry
    limits: Limits
    friction: float
    obstacle_height: float
    xi: float
    torque_weights: tuple[float, ...]
    source_sha256: str

    @property
    def total_mass(self) -> float:
        return self.trunk.mass + 2.0 * (self.thigh.mass + self.shin.mass + self.foot.mass)

    @property
    def weight(self) -> float:
        return self.total_mass * self.gravity

    @property
    def leg_length(self) -> float:
        """Hip to sole with straight legs."""
        return self.thigh.length + self.shin.length + self.foot_geometry.ankle_height


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise RobotConfigError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v) or v <= 0.0:
        raise RobotConfigError(f"{name} must be a finite positive number, got {value!r}")
    return v


def _interval(name: str, value) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise RobotConfigError(f"{name} must be [low, high], got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if not lo < hi:
        raise RobotConfigError(f"{name} must have low < high, got {value!r}")
    return lo, hi


def _link(name: str, data: dict) -> Link:
    try:
        com = data["com"]
        link = Link(
            length=_positive(f"links.{name}.length", data["length"]),
            mass=_positive(f"links.{name}.mass", data["mass"]),
            com=(float(com[0]), float(com[1])),
            inertia_joint=_positive(f"links.{name}.inertia_joint", data["inertia_joint"]),
        )
    except (KeyError, TypeError, IndexError) as exc:
        raise RobotConfigError(f"links.{name} needs length, mass, com [a, b], inertia_joint") from exc
    if link.inertia_com <= 0.0:
        raise RobotConfigError(
            f"links.{name}: inertia about the joint {link.inertia_joint} is smaller than "
            f"m (a^2 + b^2) = {link.inertia_joint - link.inertia_com:.4f}; I_G would be negative"
        )
    return link


def load_robot(path: str | Path | None = None) -> RobotParams:
    """Read and validate the robot file (default: the packaged ``config/bip.yaml``).

    Raises :class:`RobotConfigError` on bad data.
    """
    path = Path(path) if path is not None else packaged_robot_file()
    return robot_from_bytes(path.read_bytes(), path)


def robot_from_bytes(raw: bytes, path: str | Path = "<robot file>") -> RobotParams:
    """:func:`load_robot` of a robot file's content (``path`` names it in messages and
    gives the default name); the hash is the content's, as for the file."""
    path = Path(path)
    try:
        data = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise RobotConfigError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise RobotConfigError(f"{path}: expected a mapping at the top level")
    try:
        links = data["links"]
        fg = data["foot_geometry"]
        lim = data["limits"]
        ground = data["ground"]
        crit = data["criterion"]
        weights = tuple(float(w) for w in crit["torque_weights"])
        robot = RobotParams(
            name=str(data.get("name", path.stem)),
            gravity=_positive("gravity", data["gravity"]),
            trunk=_link("trunk", links["trunk"]),
            thigh=_link("thigh", links["thigh"]),
            shin=_link("shin", links["shin"]),
            foot=_link("foot", links["foot"]),
            foot_geometry=FootGeometry(
                ankle_height=_positive("foot_geometry.ankle_height", fg["ankle_height"]),
                heel_back=_positive("foot_geometry.heel_back", fg["heel_back"]),
                toe_forward=_positive("foot_geometry.toe_forward", fg["toe_forward"]),
            ),
            limits=Limits(
                torque_hip=_positive("limits.torque.hip", lim["torque"]["hip"]),
                torque_knee=_positive("limits.torque.knee", lim["torque"]["knee"]),
                torque_ankle=_positive("limits.torque.ankle", lim["torque"]["ankle"]),
                hip=_interval("limits.hip", lim["hip"]),
                knee=_interval("limits.knee", lim["knee"]),
                ankle=_interval("limits.ankle", lim["ankle"]),
            ),
            friction=_positive("ground.friction", ground["friction"]),
            obstacle_height=_positive("ground.obstacle_height", ground["obstacle_height"]),
            xi=float(crit["xi"]),
            torque_weights=weights,
            source_sha256=hashlib.sha256(raw).hexdigest(),
        )
    except KeyError as exc:
        raise RobotConfigError(f"{path}: missing field {exc}") from exc
    if not 0.0 <= robot.xi <= 1.0:
        raise RobotConfigError(f"criterion.xi must lie in [0, 1], got {robot.xi}")
    if len(weights) != 6 or min(weights) <= 0.0:
        raise RobotConfigError("criterion.torque_weights must be 6 positive numbers (u4..u9)")
    if robot.limits.knee[1] >= 0.0:
        raise RobotConfigError("limits.knee upper bound must be < 0 (eq. 33: no counter-flexion)")
    return robot
