"""What scripts/setup.sh installs: the ament index entry, config files, entry points."""
from __future__ import annotations

import subprocess
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]


def test_console_scripts_installed(venv_bin):
    for name in ("bipgait_node", "bipgait"):
        assert (venv_bin / name).is_file(), name


def test_ament_index_finds_the_package_and_its_config(venv_bin, ros_env):
    code = ("from ament_index_python.packages import get_package_share_directory as g\n"
            "print(g('bipgait_ros')); print(g('bipgait_interfaces'))\n")
    done = subprocess.run([str(venv_bin / "python"), "-c", code], env=ros_env, cwd="/",
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    share, ifc_share = (Path(line) for line in done.stdout.split())
    assert (share / "package.xml").is_file()
    for cfg in (REPO / "config").glob("*.yaml"):
        assert (share / "config" / cfg.name).is_file(), cfg.name
    assert (ifc_share / "srv" / "GetGait.srv").is_file()


def test_installed_node_finds_the_packaged_robot_file(venv_bin, ros_env):
    code = ("from bipgait_ros.service.settings import ServiceSettings\n"
            "print(ServiceSettings().resolved_robot_file())\n")
    done = subprocess.run([str(venv_bin / "python"), "-c", code], env=ros_env, cwd="/",
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    path = Path(done.stdout.strip())
    assert path.is_file() and path.name == "bip.yaml"


def test_params_file_matches_the_node_defaults():
    from bipgait_ros.service import ServiceSettings

    data = yaml.safe_load((REPO / "config" / "bipgait_node.yaml").read_text())
    params = data["bipgait"]["ros__parameters"]
    # prewarm_speeds and walk_prewarm_speeds are commented out: an empty list has no type
    # in a ROS params file
    assert set(params) | {"prewarm_speeds", "walk_prewarm_speeds"} == set(ServiceSettings.names())
    defaults = ServiceSettings()
    for name, value in params.items():
        assert type(value) is type(getattr(defaults, name)), name
    assert params["min_speed"] == 0.1 and params["max_speed"] == 2.0
    assert params["robot_file"] == ""


def test_tf2_msgs_is_importable_and_has_jazzy_s_type_hash():
    """tf2_msgs: a ROS install's, or ours built from its public definition
    (third_party/tf2_msgs); either way TFMessage's RIHS01 hash is the one Jazzy's own
    tf2_msgs publishes (as seen in Jazzy systems' topic type hashes), so the bags and the
    live /tf match a ROS install's."""
    from tf2_msgs.msg import TF2Error, TFMessage

    from bipgait_ros.export.bag import type_description_hash

    assert TFMessage().transforms == [] and TF2Error.LOOKUP_ERROR == 1
    assert type_description_hash("tf2_msgs/msg/TFMessage") == (
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087")
