from setuptools import find_packages, setup

package_name = "road_profile"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # what a plain `pip install` needs (no ROS); colcon builds from package.xml
    install_requires=["setuptools", "numpy"],
    zip_safe=True,
    description="ISO 8608 road profiles and the road publisher node",
    license="Apache-2.0",
    entry_points={"console_scripts": ["road_profile_node = road_profile.nodes.road_node:main"]},
)
