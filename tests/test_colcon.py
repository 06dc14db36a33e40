"""`colcon build` of ros2_ws/ in a temporary copy (pip's colcon-core, colcon-ros and
ros-jazzy-ament-package), and the installed executables where `ros2 run` looks for them."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    shutil.copytree(REPO / "ros2_ws" / "src", ws / "src", symlinks=False,
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "build"))
    env = dict(os.environ, PATH=f"{VENV_BIN}:{os.environ['PATH']}")
    p = subprocess.run([str(VENV_BIN / "colcon"), "build", "--event-handlers",
                        "console_direct-"], cwd=ws, env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return ws / "install"


@pytest.mark.parametrize("pkg,exe", [
    ("seat_sim", "seat_sim_node"),
    ("seat_control", "lqr_controller"),
    ("seat_control", "comfort_monitor"),
    ("road_profile", "road_profile_node"),
    ("seat_hardware", "seat_driver_node"),
    ("seat_hardware", "seat_emulator"),
    ("seat_canopen", "seat_canopen_driver"),
    ("seat_canopen", "seat_canopen_drive"),
    ("seat_canopen", "seat_can_hub"),
    ("seat_telemetry", "recorder"),
    ("seat_telemetry", "foxglove_bridge"),
])
@pytest.mark.slow
def test_executables_install_to_lib_pkg(built, pkg, exe):
    assert (built / pkg / "lib" / pkg / exe).is_file()
    # the ament index marks the package, as `ros2 pkg list` reads it
    assert (built / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).exists()


@pytest.mark.slow
def test_launch_file_and_params_are_installed(built):
    share = built / "seatstack" / "share" / "seatstack"
    launch = (share / "launch" / "seatstack.launch.py").read_text()
    for exe in ("seat_sim_node", "lqr_controller", "comfort_monitor", "road_profile_node",
                "recorder", "foxglove_bridge"):
        assert f'"{exe}"' in launch
    compile(launch, "seatstack.launch.py", "exec")
    assert (share / "config" / "seatstack.yaml").is_file()


@pytest.mark.slow
@pytest.mark.ros
def test_installed_node_runs_and_refuses_a_bad_parameter(built):
    site = sorted(str(p) for p in built.glob("*/lib/python3.*/site-packages"))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(site))
    p = subprocess.run([sys.executable, str(built / "seat_sim" / "lib" / "seat_sim" /
                                            "seat_sim_node"),
                        "--ros-args", "-p", "Ta:=-0.5"], env=env, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2
    assert "parameter Ta" in p.stderr and "Traceback" not in p.stderr


def test_shipped_params_file_is_valid_for_the_launcher():
    from seatstack.launch.graph import RunOptions, build_params
    cfg = REPO / "ros2_ws" / "src" / "seatstack" / "seatstack" / "config" / "seatstack.yaml"
    params = build_params(RunOptions(params=str(cfg)))
    assert params["seat_sim"]["ros__parameters"]["m1"] == 100.0
