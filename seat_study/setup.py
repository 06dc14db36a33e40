from setuptools import find_packages, setup

package_name = "seat_study"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # what a plain `pip install` needs (no ROS); colcon builds from package.xml
    install_requires=["setuptools", "numpy", "scipy", "control", "numba", "daqp", "matplotlib", "dask", "distributed"],
    zip_safe=True,
    description="The offline side of the seat stack, no ROS",
    license="Apache-2.0",
)
