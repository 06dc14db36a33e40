"""The packages' declared dependencies are their real ones, and they form the drawing in
docs/architecture.md, which has no cycle.

Reads each package.xml and every import (``import x`` / ``from x import``, plus the module
paths a launcher names in strings, such as ``"seat_hardware.nodes.driver_node"``) of the
package's Python files. rosdep and colcon on a full ROS install resolve a package from its
package.xml alone, so an undeclared import is a broken install there.
"""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: package -> (its folder holding package.xml, the Python package folder)
PACKAGES = {
    "seat_common": ("seat_common", "seat_common/seat_common"),
    "seat_sim": ("seat_sim", "seat_sim/seat_sim"),
    "road_profile": ("road_profile", "road_profile/road_profile"),
    "seat_control": ("seat_control", "seat_control/seat_control"),
    "seat_hardware": ("seat_hardware", "seat_hardware/seat_hardware"),
    "seat_canopen": ("seat_canopen", "seat_canopen/seat_canopen"),
    "seat_study": ("seat_study", "seat_study/seat_study"),
    "seat_analysis": ("seat_analysis", "seat_analysis/seat_analysis"),
    "seat_telemetry": ("seat_telemetry", "seat_telemetry/seat_telemetry"),
    "seatstack": ("ros2_ws/src/seatstack", "ros2_ws/src/seatstack/seatstack"),
}

#: top-level Python module -> its rosdep key. ROS packages (rclpy, *_msgs, launch, ...) are
#: their own key; third-party modules use rosdep's python keys, "-pip" where rosdep installs
#: the PyPI wheel.
ROSDEP_KEY = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
    "numba": "python3-numba", "control": "python3-control-pip",
    "matplotlib": "python3-matplotlib", "psutil": "python3-psutil", "rich": "python3-rich",
    "zstandard": "python3-zstandard", "lz4": "python3-lz4",
    "mcap": "python3-mcap-pip", "mcap_ros2": "python3-mcap-ros2-support-pip",
    "rosbags": "python3-rosbags-pip", "foxglove": "python3-foxglove-sdk-pip",
    "websockets": "python3-websockets", "daqp": "python3-daqp-pip",
    "distributed": "python3-distributed-pip", "dask": "python3-dask-pip",
    "can": "python3-can-pip", "canopen": "python3-canopen-pip",
}
ROS_MODULES = {"rclpy", "launch", "launch_ros", "ament_index_python", "rcl_interfaces",
               "builtin_interfaces", "rosgraph_msgs", "std_msgs", "sensor_msgs",
               "geometry_msgs", "trajectory_msgs", "diagnostic_msgs", "lifecycle_msgs"}
#: declared but never imported by name: none today; a key added here needs a reason
RUNTIME_ONLY: dict[str, set[str]] = {}

_MODULE_STRING = re.compile(r"""["']((%s)(?:\.[a-z_]+)+)[:"']""" % "|".join(PACKAGES))


def _is_module(dotted: str) -> bool:
    """A dotted name in a string is a module path only if the module's file exists."""
    top, *rest = dotted.split(".")
    base = REPO / PACKAGES[top][1] / Path(*rest) if rest else REPO / PACKAGES[top][1]
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _files(pkg: str) -> list[Path]:
    root = REPO / PACKAGES[pkg][1]
    files = sorted(root.rglob("*.py"))
    if pkg == "seatstack":
        files += sorted((REPO / PACKAGES[pkg][0] / "launch").glob("*.py"))
    return [f for f in files if "__pycache__" not in f.parts]


def imported_modules(pkg: str) -> set[str]:
    """Top-level modules the package imports (standard library and itself left out)."""
    found: set[str] = set()
    for f in _files(pkg):
        text = f.read_text(encoding="utf-8")
        for node in ast.walk(ast.parse(text, str(f))):
            if isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
        found.update(m.group(2) for m in _MODULE_STRING.finditer(text) if _is_module(m.group(1)))
    return {m for m in found if m not in sys.stdlib_module_names and m != pkg}


def declared(pkg: str) -> set[str]:
    tree = ET.parse(REPO / PACKAGES[pkg][0] / "package.xml")
    assert tree.getroot().findtext("name") == pkg
    return {e.text.strip() for tag in ("depend", "exec_depend")
            for e in tree.getroot().iter(tag)}


def key_of(module: str) -> str:
    if module in PACKAGES or module in ROS_MODULES:
        return module
    assert module in ROSDEP_KEY, f"no rosdep key known for module {module!r}: add it"
    return ROSDEP_KEY[module]


def drawn_edges() -> set[tuple[str, str]]:
    """The ``a --> b`` edges of the mermaid drawing in docs/architecture.md."""
    text = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    block = re.search(r"```mermaid\n(.*?)```", text, re.S)
    assert block, "docs/architecture.md has no mermaid drawing of the packages"
    return set(re.findall(r"^\s*(\w+)\s*-->\s*(\w+)\s*$", block.group(1), re.M))


@pytest.mark.parametrize("pkg", sorted(PACKAGES))
def test_every_import_is_declared_in_package_xml(pkg):
    needed = {key_of(m) for m in imported_modules(pkg)}
    missing = needed - declared(pkg)
    assert not missing, f"{pkg}/package.xml lacks exec_depend {sorted(missing)}"


@pytest.mark.parametrize("pkg", sorted(PACKAGES))
def test_package_xml_declares_nothing_the_package_does_not_use(pkg):
    needed = {key_of(m) for m in imported_modules(pkg)} | RUNTIME_ONLY.get(pkg, set())
    stale = declared(pkg) - needed
    assert not stale, f"{pkg}/package.xml declares unused {sorted(stale)}"


def test_sibling_dependencies_are_the_drawing_and_have_no_cycle():
    xml_edges = {(p, d) for p in PACKAGES for d in declared(p) if d in PACKAGES}
    import_edges = {(p, m) for p in PACKAGES for m in imported_modules(p) if m in PACKAGES}
    drawn = drawn_edges()
    assert xml_edges == drawn, (f"package.xml not in the drawing: {sorted(xml_edges - drawn)}; "
                                f"drawn, not declared: {sorted(drawn - xml_edges)}")
    assert import_edges == drawn, (f"imports not in the drawing: {sorted(import_edges - drawn)}; "
                                   f"drawn, not imported: {sorted(drawn - import_edges)}")
    graph: dict[str, set[str]] = {p: set() for p in PACKAGES}
    for a, b in drawn:
        graph[a].add(b)
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as e:      # pragma: no cover - the failure message
        pytest.fail(f"import cycle between packages: {e.args[1]}")
    assert order[0] == "seat_common" and order[-1] == "seatstack"


def _module_of(f: Path) -> str:
    for pkg, (_, src) in PACKAGES.items():
        root = REPO / src
        if f.is_relative_to(root):
            parts = [pkg, *f.relative_to(root).with_suffix("").parts]
            return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
    raise AssertionError(f)


def file_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (at module level or inside a function:
    a lazy import is an import too), for every file of every package."""
    files = {_module_of(f): f for pkg in PACKAGES for f in _files(pkg)
             if f.is_relative_to(REPO / PACKAGES[pkg][1])}
    graph: dict[str, set[str]] = {m: set() for m in files}
    for mod, f in files.items():
        is_pkg = f.name == "__init__.py"
        base = mod.split(".") if is_pkg else mod.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"), str(f))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                root = (node.module or "") if node.level == 0 else ".".join(
                    base[:len(base) - node.level + 1] + ([node.module] if node.module else []))
                targets = [root] + [f"{root}.{a.name}" for a in node.names]
            for t in targets:
                while t and t not in files:
                    t = t.rpartition(".")[0]
                if t and t != mod and not mod.startswith(t + "."):
                    graph[mod].add(t)
    return graph


def test_no_import_cycle_between_files():
    graph = file_graph()
    # the graph sees relative, absolute and lazy imports (what a cycle would be made of)
    assert "seat_study.compare_figures" in graph["seat_study.compare"]
    assert {"seat_control.mpc", "seat_control.pid"} <= graph["seat_control.controllers"]
    try:
        list(TopologicalSorter(graph).static_order())
    except CycleError as e:
        pytest.fail(f"import cycle between files: {' -> '.join(e.args[1])}")


def test_no_package_holds_more_than_a_quarter_of_the_lines():
    def lines(files) -> int:
        return sum(len(f.read_text(encoding="utf-8").splitlines()) for f in files)
    per = {pkg: lines(_files(pkg)) for pkg in PACKAGES}
    total = sum(per.values()) + lines((REPO / "benchmarks").glob("*.py")) + lines(
        (REPO / "tools").glob("*.py"))
    big = {p: f"{100 * n / total:.0f} %" for p, n in per.items() if n > total / 4}
    assert not big, f"packages over 25 % of the {total} lines: {big}"


def test_a_cycle_is_caught():
    """The cycle check itself: the two cycles this layout removed (the monitor importing the
    bringup's MCAP layer; road_profile <-> seat_sim via the hardware emulator)."""
    for edges in ({("seat_control", "seatstack"), ("seatstack", "seat_control")},
                  {("road_profile", "seat_sim"), ("seat_sim", "road_profile")}):
        graph: dict[str, set[str]] = {}
        for a, b in edges:
            graph.setdefault(a, set()).add(b)
        with pytest.raises(CycleError):
            list(TopologicalSorter(graph).static_order())


def test_each_package_is_linked_into_the_workspace():
    src = REPO / "ros2_ws" / "src"
    for pkg, (folder, _) in PACKAGES.items():
        assert (src / pkg / "package.xml").resolve() == (REPO / folder / "package.xml").resolve()
