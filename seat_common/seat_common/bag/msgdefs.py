"""Full ``ros2msg`` message definitions, as rosbag2's MCAP storage plugin writes them.

A schema in a rosbag2 MCAP file holds the root type's ``.msg`` text followed by every
dependency it needs, recursively and without repetition. Each dependency is introduced by a
line of 80 ``=`` and a line ``MSG: pkg/Type``. The order is the one of
``rosbag2_storage_mcap``'s ``MessageDefinitionCache``: a depth-first walk where the
dependencies of each definition are visited in sorted order of the names as written in the
``.msg`` text (``std_msgs/Header``, not ``std_msgs/msg/Header``).

``.msg`` files are looked up as ``<prefix>/share/<pkg>/msg/<Type>.msg`` for every prefix in
``AMENT_PREFIX_PATH`` and for ``sys.prefix`` (where the PyPI ROS wheels install them).
No rclpy is needed.
"""
from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

from ..errors import BagError

__all__ = [
    "SEPARATOR",
    "normalize_type_name",
    "search_prefixes",
    "find_interface_file",
    "message_definition",
    "type_description_hash",
]

#: The line rosbag2 puts between two definitions (80 ``=``).
SEPARATOR = "=" * 80

_TYPE_RE = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
# The same field-type pattern as rosbag2_storage_mcap's MSG_FIELD_TYPE_REGEX.
_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})


def _split(type_name: str) -> tuple[str, str, str]:
    match = _TYPE_RE.match(type_name)
    if match is None:
        raise BagError(
            f"message type {type_name!r} is not understood: expected 'pkg/msg/Type' "
            "(for example 'sensor_msgs/msg/Imu')") from None
    pkg, ns, name = match.groups()
    return pkg, ns or "msg", name


def normalize_type_name(type_name: str) -> str:
    """Return the canonical ``pkg/msg/Type`` form of ``pkg/Type`` or ``pkg/msg/Type``.

    Raises
    ------
    BagError
        If the name does not have that shape.
    """
    pkg, ns, name = _split(type_name)
    return f"{pkg}/{ns}/{name}"


def search_prefixes() -> tuple[Path, ...]:
    """The install prefixes searched for ``share/<pkg>/msg/*.msg``, in order.

    ``AMENT_PREFIX_PATH`` entries first (a sourced ROS install or colcon workspace), then
    ``sys.prefix`` (the virtualenv holding the PyPI wheels).
    """
    entries = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    entries.append(sys.prefix)
    seen: list[Path] = []
    for entry in entries:
        path = Path(entry)
        if path not in seen:
            seen.append(path)
    return tuple(seen)


def find_interface_file(type_name: str, extension: str = ".msg") -> Path:
    """Path of the interface file of ``type_name`` (``.msg`` by default).

    Raises
    ------
    BagError
        If no prefix holds it; the message names the type and the prefixes searched.
    """
    return _find(type_name, extension, search_prefixes())


@lru_cache(maxsize=512)
def _find(type_name: str, extension: str, prefixes: tuple[Path, ...]) -> Path:
    pkg, ns, name = _split(type_name)
    for prefix in prefixes:
        candidate = prefix / "share" / pkg / ns / f"{name}{extension}"
        if candidate.is_file():
            return candidate
    where = ", ".join(str(p / "share") for p in prefixes)
    raise BagError(
        f"unknown message type {type_name!r}: no {pkg}/{ns}/{name}{extension} under {where}; "
        "install the interface package or add its prefix to AMENT_PREFIX_PATH") from None


def _dependencies(text: str, package: str) -> list[str]:
    deps: set[str] = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` schema text of ``type_name``, dependencies included.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (or ``pkg/Type``), e.g. ``"sensor_msgs/msg/Imu"``.

    Returns
    -------
    str
        The root ``.msg`` text, then for each dependency ``"\\n" + 80 '=' + "\\nMSG: pkg/Type\\n"``
        and its text, exactly as rosbag2 writes the MCAP schema data.

    Raises
    ------
    BagError
        If the type, or one of its dependencies, has no ``.msg`` file.
    """
    return _definition(normalize_type_name(type_name), search_prefixes())


@lru_cache(maxsize=256)
def _definition(type_name: str, prefixes: tuple[Path, ...]) -> str:
    seen: set[str] = set()

    def text_of(name: str) -> str:
        try:
            return _find(name, ".msg", prefixes).read_text(encoding="utf-8")
        except BagError:
            if name == type_name:
                raise
            raise BagError(
                f"message type {type_name!r} depends on {name!r}, which has no .msg file "
                f"under {', '.join(str(p / 'share') for p in prefixes)}") from None

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"definition of {type_name!r} nests deeper than 50 levels") from None
        text = text_of(name)
        package = _split(name)[0]
        out = [text]
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                out.append(f"\n{SEPARATOR}\nMSG: {dep}\n")
                out.append(append(dep, depth - 1))
        return "".join(out)

    return append(type_name, 50)


def type_description_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type hash of ``type_name``, or ``""`` if it is not installed.

    Read from the ``<Type>.json`` type description that rosidl installs next to the
    ``.msg`` file. rosbag2 stores it as ``type_description_hash``; it is optional.
    """
    try:
        path = find_interface_file(type_name, ".json")
    except BagError:
        return ""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    wanted = normalize_type_name(type_name)
    for entry in data.get("type_hashes", ()):
        if entry.get("type_name") == wanted:
            return str(entry.get("hash_string", ""))
    return ""
