"""Where each module the cell's packages import comes from, and the check that package.xml says so.

`rosdep install --from-paths src` installs exactly what a package.xml declares, so every third-party
top-level module a package imports needs its rosdep key there: ``<depend>``/``<exec_depend>`` for the
package's modules and launch files, ``<test_depend>`` (or one of the former) for its ``test/`` folder.
Keys were checked against ros/rosdistro: ROS packages in ``jazzy/distribution.yaml``, system packages
in ``rosdep/python.yaml``. Modules with no rosdep key at all are pip requirements of the workspace
(:data:`PIP_ONLY`; ``ros2_ws/pip-requirements.txt`` installs them in the container).

    dependency_problems(Path("fivebar_sim"))   # [] when fivebar_sim/package.xml declares its imports
"""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

#: top-level module -> the rosdep key that provides it
ROSDEP_KEYS = {
    # the cell's own packages
    "fivebar_msgs_py": "fivebar_msgs_py",
    "fivebar_sim": "fivebar_sim",
    "fivebar_control": "fivebar_control",
    # ROS packages (jazzy/distribution.yaml)
    "rclpy": "rclpy",
    "launch": "launch",
    "launch_ros": "launch_ros",
    "ament_index_python": "ament_index_python",
    "builtin_interfaces": "builtin_interfaces",
    "rcl_interfaces": "rcl_interfaces",
    "rosgraph_msgs": "rosgraph_msgs",
    "std_msgs": "std_msgs",
    "sensor_msgs": "sensor_msgs",
    "geometry_msgs": "geometry_msgs",
    "diagnostic_msgs": "diagnostic_msgs",
    "trajectory_msgs": "trajectory_msgs",
    "visualization_msgs": "visualization_msgs",
    "pinocchio": "pinocchio",
    # system Python packages (rosdep/python.yaml)
    "numpy": "python3-numpy",
    "numba": "python3-numba",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "contourpy": "python3-matplotlib",  # no key of its own; matplotlib >= 3.6 requires it
    "psutil": "python3-psutil",
    "tqdm": "python3-tqdm",
    "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis",
    # pip packages that do have a rosdep key (pip installer, rosdep/python.yaml)
    "mcap_ros2": "mcap-ros2-support",
    "rosbags": "python3-rosbags-pip",
}

#: top-level module -> pip requirement, for modules no rosdep key provides
PIP_ONLY = {
    "mcap": "mcap",
    "lz4": "lz4",
    "zstandard": "zstandard",
    "dask": "dask",
    "pyarrow": "pyarrow",
    "foxglove": "foxglove-sdk",
}

#: rosdep key -> folder: a package with that folder needs the key, which runs its files without
#: being imported (`ros2 launch` runs launch/*.launch.py)
RUNNERS = {"ros2launch": "launch"}

RUN_TAGS = ("depend", "exec_depend")
TEST_TAGS = ("depend", "exec_depend", "test_depend")


@dataclass(frozen=True)
class Import:
    """One absolute import of a third-party or project module in a package's files."""
    module: str  # top-level name
    path: Path
    line: int
    for_tests: bool  # in the package's test/ folder


def _python_files(package_dir: Path):
    """The package's own .py files: its modules, launch files and tests (not setup.py, which colcon
    runs with its own build tools, nor build output)."""
    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir)
        if rel == Path("setup.py") or any(p in ("build", "install", "log", "__pycache__") or p.endswith(".egg-info")
                                          for p in rel.parts):
            continue
        yield path, rel.parts[0] == "test"


def package_imports(package_dir: Path) -> list[Import]:
    """Every absolute import in the package's files whose top-level module is not in the standard
    library and not the package itself."""
    package_dir = Path(package_dir)
    own = package_name(package_dir)
    found = []
    for path, for_tests in _python_files(package_dir):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top != own and top not in sys.stdlib_module_names:
                    found.append(Import(top, path, node.lineno, for_tests))
    return found


def package_name(package_dir: Path) -> str:
    return ET.parse(Path(package_dir) / "package.xml").getroot().findtext("name")


def declared_keys(package_dir: Path, tags: tuple[str, ...]) -> set[str]:
    """The rosdep keys of package.xml elements with the given tags."""
    root = ET.parse(Path(package_dir) / "package.xml").getroot()
    return {(e.text or "").strip() for tag in tags for e in root.findall(tag)}


def pip_requirements(package_dir: Path) -> set[str]:
    """The pip requirements (no rosdep key) that the package's non-test files need."""
    return {PIP_ONLY[i.module] for i in package_imports(package_dir) if i.module in PIP_ONLY and not i.for_tests}


def dependency_problems(package_dir: Path) -> list[str]:
    """One line per import that package.xml does not declare, per module with no known source, per
    missing runner of a folder (:data:`RUNNERS`), and per declared key that nothing in the package
    imports or runs."""
    package_dir = Path(package_dir)
    run_keys, test_keys = declared_keys(package_dir, RUN_TAGS), declared_keys(package_dir, TEST_TAGS)
    problems, used, seen = [], set(), set()
    for imp in package_imports(package_dir):
        if imp.module in PIP_ONLY or (imp.path, imp.module) in seen:
            continue
        seen.add((imp.path, imp.module))
        where = f"{imp.path}:{imp.line} imports {imp.module}"
        key = ROSDEP_KEYS.get(imp.module)
        if key is None:
            problems.append(f"{where}: no rosdep key known for it (add it to ROSDEP_KEYS, or to PIP_ONLY if "
                            "rosdep has none, in fivebar_msgs_py/dependencies.py)")
            continue
        used.add(key)
        if key not in (test_keys if imp.for_tests else run_keys):
            tag = "test_depend" if imp.for_tests else "exec_depend"
            problems.append(f"{where}: {package_dir / 'package.xml'} lacks <{tag}>{key}</{tag}>")
    runners = {key for key, folder in RUNNERS.items() if (package_dir / folder).is_dir()}
    for key in sorted(runners - run_keys):
        problems.append(f"{package_dir / 'package.xml'} lacks <exec_depend>{key}</exec_depend>, which runs "
                        f"its {RUNNERS[key]}/ files")
    for key in sorted(test_keys - used - runners):
        problems.append(f"{package_dir / 'package.xml'} declares {key}, which nothing in the package imports")
    return problems
