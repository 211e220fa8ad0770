"""ament_python package setup (colcon, or pip on a machine without ROS)."""

from setuptools import find_packages, setup

package_name = "stepper_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=[
        "setuptools",
        "numpy",
        "scipy",
        "pyyaml",
        "rosbags",
        "mcap",
        "mcap-ros2-support",
        "matplotlib",
    ],
    zip_safe=True,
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
