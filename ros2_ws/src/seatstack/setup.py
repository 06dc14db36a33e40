from glob import glob

from setuptools import find_packages, setup

package_name = "seatstack"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"seatstack": ["config/*.yaml", "config/*.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
        ("share/" + package_name + "/config", glob("seatstack/config/*")),
        ("share/" + package_name + "/foxglove", glob("foxglove/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    description="Bringup of the seat stack: the seatstack CLI, the launcher, its parameters, "
                "the launch file and the Foxglove layout",
    license="Apache-2.0",
)
