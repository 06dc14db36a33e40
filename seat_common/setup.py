from setuptools import find_packages, setup

package_name = "seat_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={'seat_common.bag': ['py.typed']},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # what a plain `pip install` needs (no ROS); colcon builds from package.xml
    install_requires=["setuptools", "numpy", "pyyaml", "mcap", "mcap-ros2-support", "zstandard", "lz4"],
    zip_safe=True,
    description="Contract, node plumbing and MCAP layer of the seat stack",
    license="Apache-2.0",
    entry_points={"console_scripts": [

    ]},
)
