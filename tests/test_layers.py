"""The numerical core imports no rclpy (DESIGN.md section 2), and the polling seam onto
rclpy internals still matches rclpy (fails loudly if a new rclpy changes them)."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

CORE = [
    "seat_sim.params", "seat_sim.model", "seat_sim.discrete", "seat_sim.kernels",
    "seat_sim.tyre", "seat_sim.paramspec",
    "seat_common.interfaces", "seat_common.paramspec", "seat_common.bag", "seat_common.cdr",
    "seat_common.csvtable", "seat_common.loop", "seat_sim.device", "seat_common.publisher_pin",
    "seat_hardware.protocol", "seat_hardware.transport", "seat_hardware.emulator",
    "seat_hardware.session", "seat_hardware.secure",
    "seat_canopen.bus", "seat_canopen.cia402", "seat_canopen.faults", "seat_canopen.hub",
    "seat_canopen.drive", "seat_canopen.link", "seat_canopen.driver", "seat_canopen.buslog",
    "seat_canopen.nodes.canopen_params", "seatstack.launch.canopen",
    "road_profile.iso8608", "road_profile.synthesis", "road_profile.timebase",
    "road_profile.csv_road",
    "seat_control.lqr", "seat_control.controllers", "seat_control.closed_loop",
    "seat_control.comfort", "seat_control.comfort.shock", "seat_control.level",
    "seat_control.comfort.monitor", "seat_telemetry.batching", "seat_telemetry.discovery",
    "seat_control.runtime", "seat_control.drive_end", "seat_control.nodes.controller_params",
    "seat_sim.drive", "seat_sim.road_ring", "seat_sim.nodes.sim_params", "seat_common.lockstep",
]
#: The offline packages (a laptop without ROS installs them): every module of them.
OFFLINE_PACKAGES = ("seat_study", "seat_analysis")
_ROOT = Path(__file__).resolve().parents[1]
CORE += [f"{pkg}.{f.stem}" if f.stem != "__init__" else pkg
         for pkg in OFFLINE_PACKAGES for f in sorted((_ROOT / pkg / pkg).glob("*.py"))]


#: One fresh interpreter imports every core module with rclpy blocked: a module that pulls
#: rclpy in (itself or through another) fails to import, and says through which import. A
#: failed import is not cached, so a later module that needs it fails too. (One process
#: instead of one per module: the imports are ~2 s of CPU each on this machine.)
_PROBE = """
import importlib, json, sys, traceback
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "rclpy" or name.startswith("rclpy."):
            raise ImportError("rclpy is blocked")
sys.meta_path.insert(0, Block())
out = {}
for m in sys.argv[1:]:
    try:
        importlib.import_module(m)
        out[m] = "ok"
    except ImportError:
        out[m] = traceback.format_exc(limit=-3)
print(json.dumps({"modules": out, "rclpy_loaded": "rclpy" in sys.modules}))
"""


@pytest.fixture(scope="module")
def core_imports():
    import json
    p = subprocess.run([sys.executable, "-c", _PROBE, *CORE], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("module", CORE)
@pytest.mark.slow
def test_core_module_does_not_import_rclpy(module, core_imports):
    assert core_imports["modules"][module] == "ok", f"{module} pulls in rclpy"
    assert core_imports["rclpy_loaded"] is False


@pytest.mark.parametrize("pkg", OFFLINE_PACKAGES)
def test_the_offline_packages_name_no_ros_module(pkg):
    """Not even inside a function: no import of rclpy or of a ROS message package."""
    bad = []
    for f in sorted((_ROOT / pkg / pkg).glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad += [f"{f.name}: {n}" for n in names
                    if n.split(".")[0] in ("rclpy", "rosidl_runtime_py", "launch", "launch_ros")
                    or n.split(".")[0].endswith("_msgs")]
    assert not bad, bad


_STUDY_WITHOUT_ROS = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("rclpy", "rosidl_runtime_py") or name.endswith("_msgs"):
            raise ImportError(name + " is blocked")
sys.meta_path.insert(0, Block())
from seat_study.engine import Scenario, run_scenario
from seat_analysis.metrics import comfort_result
r = run_scenario(Scenario(road_class="C", speed_kmh=60, distance_m=30.0))
print(round(r.summary["aw_rms"], 6), "rclpy" in sys.modules)
"""


@pytest.mark.slow
def test_a_drive_of_the_offline_engine_runs_without_ros():
    p = subprocess.run([sys.executable, "-c", _STUDY_WITHOUT_ROS], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    aw, loaded = p.stdout.split()
    assert float(aw) > 0.1 and loaded == "False"


@pytest.mark.slow
def test_the_import_probe_catches_a_module_that_imports_rclpy():
    """The probe itself: a node module (which needs rclpy) is reported."""
    p = subprocess.run([sys.executable, "-c", _PROBE, "seat_common.node", "seat_sim.params"],
                       capture_output=True, text=True, timeout=300)
    import json
    got = json.loads(p.stdout.strip().splitlines()[-1])["modules"]
    assert "rclpy is blocked" in got["seat_common.node"]
    assert got["seat_sim.params"] == "ok"


@pytest.mark.ros
def test_polling_seam_matches_rclpy(ros_domain_id):
    import time

    import rclpy
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Float64

    from seat_common.polling import PolledSubscription, SubscriptionWaiter
    rclpy.init()
    try:
        node = rclpy.create_node("seam_probe")
        pub = node.create_publisher(Float64, "seam_probe", 10)
        sub = PolledSubscription(node, Float64, "seam_probe", QoSProfile(depth=10))
        assert sub.sub not in list(node.subscriptions)       # hidden from executors
        assert not any(h in list(node.waitables) for h in sub.sub.event_handlers)
        waiter = SubscriptionWaiter(node, [sub])
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert waiter.wait(0.01) is False
        pub.publish(Float64(data=4.5))
        assert waiter.wait(5.0) is True
        msg, info = sub.take()
        assert msg.data == 4.5
        assert info["received_timestamp"] >= info["source_timestamp"] > 0
        assert sub.take() is None
        sub.destroy()
        node.destroy_node()
    finally:
        rclpy.shutdown()


@pytest.mark.ros
def test_unknown_override_seam_matches_rclpy(ros_domain_id):
    import rclpy

    from seat_common.node import StartupError, check_unknown_overrides
    from seat_common.paramspec import ParamSpec
    rclpy.init(args=["x", "--ros-args", "-p", "typo_param:=1.0"])
    try:
        node = rclpy.create_node("override_probe")
        with pytest.raises(StartupError, match="unknown parameter 'typo_param'"):
            check_unknown_overrides(node, (ParamSpec("real_param", 1.0, "a parameter"),))
        node.destroy_node()
    finally:
        rclpy.shutdown()
