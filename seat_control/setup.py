from setuptools import find_packages, setup

package_name = "seat_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # what a plain `pip install` needs (no ROS); colcon builds from package.xml
    install_requires=["setuptools", "numpy", "scipy", "control", "numba", "daqp"],
    zip_safe=True,
    description="Seat controllers (LQR, sky-hook, passive), ISO 2631-1 metrics and their nodes",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "lqr_controller = seat_control.nodes.controller_node:main",
            "comfort_monitor = seat_control.nodes.comfort_monitor_node:main",
        ]
    },
)
