from setuptools import find_packages, setup

package_name = "seat_canopen"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["eds/*.eds"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/eds", ["seat_canopen/eds/seat_drive.eds"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    description="CiA 402 CANopen driver, emulated servo drive and CAN bus hub of the seat",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "seat_canopen_driver = seat_canopen.nodes.canopen_driver_node:main",
        "seat_canopen_drive = seat_canopen.drive:main",
        "seat_can_hub = seat_canopen.hub:main",
    ]},
)
