from setuptools import find_packages, setup

package_name = "seat_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # what a plain `pip install` needs (no ROS); colcon builds from package.xml
    install_requires=["setuptools", "numpy", "scipy", "numba"],
    zip_safe=True,
    description="Quarter-bus + actuated seat plant and its simulator node",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "seat_sim_node = seat_sim.nodes.sim_node:main",
    ]},
)
