"""ament_python package bipgait_ros (pip install . or colcon build)."""
from glob import glob

from setuptools import find_packages, setup

package_name = "bipgait_ros"

setup(
    name=package_name,
    version="0.1.0",
    description=(
        "ROS 2 node computing globally optimised sagittal walking cycles of the BIP "
        "biped (Saidouni & Bessonnet, Robotica 2003)"
    ),
    license="Apache-2.0",
    python_requires=">=3.10",
    # Every subpackage (model, gait, export, ros, service, ...): discovered, not listed.
    packages=find_packages(include=[package_name, package_name + ".*"]),
    # The ament index marker, the manifest and the configuration files. These land
    # under <prefix>/share only with a real install (pip install ., colcon build);
    # an editable install (pip install -e .) drops them.
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    # The MuJoCo closed-loop check (bipgait_ros.sim, `bipgait simulate`, bipgait_sim):
    # optional, pinned in requirements.txt, installed by scripts/setup.sh.
    extras_require={"sim": ["mujoco==4.0.0"]},
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "bipgait_node = bipgait_ros.ros.node:main",
            "bipgait = bipgait_ros.cli:main",
            "bipgait_sim = bipgait_ros.ros.sim_node:main",
        ],
    },
)
