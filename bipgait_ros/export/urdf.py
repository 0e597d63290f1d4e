"""URDF of the biped, generated from the robot file (``config/bip.yaml``), never copied.

The kinematic tree, in ROS conventions (docs/ROS_CONVENTIONS.md, REP-103/105/120)::

    odom --(odom_to_base_link, planar, normal +y)--> base_link          (trunk, at the hip H)
      base_link --(l_hip_pitch)--> l_thigh --(l_knee_pitch)--> l_shin --(l_ankle_pitch)--> l_foot
      l_foot --(fixed)--> l_sole --(fixed)--> l_heel, l_toe
      the same for r_

* Seven links carry the robot's mass (Table I): base_link (trunk), l/r_thigh, l/r_shin,
  l/r_foot. Every link frame is at its proximal joint and, at zero joint angles
  (upright stance), parallel to base_link: x forward, y left, z up. Thigh and shin hang
  along -z; the ankle is at z = -length of its parent; the trunk rises along +z; the
  foot's sole line is ``ankle_height`` below its ankle, heel A at x = -heel_back, toe B
  at x = +toe_forward (the frames ``l_heel`` / ``l_toe`` mark them, ``l_sole`` is the
  point on the sole under the ankle, as for the foot wrenches).
* Joints: the six pitch joints of :data:`ros_convention.JOINT_NAMES`, revolute about
  +y, with the model's limits in ROS sign (position = -(paper relative angle), so the
  limits are [-upper, -lower] of config/bip.yaml's) and the torque limits as effort.
  The model has no joint speed limit; URDF requires one, so :data:`VELOCITY_LIMIT` is
  written (far above any gait's).
* Inertials: mass and centre of mass from Table I, the paper's (a, b) in the link
  frame turned into ROS axes (:func:`com_in_link`); the pitch moment about the centre of
  mass I_G = I_joint - m (a^2 + b^2) (MODEL.md: Table I gives it about the proximal
  joint). The planar model has no out-of-plane moments; the URDF gives the other
  transverse axis the same moment and the link's own axis a tenth of it, a valid
  (triangle-inequality) tensor of a slender link.
* Root: ``odom`` is a link and a ``planar`` joint (normal +y: x, z and pitch free)
  carries base_link, as the sagittal model moves. Its transform comes from odometry on
  /tf (the node, the bags); robot_state_publisher treats a planar joint as fixed, so use
  ``include_root=False`` (``bipgait urdf --no-root``) to feed it.
* Geometry, for display and collision only (the model has no widths): boxes and
  cylinders sized from the link lengths, the feet a sole plate from heel to toe whose
  underside is the sole line. The legs stand :data:`HIP_SPACING` apart along y (the
  planar model puts them in one plane); this moves nothing in the x-z plane.

:func:`robot_tree` holds the tree as data; :func:`urdf_xml` writes it and
:mod:`bipgait_ros.export.scene` evaluates it (TF, markers), so both agree by construction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

from bipgait_ros.export.ros_convention import BASE_FRAME, JOINT_NAMES, ODOM_FRAME
from bipgait_ros.model.robot import RobotParams

URDF_FILE = "bip.urdf"
ROOT_JOINT = "odom_to_base_link"
HIP_SPACING = 0.20
"""Lateral distance between the hip joints (m): display only, the model is planar."""
VELOCITY_LIMIT = 100.0
"""URDF's required joint speed limit (rad/s). The model has none; the gaits stay far
below (at 1.3 m/s the fastest joint, an ankle, peaks at 15.5 rad/s)."""
AXIAL_INERTIA_FRACTION = 0.1
SIDES = ("l", "r")
SIDE_SIGN = {"l": 1.0, "r": -1.0}        # left is +y (REP-103)
# Display sizes (m): the model has no widths or depths.
TRUNK_DEPTH, TRUNK_WIDTH = 0.16, 0.26
THIGH_RADIUS, SHIN_RADIUS, ANKLE_RADIUS = 0.045, 0.035, 0.02
FOOT_WIDTH, SOLE_THICKNESS = 0.10, 0.025
COLOURS = {"trunk": (0.35, 0.35, 0.38, 1.0), "l": (0.84, 0.15, 0.16, 1.0),
           "r": (0.12, 0.47, 0.71, 1.0), "sole": (0.2, 0.2, 0.2, 1.0)}
"""Left leg red, right leg blue, as in the plots and the markers."""


@dataclass(frozen=True)
class Shape:
    """A box (size x, y, z) or a cylinder along z (radius, length) centred at ``xyz``."""

    kind: str
    dims: tuple[float, ...]
    xyz: tuple[float, float, float]
    material: str


@dataclass(frozen=True)
class LinkSpec:
    name: str
    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)   # ixx, iyy, izz about the com
    shapes: tuple[Shape, ...] = ()

    @property
    def has_inertia(self) -> bool:
        return self.mass > 0.0


@dataclass(frozen=True)
class JointSpec:
    """``kind`` revolute (about +y), fixed or planar (normal +y); origin ``xyz`` in the
    parent's frame, no rotation at zero position. ``limit`` = (lower, upper, effort)."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    limit: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class RobotTree:
    name: str
    links: tuple[LinkSpec, ...]
    joints: tuple[JointSpec, ...]
    materials: dict = field(default_factory=lambda: dict(COLOURS))

    def joint(self, name: str) -> JointSpec:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"no joint {name!r}; joints are {[j.name for j in self.joints]}")

    @property
    def frames(self) -> tuple[str, ...]:
        return tuple(link.name for link in self.links)


def com_in_link(a: float, b: float, axis: str) -> tuple[float, float, float]:
    """Table I's (a, b) (a along the link's axis, b at +90 deg from it, paper sense) in
    the ROS link frame, for a link whose axis is ``axis`` ("+z" trunk, "-z" thigh and
    shin, "+x" foot). A paper +90 deg turn is (x, z) -> (-z, x) in the ROS x-z plane."""
    direction = {"+z": (0.0, 1.0), "-z": (0.0, -1.0), "+x": (1.0, 0.0)}[axis]
    dx, dz = direction
    nx, nz = -dz, dx
    return (a * dx + b * nx, 0.0, a * dz + b * nz)


def _inertia(i_g: float, axis: str) -> tuple[float, float, float]:
    small = AXIAL_INERTIA_FRACTION * i_g
    return (small, i_g, i_g) if axis == "+x" else (i_g, i_g, small)


def robot_tree(robot: RobotParams, *, include_root: bool = True) -> RobotTree:
    """The URDF tree of ``robot`` (see the module docstring)."""
    fg = robot.foot_geometry
    lim = robot.limits
    links = [LinkSpec(
        BASE_FRAME, robot.trunk.mass, com_in_link(*robot.trunk.com, "+z"),
        _inertia(robot.trunk.inertia_com, "+z"),
        (Shape("box", (TRUNK_DEPTH, TRUNK_WIDTH, robot.trunk.length),
               (0.0, 0.0, 0.5 * robot.trunk.length), "trunk"),),
    )]
    joints = []
    if include_root:
        links.insert(0, LinkSpec(ODOM_FRAME))
        joints.append(JointSpec(ROOT_JOINT, "planar", ODOM_FRAME, BASE_FRAME))
    # ROS limits are the paper's with the sign changed: [-upper, -lower].
    ros_limits = {joint: (-hi, -lo, effort) for joint, (lo, hi), effort in (
        ("hip", lim.hip, lim.torque_hip), ("knee", lim.knee, lim.torque_knee),
        ("ankle", lim.ankle, lim.torque_ankle))}
    for side in SIDES:
        y = SIDE_SIGN[side] * 0.5 * HIP_SPACING
        thigh, shin, foot = (f"{side}_{n}" for n in ("thigh", "shin", "foot"))
        lt, ls = robot.thigh.length, robot.shin.length
        sole_len = fg.sole_length
        sole_mid = 0.5 * (fg.toe_forward - fg.heel_back)
        links += [
            LinkSpec(thigh, robot.thigh.mass, com_in_link(*robot.thigh.com, "-z"),
                     _inertia(robot.thigh.inertia_com, "-z"),
                     (Shape("cylinder", (THIGH_RADIUS, lt), (0.0, 0.0, -0.5 * lt), side),)),
            LinkSpec(shin, robot.shin.mass, com_in_link(*robot.shin.com, "-z"),
                     _inertia(robot.shin.inertia_com, "-z"),
                     (Shape("cylinder", (SHIN_RADIUS, ls), (0.0, 0.0, -0.5 * ls), side),)),
            LinkSpec(foot, robot.foot.mass, com_in_link(*robot.foot.com, "+x"),
                     _inertia(robot.foot.inertia_com, "+x"), (
                         Shape("cylinder", (ANKLE_RADIUS, fg.ankle_height - SOLE_THICKNESS),
                               (0.0, 0.0, -0.5 * (fg.ankle_height - SOLE_THICKNESS)), side),
                         Shape("box", (sole_len, FOOT_WIDTH, SOLE_THICKNESS),
                               (sole_mid, 0.0, -fg.ankle_height + 0.5 * SOLE_THICKNESS), "sole"),
                     )),
            LinkSpec(f"{side}_sole"), LinkSpec(f"{side}_heel"), LinkSpec(f"{side}_toe"),
        ]
        joints += [
            JointSpec(f"{side}_hip_pitch", "revolute", BASE_FRAME, thigh, (0.0, y, 0.0),
                      ros_limits["hip"]),
            JointSpec(f"{side}_knee_pitch", "revolute", thigh, shin, (0.0, 0.0, -lt),
                      ros_limits["knee"]),
            JointSpec(f"{side}_ankle_pitch", "revolute", shin, foot, (0.0, 0.0, -ls),
                      ros_limits["ankle"]),
            JointSpec(f"{side}_sole_joint", "fixed", foot, f"{side}_sole",
                      (0.0, 0.0, -fg.ankle_height)),
            JointSpec(f"{side}_heel_joint", "fixed", f"{side}_sole", f"{side}_heel",
                      (-fg.heel_back, 0.0, 0.0)),
            JointSpec(f"{side}_toe_joint", "fixed", f"{side}_sole", f"{side}_toe",
                      (fg.toe_forward, 0.0, 0.0)),
        ]
    revolute = tuple(j.name for j in joints if j.kind == "revolute")
    assert sorted(revolute) == sorted(JOINT_NAMES), revolute
    return RobotTree(robot.name, tuple(links), tuple(joints))


# --------------------------------------------------------------------------- XML
def _num(v: float) -> str:
    """Shortest text that reads back as the same float (repr), no '-0'."""
    v = float(v) + 0.0
    if not math.isfinite(v):
        raise ValueError(f"non-finite number {v!r} in the URDF")
    return repr(v)


def _vec(v) -> str:
    return " ".join(_num(x) for x in v)


def _geometry(shape: Shape) -> str:
    if shape.kind == "box":
        return f'<box size="{_vec(shape.dims)}"/>'
    if shape.kind == "cylinder":
        radius, length = shape.dims
        return f'<cylinder radius="{_num(radius)}" length="{_num(length)}"/>'
    raise ValueError(f"unknown shape {shape.kind!r}")


def _link_xml(link: LinkSpec) -> list[str]:
    if not link.has_inertia and not link.shapes:
        return [f"  <link name={quoteattr(link.name)}/>"]
    out = [f"  <link name={quoteattr(link.name)}>"]
    if link.has_inertia:
        ixx, iyy, izz = link.inertia
        out += [
            "    <inertial>",
            f'      <origin xyz="{_vec(link.com)}" rpy="0 0 0"/>',
            f'      <mass value="{_num(link.mass)}"/>',
            f'      <inertia ixx="{_num(ixx)}" ixy="0" ixz="0" iyy="{_num(iyy)}" iyz="0" izz="{_num(izz)}"/>',
            "    </inertial>",
        ]
    for shape in link.shapes:
        geom = _geometry(shape)
        origin = f'<origin xyz="{_vec(shape.xyz)}" rpy="0 0 0"/>'
        out += [f"    <visual>{origin}<geometry>{geom}</geometry>"
                f"<material name={quoteattr(shape.material)}/></visual>",
                f"    <collision>{origin}<geometry>{geom}</geometry></collision>"]
    out.append("  </link>")
    return out


def _joint_xml(joint: JointSpec) -> list[str]:
    out = [f"  <joint name={quoteattr(joint.name)} type={quoteattr(joint.kind)}>",
           f"    <parent link={quoteattr(joint.parent)}/>",
           f"    <child link={quoteattr(joint.child)}/>",
           f'    <origin xyz="{_vec(joint.xyz)}" rpy="0 0 0"/>']
    if joint.kind in ("revolute", "planar"):
        out.append('    <axis xyz="0 1 0"/>')
    if joint.limit is not None:
        lower, upper, effort = joint.limit
        out.append(f'    <limit lower="{_num(lower)}" upper="{_num(upper)}" '
                   f'effort="{_num(effort)}" velocity="{_num(VELOCITY_LIMIT)}"/>')
    out.append("  </joint>")
    return out


def urdf_xml(robot: RobotParams, *, include_root: bool = True) -> str:
    """The URDF text of ``robot`` (deterministic: the same robot file gives the same bytes)."""
    tree = robot_tree(robot, include_root=include_root)
    lines = ['<?xml version="1.0"?>',
             f"<!-- Generated by bipgait_ros.export.urdf from the robot file "
             f"(sha256 {robot.source_sha256}); do not edit. -->",
             f"<robot name={quoteattr(tree.name)}>"]
    for name, rgba in tree.materials.items():
        lines.append(f'  <material name={quoteattr(name)}><color rgba="{_vec(rgba)}"/></material>')
    for link in tree.links:
        lines += _link_xml(link)
    for joint in tree.joints:
        lines += _joint_xml(joint)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def write_urdf(path, robot: RobotParams, *, include_root: bool = True) -> Path:
    """Write :func:`urdf_xml` to ``path`` (atomically) and return the path."""
    from bipgait_ros.export.files import atomic_write_text

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, urdf_xml(robot, include_root=include_root))
    return path


__all__ = ["URDF_FILE", "ROOT_JOINT", "HIP_SPACING", "VELOCITY_LIMIT", "Shape", "LinkSpec",
           "JointSpec", "RobotTree", "robot_tree", "com_in_link", "urdf_xml", "write_urdf"]
