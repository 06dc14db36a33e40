from setuptools import find_packages, setup

package_name = "seat_analysis"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # what a plain `pip install` needs (no ROS); colcon builds from package.xml
    install_requires=["setuptools", "numpy", "scipy", "matplotlib", "pyyaml", "mcap", "zstandard", "lz4"],
    zip_safe=True,
    description="Replay analysis of recorded seat-stack bags, no ROS",
    license="Apache-2.0",
)
