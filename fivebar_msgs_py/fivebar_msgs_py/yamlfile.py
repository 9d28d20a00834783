"""Reading the cell's YAML inputs (scenario and parameter files) safely (pure Python: no ROS import).

A file must be a regular file of at most ``max_bytes`` (a FIFO, a device such as /dev/zero or a
directory is refused before it is read). The YAML is parsed with YAML 1.2 numbers (``1.0e9`` and
``1e-3`` are floats, as in YAML 1.2 and JSON), duplicate keys refused and anchors/aliases refused
(a "billion laughs" document cannot expand).
"""
from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml

#: Largest YAML input read [bytes]: 2 MiB hold ~80,000 waypoints.
MAX_YAML_BYTES = 2 * 1024 * 1024

_BaseLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class YamlInputError(ValueError):
    """A YAML input that is not read: not a regular file, too large, not valid or ambiguous YAML."""


class StrictLoader(_BaseLoader):
    """SafeLoader with YAML 1.2 floats, no duplicate keys and no aliases."""

    def construct_object(self, node, deep=False):
        if node in self.constructed_objects or node in self.recursive_objects:
            raise yaml.constructor.ConstructorError(
                None, None, "anchors and aliases (*name) are not allowed", node.start_mark)
        return super().construct_object(node, deep=deep)

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, f"a mapping key must be a scalar, got {key!r}", key_node.start_mark) from None
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        # keys were constructed above: forget them, or the alias check would refuse them now
        for key_node, _ in node.value:
            self.constructed_objects.pop(key_node, None)
        return super().construct_mapping(node, deep=deep)


StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?|[0-9][0-9_]*[eE][-+]?[0-9]+"
               r"|\.[0-9_]+(?:[eE][-+]?[0-9]+)?)$"),
    list("-+0123456789."))


def parse_yaml(text: str, what: str) -> Any:
    """The YAML document ``text`` (StrictLoader); YamlInputError names ``what``."""
    try:
        return yaml.load(text, Loader=StrictLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise YamlInputError(f"{what}: not valid YAML: {exc.problem or exc.context}{where}") from None
    except yaml.YAMLError as exc:
        raise YamlInputError(f"{what}: not valid YAML: {exc}") from None
    except RecursionError:
        raise YamlInputError(f"{what}: not valid YAML: nested too deeply") from None


def read_text_file(path: str | Path, what: str, max_bytes: int = MAX_YAML_BYTES) -> str:
    """The text of a regular file of at most ``max_bytes`` bytes; YamlInputError names ``what``."""
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; the fstat below then refuses it
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise YamlInputError(f"{what} {str(path)!r}: cannot read it ({exc.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise YamlInputError(f"{what} {str(path)!r}: not a regular file")
        if info.st_size > max_bytes:
            raise YamlInputError(f"{what} {str(path)!r}: {info.st_size} bytes, larger than {max_bytes} bytes")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise YamlInputError(f"{what} {str(path)!r}: cannot read it ({exc.strerror})") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise YamlInputError(f"{what} {str(path)!r}: larger than {max_bytes} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise YamlInputError(f"{what} {str(path)!r}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def read_yaml_file(path: str | Path, what: str, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """read_text_file + parse_yaml."""
    return parse_yaml(read_text_file(path, what, max_bytes), f"{what} {str(path)!r}")
