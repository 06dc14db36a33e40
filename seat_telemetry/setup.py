from setuptools import find_packages, setup

package_name = "seat_telemetry"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # what a plain `pip install` needs (no ROS); colcon builds from package.xml
    install_requires=["setuptools"],
    zip_safe=True,
    description="The seat stack's data out of the graph",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "recorder = seat_telemetry.nodes.recorder_node:main",
        "foxglove_bridge = seat_telemetry.nodes.bridge_node:main",
    ]},
)
