"""ament_python package setup (colcon, or pip on a machine without ROS)."""

from setuptools import find_packages, setup

package_name = "stepper_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "scipy", "numba>=0.68,<0.69"],
    zip_safe=True,
    extras_require={"test": ["pytest"]},
    description="Kalman speed filter, reference generator, position/learning controller and "
    "current loop of the learning position controls for hybrid step motors.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "speed_filter = stepper_control.nodes.speed_filter:main",
            "position_controller = stepper_control.nodes.position_controller:main",
            "current_controller = stepper_control.nodes.current_controller:main",
        ]
    },
)
