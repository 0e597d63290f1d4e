"""`bipgait urdf` and `bipgait animate BAG` through the installed command, and the URDF
installed under share/bipgait_ros/urdf (generated at install time) is the generator's."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bipgait_ros.export import bag as bagmod
from bipgait_ros.export.animation import gif_delays
from bipgait_ros.export.urdf import URDF_FILE, urdf_xml
from bipgait_ros.model.robot import load_robot

BIPGAIT = Path(sys.prefix) / "bin" / "bipgait"


def run(*args, timeout=300):
    return subprocess.run([str(BIPGAIT), *args], capture_output=True, text=True, timeout=timeout)


def test_bipgait_urdf_prints_the_generated_urdf(tmp_path):
    robot = load_robot()
    done = run("urdf")
    assert done.returncode == 0, done.stderr
    assert done.stdout == urdf_xml(robot)
    rootless = run("urdf", "--no-root", "--out", str(tmp_path / "r.urdf"))
    assert rootless.returncode == 0, rootless.stderr
    text = (tmp_path / "r.urdf").read_text()
    assert text == urdf_xml(robot, include_root=False)
    assert "odom" not in text and "planar" not in text
    bad = run("urdf", "--robot", str(tmp_path / "missing.yaml"))
    assert bad.returncode == 2 and "cannot load the robot file" in bad.stderr


def test_installed_urdf_is_the_generators_output():
    installed = Path(sys.prefix) / "share" / "bipgait_ros" / "urdf" / URDF_FILE
    assert installed.read_text() == urdf_xml(load_robot())


def test_bipgait_animate_a_bag_in_real_time(period, tmp_path):
    path = bagmod.write_gait_bag(period, tmp_path, "walk", rate_hz=100.0, n_periods=2,
                                 start_time_ns=0)
    done = run("animate", str(path), "--fps", "20")
    assert done.returncode == 0, done.stderr
    delays = gif_delays(tmp_path / "walk.gif")
    n, total = len(delays), sum(delays)
    # two periods of the bag, 20 frames per second
    assert n == round(2 * period.period * 20) and total == pytest.approx(2000 * period.period, abs=10)
    assert f"{n} frames" in done.stdout
    not_a_bag = run("animate", str(tmp_path / "nothing"))
    assert not_a_bag.returncode == 2 and "neither a rosbag2 directory" in not_a_bag.stderr
