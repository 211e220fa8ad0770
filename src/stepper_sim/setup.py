"""ament_python package setup (colcon, or pip on a machine without ROS)."""

import os
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

package_name = "stepper_sim"
HERE = Path(__file__).resolve().parent
CONFIG = HERE.parents[1] / "config"  # the repository's top-level config/, as its layout requires


def config_files(sub: str = "") -> list[str]:
    """The parameter files of ``config/SUB``, relative to this file (setuptools' rule)."""
    return sorted(os.path.relpath(f, HERE) for f in glob(str(CONFIG / sub / "*.yaml")))


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", ["launch/stepper_graph.launch.py"]),
        ("share/" + package_name + "/config", config_files()),
        ("share/" + package_name + "/config/robustness", config_files("robustness")),
        ("share/" + package_name + "/config/tune", config_files("tune")),
    ],
    install_requires=[
        "setuptools",
        "numpy",
        "pyyaml",
        "rosbags",
        "mcap",
        "zstandard",
        "zlib-ng",
        "matplotlib",
        "dask",
        "distributed",
        "tqdm",
        "setproctitle",
        "foxglove-sdk",
        "optuna",
        "control",
    ],
    zip_safe=True,
    extras_require={"test": ["pytest"]},
    description="Full-order voltage-fed hybrid step motor plant with H-bridges, encoder, Hall "
    "sensors and single-link load; bag recorder, launcher, analysis and CLI.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "motor_plant = stepper_sim.nodes.motor_plant:main",
            "bag_recorder = stepper_sim.nodes.bag_recorder:main",
            "bag_player = stepper_sim.nodes.bag_player:main",
            "stepper = stepper_sim.cli:main",
        ]
    },
)
