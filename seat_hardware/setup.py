from setuptools import find_packages, setup

package_name = "seat_hardware"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Frame protocol, links, embedded-controller emulator and ROS driver of the real seat",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "seat_driver_node = seat_hardware.nodes.driver_node:main",
        "seat_emulator = seat_hardware.emulator:main",
    ]},
)
