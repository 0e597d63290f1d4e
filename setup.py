"""ament_python package bipgait_ros (pip install . or colcon build)."""
import os
import sys
from glob import glob

from setuptools import find_packages, setup

package_name = "bipgait_ros"


def generated_urdf() -> str:
    """build/urdf/bip.urdf, generated from config/bip.yaml at install time (the URDF is
    never a copied file; test/ros/test_packaging.py checks the installed one)."""
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, here)
    try:
        from bipgait_ros.export.urdf import URDF_FILE, urdf_xml
        from bipgait_ros.model.robot import load_robot

        path = os.path.join("build", "urdf", URDF_FILE)
        os.makedirs(os.path.join(here, "build", "urdf"), exist_ok=True)
        with open(os.path.join(here, path), "w", encoding="utf-8") as f:
            f.write(urdf_xml(load_robot(os.path.join(here, "config", "bip.yaml"))))
        return path
    finally:
        sys.path.remove(here)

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
        ("share/" + package_name + "/urdf", [generated_urdf()]),
    ],
    # The seed table (gait/seeds.py): solved gaits that first solves start from.
    package_data={package_name: ["data/seeds/*.npz", "data/steps/*.npz"]},
    install_requires=["setuptools"],
    # Optional extras, pinned in requirements.txt and installed by scripts/setup.sh too:
    # the MuJoCo closed-loop check (bipgait_ros.sim, `bipgait simulate`, bipgait_sim) and
    # design studies on Dask (`bipgait sweep`).
    extras_require={"sim": ["mujoco==4.0.0"],
                    "sweep": ["dask==2026.8.0", "distributed==2026.8.0", "bokeh==3.9.2",
                              "pandas==3.1.2", "pyarrow==26.0.1"]},
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "bipgait_node = bipgait_ros.ros.node:main",
            "bipgait = bipgait_ros.cli:main",
            "bipgait_sim = bipgait_ros.ros.sim_node:main",
        ],
    },
)
