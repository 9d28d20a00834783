"""Message definitions and type hashes of ROS 2 message types, as rosbag2 writes them into MCAP.

``message_definition('sensor_msgs/msg/JointState')`` is the rosbag2 ``ros2msg`` schema text: the type's
``.msg`` file, then for every nested type (recursively, each once) a line of 80 ``=``, a line
``MSG: pkg/Type`` and that type's ``.msg`` text.

The ``.msg`` files are looked up in ``share/<pkg>/msg/<Type>.msg`` under, in order: every prefix of
``AMENT_PREFIX_PATH``, ``sys.prefix`` (a venv holding the ROS wheels), and the install prefix of the
package's Python module (``<prefix>/lib/pythonX.Y/site-packages/<pkg>`` -> ``<prefix>``).

Type hashes (``RIHS01_<64 hex>``, REP 2011) come from the ``share/<pkg>/msg/<Type>.json`` type
description that rosidl generates next to the ``.msg`` (key ``type_hashes``). rclpy 7.1.6 offers no
hash attribute on message classes; the graph's ``TopicEndpointInfo.topic_type_hash`` (a
``rclpy.type_hash.TypeHash`` whose ``str()`` is the RIHS01 string) gives the same value for a live
publisher, see :func:`type_hash_from_endpoint`.
"""
from __future__ import annotations

import functools
import importlib.util
import json
import os
import re
import sys
from pathlib import Path

SEPARATOR = "=" * 80

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring", "float", "double", "octet"}


class DefinitionError(LookupError):
    """A message type whose .msg definition cannot be found or parsed."""


def split_type(type_name: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type')."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise DefinitionError(f"{type_name!r} is not a message type name like 'pkg/msg/Type'")


def _prefixes() -> list[Path]:
    out: list[Path] = []
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            out.append(Path(p))
    out.append(Path(sys.prefix))
    return out


def _module_prefix(pkg: str) -> Path | None:
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    loc = Path(list(spec.submodule_search_locations)[0]).resolve()
    # <prefix>/lib/pythonX.Y/site-packages/<pkg> or <prefix>/local/lib/... : climb to the dir holding 'lib'
    for parent in loc.parents:
        if parent.name == "lib":
            return parent.parent
    return None


@functools.lru_cache(maxsize=None)
def find_interface_file(pkg: str, name: str, suffix: str = ".msg") -> Path:
    """Path of ``share/<pkg>/msg/<name><suffix>``; raises :class:`DefinitionError`."""
    tried = []
    candidates = list(_prefixes())
    mp = _module_prefix(pkg)
    if mp is not None:
        candidates.append(mp)
    for prefix in candidates:
        path = prefix / "share" / pkg / "msg" / f"{name}{suffix}"
        tried.append(str(path))
        if path.is_file():
            return path
    raise DefinitionError(f"no definition of {pkg}/msg/{name}: none of {tried} exists "
                          f"(set AMENT_PREFIX_PATH to the ROS install prefix)")


_FIELD = re.compile(r"^\s*([A-Za-z_][\w/]*)(?:<=\d+)?(\[[^\]]*\])?\s+\S")


def nested_types(pkg: str, text: str) -> list[str]:
    """Non-primitive field types of a .msg text, as 'pkg/Type', in order of appearance."""
    out = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _FIELD.match(line)
        if not m:
            continue
        base = m.group(1)
        rest = line[m.end(1):].lstrip()
        # a constant 'TYPE NAME=VALUE' is a primitive; skip constants of any type
        if "=" in rest.split("#", 1)[0] and base in PRIMITIVES:
            continue
        if base in PRIMITIVES:
            continue
        if "/" in base:
            p, t = split_type(base)
        elif base == "Header":
            p, t = "std_msgs", "Header"
        else:
            p, t = pkg, base
        out.append(f"{p}/{t}")
    return out


@functools.lru_cache(maxsize=None)
def _msg_text(pkg: str, name: str) -> str:
    return find_interface_file(pkg, name).read_text()


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The rosbag2 ``ros2msg`` concatenated definition of ``type_name`` (e.g. 'sensor_msgs/msg/Imu')."""
    pkg, name = split_type(type_name)
    root = _msg_text(pkg, name)
    seen = {f"{pkg}/{name}"}
    blocks: list[str] = []

    def visit(p: str, text: str) -> None:
        for dep in nested_types(p, text):
            if dep in seen:
                continue
            seen.add(dep)
            dp, dn = dep.split("/")
            dtext = _msg_text(dp, dn)
            blocks.append(f"{SEPARATOR}\nMSG: {dep}\n{dtext}")
            visit(dp, dtext)

    visit(pkg, root)
    text = root
    for b in blocks:
        if not text.endswith("\n"):
            text += "\n"
        text += b
    return text


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str | None:
    """'RIHS01_...' of ``type_name`` from its generated type description, or None if not found."""
    pkg, name = split_type(type_name)
    try:
        path = find_interface_file(pkg, name, ".json")
        data = json.loads(path.read_text())
    except (DefinitionError, OSError, ValueError):
        return None
    full = f"{pkg}/msg/{name}"
    for item in data.get("type_hashes", []):
        if item.get("type_name") == full:
            return str(item.get("hash_string"))
    return None


def type_hash_from_endpoint(info) -> str | None:
    """RIHS01 string of a ``rclpy.topic_endpoint_info.TopicEndpointInfo`` (None if it carries none)."""
    h = getattr(info, "topic_type_hash", None)
    if h is None or getattr(h, "version", -1) <= 0:
        return None
    text = str(h)
    return text if text.startswith("RIHS") else None


def message_class(type_name: str):
    """The Python message class of ``type_name`` (imports ``pkg.msg``); raises :class:`DefinitionError`."""
    pkg, name = split_type(type_name)
    try:
        module = importlib.import_module(f"{pkg}.msg")
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise DefinitionError(f"message type {type_name} is not importable here ({exc})") from None
