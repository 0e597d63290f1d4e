"""The MuJoCo model of the biped, generated from the robot file (never hand-copied).

:func:`mjcf` writes the MJCF text from :class:`~bipgait_ros.model.robot.RobotParams`;
:func:`build` compiles it. A changed ``config/bip.yaml`` therefore changes the
simulation, and :data:`BipedModel.robot_sha256` says which file it came from.

Conventions: those of the ROS layer (docs/ROS_CONVENTIONS.md, REP-103), so that a ROS
joint state *is* a MuJoCo joint state and the paper-to-MuJoCo conversion is the one
already written in :mod:`bipgait_ros.export.ros_convention`:

* world x forward, y left, z up; the paper plane (x, y) is the MuJoCo plane (x, z).
* root (the trunk body, origin at the hip H): ``root_x`` slide along x, ``root_z``
  slide along z, ``root_pitch`` hinge about +y, so qpos[0:3] = (x, z, pitch) of
  ``base_link`` with pitch = pi/2 - q3 (zero upright, positive leaning forward).
* six hinges about +y named as the ROS joints (``l_hip_pitch`` .. ``r_ankle_pitch``,
  in that order in qpos[3:9]), zero at upright stance: joint angle = -(paper relative
  angle) and actuator torque = -(paper torque u).
* body frames are the links' frames at upright stance (URDF style: every body frame
  parallel to the world when all joint angles are zero). The paper gives each link's
  CoG (a, b) in a frame whose x runs along the link (MODEL.md); at upright the link
  axis points at angle theta0 (trunk pi/2, thigh and shin -pi/2, foot 0), so the
  point is (a cos theta0 - b sin theta0, 0, a sin theta0 + b cos theta0) in the body.
* inertia: MODEL.md gives it about the proximal joint; MuJoCo wants it about the CoG,
  I_G = I_joint - m (a^2 + b^2) (``Link.inertia_com``). Only the pitch axis (y)
  enters planar motion; the other two diagonal entries are set equal to it.
* feet: sites ``<side>_heel`` and ``<side>_toe`` at the model's heel A and toe B
  (sole line, ``heel_back`` behind and ``toe_forward`` ahead of the ankle, 
  ``ankle_height`` below it) and ``<side>_sole`` at the sole origin under the ankle;
  a contact sphere of radius ``contact_radius`` sits above each of heel and toe with
  its lowest point on the sole line, so a flat foot touches the ground at A and B. The
  spheres and the floor are the only colliding geoms (friction ``ground.friction``);
  the link capsules are for drawing only.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from bipgait_ros.export.ros_convention import JOINT_NAMES
from bipgait_ros.model.robot import Link, RobotParams

SIDES = ("l", "r")
"""MuJoCo leg order, as the ROS joints: left then right."""
ROOT_JOINTS = ("root_x", "root_z", "root_pitch")
CONTACT_POINTS = ("l_heel", "l_toe", "r_heel", "r_toe")
"""The four contact spheres (geoms ``<point>_contact``) and sites, in this order."""
CONES = ("pyramidal", "elliptic")
INTEGRATORS = ("Euler", "implicitfast", "RK4")

# Link axis direction at upright stance (paper angle): trunk up, leg links down, foot
# along the ground.
_UPRIGHT_AXIS = {"trunk": math.pi / 2, "thigh": -math.pi / 2, "shin": -math.pi / 2, "foot": 0.0}


class SimSettingsError(ValueError):
    """A simulation setting that MuJoCo cannot run with; ``str()`` says what is valid."""


@dataclass(frozen=True)
class ModelSettings:
    """What the MJCF leaves to the user (everything else comes from the robot file).

    ``timestep`` (s); ``solref`` = (time constant s, damping ratio) of the contacts
    (MuJoCo's soft-contact stiffness: a smaller time constant is a stiffer ground);
    ``cone`` friction cone model; ``integrator``; ``contact_radius`` (m) of the heel and
    toe spheres; ``joint_limits`` adds the config's joint ranges as mechanical stops.
    """

    timestep: float = 0.0005
    solref: tuple[float, float] = (0.02, 1.0)
    cone: str = "pyramidal"
    integrator: str = "implicitfast"
    contact_radius: float = 0.005
    joint_limits: bool = True

    def __post_init__(self):
        if not (math.isfinite(self.timestep) and 0.0 < self.timestep <= 0.01):
            raise SimSettingsError(f"timestep must be in (0, 0.01] s, got {self.timestep!r}")
        if (len(self.solref) != 2 or not all(math.isfinite(v) and v > 0 for v in self.solref)):
            raise SimSettingsError(
                f"solref must be two positive numbers (time constant s, damping ratio), "
                f"got {self.solref!r}")
        if self.cone not in CONES:
            raise SimSettingsError(f"cone must be one of {CONES}, got {self.cone!r}")
        if self.integrator not in INTEGRATORS:
            raise SimSettingsError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if not (math.isfinite(self.contact_radius) and 0.0 < self.contact_radius <= 0.05):
            raise SimSettingsError(f"contact_radius must be in (0, 0.05] m, got {self.contact_radius!r}")

    def as_dict(self) -> dict:
        return asdict(self)


def in_body(link: str, a: float, b: float) -> tuple[float, float, float]:
    """A point (a, b) of a paper link frame (MODEL.md) in that link's MuJoCo body frame."""
    th = _UPRIGHT_AXIS[link]
    c, s = math.cos(th), math.sin(th)
    return (a * c - b * s, 0.0, a * s + b * c)


def _vec(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _inertial(link: str, data: Link) -> str:
    i_g = data.inertia_com
    return (f'<inertial pos="{_vec(in_body(link, *data.com))}" mass="{data.mass!r}" '
            f'diaginertia="{_vec((i_g, i_g, i_g))}"/>')


def _hinge(name: str, bounds: tuple[float, float] | None) -> str:
    """A pitch hinge; ``bounds`` are the paper's (lower, upper) relative-angle limits,
    which flip sign and order in the ROS/MuJoCo sign convention."""
    if bounds is None:
        return f'<joint name="{name}" type="hinge" axis="0 1 0" limited="false"/>'
    lo, hi = -bounds[1], -bounds[0]
    return f'<joint name="{name}" type="hinge" axis="0 1 0" limited="true" range="{lo!r} {hi!r}"/>'


def _capsule(name: str, tip, rgba: str) -> str:
    return (f'<geom name="{name}" type="capsule" fromto="0 0 0 {_vec(tip)}" size="0.025" '
            f'contype="0" conaffinity="0" group="1" rgba="{rgba}"/>')


def mjcf(robot: RobotParams, settings: ModelSettings = ModelSettings()) -> str:
    """The MJCF text of the biped (see the module docstring for the conventions)."""
    r, fg, lim = robot, robot.foot_geometry, robot.limits
    f = r.friction
    solref = _vec(settings.solref)
    rad = settings.contact_radius
    heel = in_body("foot", -fg.heel_back, -fg.ankle_height)
    toe = in_body("foot", fg.toe_forward, -fg.ankle_height)
    sole = in_body("foot", 0.0, -fg.ankle_height)
    knee = in_body("thigh", r.thigh.length, 0.0)
    ankle = in_body("shin", r.shin.length, 0.0)
    top = in_body("trunk", r.trunk.length, 0.0)
    bounds = {"hip": lim.hip, "knee": lim.knee, "ankle": lim.ankle} if settings.joint_limits \
        else {"hip": None, "knee": None, "ankle": None}
    colours = {"l": "0.85 0.2 0.2 1", "r": "0.2 0.4 0.85 1"}

    def contact(side: str, point: str, where) -> str:
        centre = (where[0], 0.0, where[2] + rad)  # lowest point on the sole line
        return (f'<site name="{side}_{point}" pos="{_vec(where)}" size="0.008"/>\n'
                f'<geom name="{side}_{point}_contact" type="sphere" size="{rad!r}" '
                f'pos="{_vec(centre)}" contype="1" conaffinity="0" condim="3" '
                f'friction="{f!r} 0.005 0.0001" solref="{solref}" rgba="0.1 0.1 0.1 1"/>')

    def leg(side: str) -> str:
        rgba = colours[side]
        return f"""
      <body name="{side}_thigh" pos="0 0 0">
        {_hinge(f"{side}_hip_pitch", bounds["hip"])}
        {_inertial("thigh", r.thigh)}
        {_capsule(f"{side}_thigh_geom", knee, rgba)}
        <body name="{side}_shin" pos="{_vec(knee)}">
          {_hinge(f"{side}_knee_pitch", bounds["knee"])}
          {_inertial("shin", r.shin)}
          {_capsule(f"{side}_shin_geom", ankle, rgba)}
          <body name="{side}_foot" pos="{_vec(ankle)}">
            {_hinge(f"{side}_ankle_pitch", bounds["ankle"])}
            {_inertial("foot", r.foot)}
            <geom name="{side}_sole_geom" type="capsule" fromto="{_vec(heel)} {_vec(toe)}"
                  size="0.012" contype="0" conaffinity="0" group="1" rgba="{rgba}"/>
            <site name="{side}_sole" pos="{_vec(sole)}" size="0.008"/>
            {contact(side, "heel", heel)}
            {contact(side, "toe", toe)}
          </body>
        </body>
      </body>"""

    torque = {"hip": lim.torque_hip, "knee": lim.torque_knee, "ankle": lim.torque_ankle}
    # Joint servos: force = ctrl + biasprm . (1, q, dq), clamped to the torque limit. The
    # controller sets biasprm = (0, -Kp, -Kd) and ctrl = feedforward + Kp q_ref + Kd dq_ref,
    # so MuJoCo applies the PD law itself and the implicit integrators treat its damping
    # implicitly (stable at high gains and coarse steps), as a drive's fast inner loop.
    motors = "\n    ".join(
        f'<general name="{j}" joint="{j}" gear="1" biastype="affine" gainprm="1" '
        f'biasprm="0 0 0" ctrllimited="false" forcelimited="true" '
        f'forcerange="{-torque[j.split("_")[1]]!r} {torque[j.split("_")[1]]!r}"/>'
        for j in JOINT_NAMES)
    return f"""<mujoco model="{r.name} (generated from the robot file sha256 {r.source_sha256[:16]})">
  <compiler angle="radian" inertiafromgeom="false" autolimits="false"/>
  <option timestep="{settings.timestep!r}" gravity="0 0 {-r.gravity!r}"
          integrator="{settings.integrator}" cone="{settings.cone}"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="0" conaffinity="1" condim="3"
          friction="{f!r} 0.005 0.0001" solref="{solref}" rgba="0.8 0.8 0.8 1"/>
    <body name="trunk" pos="0 0 0">
      <joint name="root_x" type="slide" axis="1 0 0" limited="false"/>
      <joint name="root_z" type="slide" axis="0 0 1" limited="false"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" limited="false"/>
      {_inertial("trunk", r.trunk)}
      {_capsule("trunk_geom", top, "0.3 0.3 0.3 1")}
      <site name="trunk_top" pos="{_vec(top)}" size="0.008"/>{leg("l")}{leg("r")}
    </body>
  </worldbody>
  <actuator>
    {motors}
  </actuator>
</mujoco>
"""


@dataclass(frozen=True, eq=False)
class BipedModel:
    """A compiled model and the indices the simulation reads (like Pinocchio's Model)."""

    model: object  # mujoco.MjModel
    settings: ModelSettings
    robot: RobotParams
    xml: str

    @property
    def robot_sha256(self) -> str:
        return self.robot.source_sha256

    def site(self, name: str) -> int:
        import mujoco

        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)

    def body(self, name: str) -> int:
        import mujoco

        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)

    def contact_geoms(self) -> dict[int, str]:
        """geom id -> contact point name (``l_heel`` ...)."""
        import mujoco

        return {mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"{p}_contact"): p
                for p in CONTACT_POINTS}

    def torque_limits(self):
        """(6,) |u| bounds in JOINT_NAMES order."""
        import numpy as np

        return np.asarray(self.model.actuator_forcerange[:, 1], dtype=float).copy()


def build(robot: RobotParams, settings: ModelSettings = ModelSettings()) -> BipedModel:
    """Generate and compile the model. Raises ImportError with a hint without mujoco."""
    try:
        import mujoco
    except ImportError as exc:  # the optional extra is missing
        raise ImportError("the simulation needs the optional extra 'sim' (the mujoco "
                          "package): run scripts/setup.sh or pip install '.[sim]'") from exc
    xml = mjcf(robot, settings)
    model = mujoco.MjModel.from_xml_string(xml)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    assert tuple(names) == ROOT_JOINTS + JOINT_NAMES, names  # qpos layout the code relies on
    return BipedModel(model=model, settings=settings, robot=robot, xml=xml)
