"""The MuJoCo model is generated from the robot file and agrees with the paper's model."""
from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from bipgait_ros.export.plots import two_step_period
from bipgait_ros.export.ros_convention import JOINT_NAMES, ros_period_from_cycle
from bipgait_ros.model.kinematics import Kinematics
from bipgait_ros.model.robot import load_robot
from bipgait_ros.resources import packaged_robot_file
from bipgait_ros.sim.model import ModelSettings, SimSettingsError, build, in_body
from bipgait_ros.sim.reference import mujoco_trajectory, paper_q

LINKS = {"trunk": "trunk", "l_thigh": "thigh", "l_shin": "shin", "l_foot": "foot",
         "r_thigh": "thigh", "r_shin": "shin", "r_foot": "foot"}


def _check_against(robot, biped):
    m = biped.model
    for body, link in LINKS.items():
        data = getattr(robot, link)
        b = biped.body(body)
        assert m.body_mass[b] == pytest.approx(data.mass, rel=1e-12)
        # inertia about the CoG = I_joint - m (a^2 + b^2) (MODEL.md gives it about the joint)
        a, bb = data.com
        i_g = data.inertia_joint - data.mass * (a * a + bb * bb)
        assert m.body_inertia[b][1] == pytest.approx(i_g, rel=1e-9)
        assert np.allclose(m.body_ipos[b], in_body(link, a, bb), atol=1e-12)
        # inertia about the proximal joint (the body origin) from MuJoCo's numbers
        d2 = float(np.sum(m.body_ipos[b] ** 2))
        assert m.body_inertia[b][1] + m.body_mass[b] * d2 == pytest.approx(data.inertia_joint, rel=1e-9)
    for side in ("l", "r"):
        assert np.linalg.norm(m.body_pos[biped.body(f"{side}_shin")]) == pytest.approx(robot.thigh.length)
        assert np.linalg.norm(m.body_pos[biped.body(f"{side}_foot")]) == pytest.approx(robot.shin.length)
        fg = robot.foot_geometry
        heel, toe = (m.site_pos[biped.site(f"{side}_{p}")] for p in ("heel", "toe"))
        assert np.allclose(heel, [-fg.heel_back, 0.0, -fg.ankle_height])
        assert np.allclose(toe, [fg.toe_forward, 0.0, -fg.ankle_height])
    assert mujoco.mj_getTotalmass(m) == pytest.approx(robot.total_mass)
    assert m.opt.gravity[2] == pytest.approx(-robot.gravity)
    limits = {"hip": robot.limits.torque_hip, "knee": robot.limits.torque_knee,
              "ankle": robot.limits.torque_ankle}
    for i, name in enumerate(JOINT_NAMES):
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) == name
        assert tuple(m.actuator_forcerange[i]) == (-limits[name.split("_")[1]], limits[name.split("_")[1]])
        lo, hi = getattr(robot.limits, name.split("_")[1])
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert tuple(m.jnt_range[j]) == pytest.approx((-hi, -lo))  # ROS sign: -(paper angle)
    for g in biped.contact_geoms():
        assert m.geom_friction[g][0] == pytest.approx(robot.friction)


def test_generated_model_matches_the_robot_file(robot):
    _check_against(robot, build(robot))


def test_a_changed_robot_file_changes_the_model(robot, tmp_path):
    data = yaml.safe_load(Path(packaged_robot_file()).read_text())
    data["links"]["trunk"]["mass"] = 70.0
    data["links"]["shin"]["length"] = 0.45
    data["links"]["thigh"]["inertia_joint"] = 1.2
    data["limits"]["torque"]["hip"] = 300.0
    data["ground"]["friction"] = 0.5
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump(data))
    other = load_robot(path)
    before, after = build(robot), build(other)
    _check_against(other, after)
    assert after.robot_sha256 != before.robot_sha256 and after.robot_sha256[:16] in after.xml
    assert after.model.body_mass[after.body("trunk")] == 70.0
    assert after.model.actuator_forcerange[0, 1] == 300.0


def test_forward_kinematics_puts_heels_and_toes_where_the_paper_model_does(cycle_04):
    """The one paper -> MuJoCo conversion (ros_convention + sim.reference), both steps of
    the period: MuJoCo's own kinematics of the generated model at the reference states
    against bipgait_ros.model.kinematics."""
    robot = cycle_04.robot
    biped = build(robot)
    d = mujoco.MjData(biped.model)
    traj = mujoco_trajectory(ros_period_from_cycle(cycle_04))
    tp = two_step_period(cycle_04)  # paper q, right leg = leg 1, left = leg 2, x shifted
    kin = Kinematics(robot)
    rows = np.linspace(0, len(tp.t) - 1, 40).astype(int)
    worst = 0.0
    for i in rows:
        d.qpos[:] = traj.qpos[i]
        mujoco.mj_kinematics(biped.model, d)
        q = tp.q[i]
        for side, leg in (("r", 1), ("l", 2)):
            for point, fn in (("heel", kin.heel), ("toe", kin.toe), ("sole", kin.sole_origin)):
                want = np.array(fn(q, leg)).ravel()
                got = d.site_xpos[biped.site(f"{side}_{point}")][[0, 2]]
                worst = max(worst, float(np.abs(got - want).max()))
            ankle = np.array(kin.ankle(q, leg)).ravel()
            assert np.allclose(d.xpos[biped.body(f"{side}_foot")][[0, 2]], ankle, atol=1e-9)
        assert np.allclose(d.xpos[biped.body("trunk")][[0, 2]], q[:2], atol=1e-12)
    assert worst < 1e-9
    # and back: MuJoCo states -> paper q (angles equal modulo 2 pi)
    back = paper_q(traj.qpos[rows])
    diff = np.angle(np.exp(1j * (back[:, 2:] - tp.q[rows, 2:])))
    assert np.abs(diff).max() < 1e-9 and np.allclose(back[:, :2], tp.q[rows, :2])


@pytest.mark.parametrize("kwargs, words", [
    ({"cone": "soft"}, "cone must be one of ('pyramidal', 'elliptic')"),
    ({"timestep": 0.0}, "timestep must be in (0, 0.01]"),
    ({"solref": (0.02, -1.0)}, "solref must be two positive numbers"),
    ({"integrator": "leapfrog"}, "integrator must be one of"),
])
def test_bad_model_settings_say_what_is_valid(kwargs, words):
    with pytest.raises(SimSettingsError) as err:
        ModelSettings(**kwargs)
    assert words in str(err.value)


def test_contact_spheres_touch_the_sole_line(robot):
    biped = build(robot, ModelSettings(contact_radius=0.01))
    m = biped.model
    for g in biped.contact_geoms():
        centre, r = m.geom_pos[g], m.geom_size[g][0]
        assert r == 0.01
        assert centre[2] - r == pytest.approx(-robot.foot_geometry.ankle_height)
    assert math.isclose(m.opt.timestep, 0.0005)
