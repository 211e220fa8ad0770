"""ament_python package setup (colcon, or pip on a machine without ROS)."""

from setuptools import find_packages, setup

package_name = "stepper_interfaces"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy"],
    zip_safe=True,
    extras_require={"test": ["pytest"]},
    description="Topic contract of the stepper learning-control graph: topic names, QoS, "
    "Float64MultiArray layouts, parameter declarations and node helpers.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
