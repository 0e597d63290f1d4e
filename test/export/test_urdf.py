"""The URDF generated from config/bip.yaml: it parses (urdf_parser_py, the ROS URDF
parser for Python), its masses, inertias, lengths and limits are the robot file's, and
its forward kinematics, computed here from the parsed file alone, put the heels and
toes where the paper model's kinematics do at the joint states the node serves."""
from __future__ import annotations

import math

import numpy as np
import pytest
from urdf_parser_py.urdf import URDF

from bipgait_ros.export.ros_convention import JOINT_NAMES
from bipgait_ros.export.urdf import ROOT_JOINT, urdf_xml

from urdf_fk import check_served_kinematics


@pytest.fixture(scope="module")
def robot(cycle):
    return cycle.robot


@pytest.fixture(scope="module")
def model(robot):
    return URDF.from_xml_string(urdf_xml(robot).encode())


def test_parses_with_seven_massive_links_and_the_named_joints(model, robot):
    massive = {link.name: link for link in model.links if link.inertial is not None}
    assert sorted(massive) == sorted(["base_link", "l_thigh", "l_shin", "l_foot",
                                      "r_thigh", "r_shin", "r_foot"])
    revolute = [j.name for j in model.joints if j.type == "revolute"]
    assert sorted(revolute) == sorted(JOINT_NAMES)
    assert model.get_root() == "odom"
    assert model.joint_map[ROOT_JOINT].type == "planar"
    assert model.joint_map[ROOT_JOINT].child == "base_link"
    for frame in ("l_sole", "r_sole", "l_heel", "l_toe", "r_heel", "r_toe"):
        assert frame in model.link_map
    total = sum(link.inertial.mass for link in massive.values())
    assert total == pytest.approx(robot.total_mass, rel=1e-12)


def test_masses_inertias_lengths_and_limits_are_the_robot_file(model, robot):
    # Table I's (a, b): a along the link's axis from its proximal joint, b at +90 deg
    # (paper sense). Upright, the trunk points up (+z) and its b backward (-x); thigh and
    # shin point down and their b forward; the foot points forward and its b up.
    (at, bt), (ah, bh), (as_, bs), (af, bf) = (robot.trunk.com, robot.thigh.com,
                                               robot.shin.com, robot.foot.com)
    links = {"base_link": (robot.trunk, (-bt, 0, at)), "l_thigh": (robot.thigh, (bh, 0, -ah)),
             "r_shin": (robot.shin, (bs, 0, -as_)), "l_foot": (robot.foot, (af, 0, bf))}
    assert links["l_foot"][1] == (0.045, 0, -0.042)       # MODEL.md: 42 mm below the ankle
    for name, (link, expected_com) in links.items():
        inertial = model.link_map[name].inertial
        assert inertial.mass == link.mass
        com = np.asarray(inertial.origin.xyz)
        assert com == pytest.approx(expected_com, abs=1e-15)
        # parallel axes: I_G + m d^2 = the inertia about the joint that Table I gives
        i_joint = inertial.inertia.iyy + link.mass * float(com @ com)
        assert i_joint == pytest.approx(link.inertia_joint, rel=1e-12)
        i = inertial.inertia
        assert i.ixx + i.iyy >= i.izz and i.iyy + i.izz >= i.ixx and i.ixx + i.izz >= i.iyy
    # lengths: knee below the hip by the thigh, ankle below the knee by the shin, sole
    fg = robot.foot_geometry
    assert model.joint_map["l_knee_pitch"].origin.xyz[2] == -robot.thigh.length
    assert model.joint_map["r_ankle_pitch"].origin.xyz[2] == -robot.shin.length
    assert model.joint_map["l_sole_joint"].origin.xyz[2] == -fg.ankle_height
    assert model.joint_map["r_heel_joint"].origin.xyz[0] == -fg.heel_back
    assert model.joint_map["r_toe_joint"].origin.xyz[0] == fg.toe_forward
    # limits in ROS sign: [-upper, -lower] of the paper's, efforts the torque limits
    lim = robot.limits
    for side in ("l", "r"):
        for joint, (lo, hi), effort in (("hip", lim.hip, lim.torque_hip),
                                        ("knee", lim.knee, lim.torque_knee),
                                        ("ankle", lim.ankle, lim.torque_ankle)):
            limit = model.joint_map[f"{side}_{joint}_pitch"].limit
            assert (limit.lower, limit.upper, limit.effort) == (-hi, -lo, effort)


def test_urdf_kinematics_at_the_served_joint_states_match_the_model(model, cycle, period):
    """Joint states and odometry as the node streams them (at 200 Hz over two periods,
    so the second period's base x advance is included) -> URDF forward kinematics ->
    heel, toe, knee and ankle of each foot; the paper model's Kinematics at the cycle's
    q, legs mapped as ros_convention does (step 0: leg 1 right), world shifted by the
    steps walked. (test/gait/test_solve.py runs the same check on solved gaits.)"""
    assert check_served_kinematics(model, cycle, period) > 50
