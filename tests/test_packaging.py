"""Packaging of the cell: the three ament_python packages, the colcon workspace (a real
`colcon build --symlink-install`), the launch file and the Docker files, checked against each other."""
from __future__ import annotations

import ast
import configparser
import functools
import json
import os
import re
import runpy
import shlex
import shutil
import subprocess
import sys
import time
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("fivebar_msgs_py", "fivebar_sim", "fivebar_control")
#: node executable (= compose service = node name) -> package
NODE_EXECUTABLES = {
    "plant": "fivebar_sim",
    "trajectory_generator": "fivebar_control",
    "supervisor": "fivebar_control",
    "ctc_controller": "fivebar_control",
    "vc_controller": "fivebar_control",
    "recorder": "fivebar_control",
}
DOCKERFILE = REPO / "docker" / "Dockerfile"
COMPOSE = REPO / "docker" / "compose.yaml"
LAUNCH = REPO / "fivebar_control" / "launch" / "cell.launch.py"
CELL_PARAMS = REPO / "docker" / "cell_params.py"


# ---- helpers --------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def setup_kwargs(package: str) -> dict:
    """The keyword arguments that package/setup.py passes to setuptools.setup() (nothing is built)."""
    import setuptools
    captured: dict = {}
    real = setuptools.setup
    setuptools.setup = lambda **kwargs: captured.update(kwargs)
    try:
        runpy.run_path(str(REPO / package / "setup.py"))
    finally:
        setuptools.setup = real
    assert captured, f"{package}/setup.py did not call setup()"
    return captured


def console_scripts(package: str) -> dict[str, str]:
    """name -> 'module:function' of a package's console scripts."""
    scripts = {}
    for line in setup_kwargs(package).get("entry_points", {}).get("console_scripts", []):
        name, _, target = (part.strip() for part in line.partition("="))
        scripts[name] = target
    return scripts


def module_file(module: str) -> Path:
    """Where a dotted module of this repository lives (each distribution folder holds its package)."""
    parts = module.split(".")
    base = REPO / parts[0] / Path(*parts)
    return base.with_suffix(".py") if base.with_suffix(".py").is_file() else base / "__init__.py"


def top_level_names(path: Path) -> set[str]:
    names = set()
    for node in ast.parse(path.read_text(), str(path)).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with continuation lines joined and comments dropped."""
    text = re.sub(r"\\\n", " ", "\n".join(line for line in DOCKERFILE.read_text().splitlines()
                                          if not line.lstrip().startswith("#")))
    out = []
    for line in text.splitlines():
        if line.strip():
            word, _, rest = line.strip().partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def requirement_pins() -> dict[str, str]:
    pins = {}
    for line in (REPO / "requirements.txt").read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.\-]+)(\[[^\]]*\])?==([^\s;#]+)", line.strip())
        if m:
            pins[m.group(1).lower()] = m.group(3)
    return pins


# ---- the ament_python packages --------------------------------------------------------------------

@pytest.mark.parametrize("package", PACKAGES)
def test_package_is_ament_python(package):
    root = ET.parse(REPO / package / "package.xml").getroot()  # raises on malformed XML
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == package
    assert root.findtext("export/build_type") == "ament_python"
    for tag in ("version", "description", "maintainer", "license"):
        assert (root.findtext(tag) or "").strip(), f"package.xml lacks <{tag}>"
    assert (REPO / package / "resource" / package).is_file(), "ament resource marker missing"

    cfg = configparser.ConfigParser()
    cfg.read(REPO / package / "setup.cfg")
    assert cfg.get("develop", "script_dir") == f"$base/lib/{package}"
    assert cfg.get("install", "install_scripts") == f"$base/lib/{package}"

    kwargs = setup_kwargs(package)
    assert kwargs["name"] == package
    assert kwargs.get("version") == root.findtext("version")
    data_files = dict(kwargs.get("data_files", []))
    assert f"resource/{package}" in data_files.get("share/ament_index/resource_index/packages", [])
    assert "package.xml" in data_files.get(f"share/{package}", [])


@pytest.mark.parametrize("package", PACKAGES)
def test_setup_py_names_existing_files(package):
    kwargs = setup_kwargs(package)
    for _, sources in kwargs.get("data_files", []):
        for source in sources:
            assert (REPO / package / source).is_file(), f"{package}/setup.py data_files: {source} missing"
    for pkg in kwargs.get("packages", []):
        assert (REPO / package / Path(*pkg.split(".")) / "__init__.py").is_file(), f"package {pkg} missing"
    for pkg, patterns in kwargs.get("package_data", {}).items():
        for pattern in patterns:
            assert list((REPO / package / Path(*pkg.split("."))).glob(pattern)), f"{pkg}: nothing matches {pattern}"


@pytest.mark.parametrize("package", PACKAGES)
def test_console_scripts_resolve_to_repo_files(package):
    for name, target in console_scripts(package).items():
        module, _, function = target.partition(":")
        assert module.split(".")[0] == package, f"{name}: {module} is not in {package}"
        path = module_file(module)
        assert path.is_file(), f"console script {name!r}: module {module} has no file ({path})"
        assert function in top_level_names(path), f"console script {name!r}: {path} defines no {function}()"


def test_every_node_is_a_console_script():
    for executable, package in NODE_EXECUTABLES.items():
        assert executable in console_scripts(package), f"{package} has no console script {executable!r}"


def test_workspace_links_the_packages():
    src = REPO / "ros2_ws" / "src"
    assert sorted(p.name for p in src.iterdir()) == sorted(PACKAGES)
    for package in PACKAGES:
        link = src / package
        assert link.is_symlink() and os.readlink(link) == f"../../{package}", "want a relative symlink"
        assert link.resolve() == (REPO / package).resolve()
    ignored = (REPO / ".gitignore").read_text().split()
    for sub in ("build", "install", "log"):
        assert f"ros2_ws/{sub}/" in ignored


def test_requirements_pin_colcon():
    pins = requirement_pins()
    for name in ("colcon-common-extensions", "colcon-core", "colcon-ros", "ros-jazzy-ament-package"):
        assert name in pins, f"requirements.txt does not pin {name}"
    # newer setuptools silently turn --symlink-install into a copying install
    assert re.search(r"^setuptools\s*<\s*80\s*$", (REPO / "requirements.txt").read_text(), re.M)


# ---- the launch file ------------------------------------------------------------------------------

class _Recorder:
    """Stand-in for a launch class: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorder):
    def perform(self, context):
        return context.launch_configurations[self.args[0]]


class _PythonExpression(_Recorder):
    def perform(self, context):
        text = "".join(p.perform(context) if hasattr(p, "perform") else p for p in self.args[0])
        return str(eval(text))  # what launch's PythonExpression does


class _DeclareLaunchArgument(_Recorder):
    def __init__(self, name, *, default_value=None, description=None, choices=None, **kwargs):
        super().__init__(name, default_value=default_value, description=description, choices=choices, **kwargs)


class _Node(_Recorder):
    # launch_ros Node's own keywords plus the ExecuteProcess ones the cell uses
    ALLOWED = {"executable", "package", "name", "namespace", "exec_name", "parameters", "remappings",
               "ros_arguments", "arguments", "output", "emulate_tty", "respawn", "respawn_delay", "additional_env"}

    def __init__(self, **kwargs):
        unknown = set(kwargs) - self.ALLOWED
        assert not unknown, f"Node() got unknown keywords {unknown}"
        super().__init__(**kwargs)


def _stub_launch_modules(monkeypatch):
    modules = {
        "launch": {"LaunchDescription": _Recorder},
        "launch.actions": {"DeclareLaunchArgument": _DeclareLaunchArgument, "OpaqueFunction": _Recorder},
        "launch.substitutions": {"LaunchConfiguration": _LaunchConfiguration,
                                 "PythonExpression": _PythonExpression},
        "launch_ros": {},
        "launch_ros.actions": {"Node": _Node},
        "launch_ros.parameter_descriptions": {"ParameterValue": _Recorder},
    }
    for name, attrs in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, module)


def test_launch_file_compiles():
    compile(LAUNCH.read_text(), str(LAUNCH), "exec")


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_launch_file_starts_every_node(monkeypatch, tmp_path, mode):
    """Run generate_launch_description() against stand-ins of launch/launch_ros (not in the wheels)."""
    _stub_launch_modules(monkeypatch)
    description = runpy.run_path(str(LAUNCH))["generate_launch_description"]()
    entities = description.args[0]
    arguments = {e.args[0]: e for e in entities if isinstance(e, _DeclareLaunchArgument)}
    assert {"scenario", "mode", "bag", "use_sim_time"} <= set(arguments)
    assert arguments["mode"].kwargs["choices"] == ["lockstep", "realtime"]

    bag = tmp_path / "out" / "cell.mcap"
    context = types.SimpleNamespace(launch_configurations={
        "scenario": "paper", "mode": mode, "bag": str(bag), "namespace": ""})
    context.launch_configurations["use_sim_time"] = arguments["use_sim_time"].kwargs["default_value"].perform(context)
    assert context.launch_configurations["use_sim_time"] == str(mode == "lockstep")

    (opaque,) = [e for e in entities if type(e) is _Recorder]
    nodes = opaque.kwargs["function"](context)
    started = {n.kwargs["name"]: n.kwargs for n in nodes}
    assert {name: kw["package"] for name, kw in started.items()} == NODE_EXECUTABLES
    assert all(kw["executable"] == name for name, kw in started.items())

    from fivebar_control import cell  # the parameters must be the ones `fivebar cell` uses
    from fivebar_control.scenario import load_scenario
    assert set(started) == set(cell.NODES)
    expected = cell.node_parameters(load_scenario("paper"), "paper", mode, bag, processes=True)
    for name, kw in started.items():
        (params,) = kw["parameters"]
        want = dict(expected[name])
        if name != "plant":
            want["use_sim_time"] = mode == "lockstep"
        assert params == want, name
    assert started["plant"]["parameters"][0]["mode"] == mode
    assert started["recorder"]["parameters"][0]["path"] == str(bag)
    assert bag.parent.is_dir()


# ---- Docker ----------------------------------------------------------------------------------------

def test_dockerfile():
    instructions = dockerfile_instructions()
    assert instructions[0] == ("FROM", "ros:jazzy-ros-base")
    users = [arg for word, arg in instructions if word == "USER"]
    assert users and users[-1] not in ("root", "0"), "the image must run as a non-root user"

    # every COPY source exists in the build context (the repository root, see compose.yaml)
    ignore = (REPO / "docker" / "Dockerfile.dockerignore").read_text().split()
    workdir, copied = "/", {}
    for word, arg in instructions:
        if word == "WORKDIR":
            workdir = arg if arg.startswith("/") else f"{workdir.rstrip('/')}/{arg}"
        elif word == "COPY":
            *sources, dest = [a for a in shlex.split(arg) if not a.startswith("--")]
            for source in sources:
                assert (REPO / source).exists(), f"COPY {source}: not in the repository"
                assert f"!{source}" in ignore, f"Dockerfile.dockerignore excludes {source}"
                copied[source] = dest if dest.startswith("/") else f"{workdir.rstrip('/')}/{dest}"
    for package in PACKAGES:
        assert copied.get(package) == f"/opt/fivebar_ws/src/{package}", f"{package} not copied into the workspace"
    runs = " ".join(arg for word, arg in instructions if word == "RUN")
    assert "colcon build" in runs
    assert "ros-jazzy-pinocchio" in runs

    # pip pins agree with requirements.txt
    pins = requirement_pins()
    for name, version in re.findall(r"\b([A-Za-z0-9_.\-]+)==([0-9][^\s;]*)", runs):
        if name.lower() != "numpy":
            assert pins.get(name.lower()) == version, f"Dockerfile pins {name}=={version}, requirements.txt {pins.get(name.lower())}"

    # the entrypoint sources ROS and the workspace, then runs the command
    (entrypoint,) = [json.loads(arg) for word, arg in instructions if word == "ENTRYPOINT"]
    script = " ".join(entrypoint)
    assert "source /opt/ros/jazzy/setup.bash" in script
    assert "source /opt/fivebar_ws/install/setup.bash" in script and 'exec "$@"' in script
    (cmd,) = [json.loads(arg) for word, arg in instructions if word == "CMD"]
    assert cmd[:3] == ["ros2", "launch", "fivebar_control"]
    assert f"launch/{cmd[3]}" in dict(setup_kwargs("fivebar_control")["data_files"])["share/fivebar_control/launch"]


def test_compose():
    doc = compose()
    services = doc["services"]
    assert set(services) == set(NODE_EXECUTABLES)
    generated = re.findall(r"params/paper-\$mode\.yaml", DOCKERFILE.read_text())
    assert generated and "for mode in lockstep realtime" in DOCKERFILE.read_text()
    for name, service in services.items():
        build = service["build"]
        assert (COMPOSE.parent / build["context"]).resolve() == REPO
        assert (REPO / build["dockerfile"]).resolve() == DOCKERFILE
        assert service["ipc"] == "host" and service["network_mode"] == "host"
        env = service["environment"]
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and "ROS_DOMAIN_ID" in env
        command = service["command"]
        package = NODE_EXECUTABLES[name]
        assert command[:4] == ["ros2", "run", package, name]
        assert name in console_scripts(package)
        ros_args = command[command.index("--ros-args") + 1:]
        assert ["-r", f"__node:={name}"] == ros_args[:2], "the params file is keyed by node name"
        params_file = ros_args[ros_args.index("--params-file") + 1]
        assert params_file.startswith("/opt/fivebar_ws/params/") and params_file.endswith(".yaml")
        assert ("-p" in ros_args and "use_sim_time:=${FIVEBAR_USE_SIM_TIME:-true}" in ros_args) == (name != "plant")
    recorder = services["recorder"]
    assert "bags:/bags" in recorder["volumes"]
    path = [a for a in recorder["command"] if a.startswith("path:=")]
    assert path and path[0].startswith("path:=/bags/") and path[0].endswith(".mcap")
    assert "bags" in doc["volumes"]
    assert all("volumes" not in s for n, s in services.items() if n != "recorder")


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_cell_params_file_is_accepted_by_rcl(tmp_path, mode):
    """docker/cell_params.py writes a params file for every node that rcl parses (no YAML aliases)."""
    out = tmp_path / f"paper-{mode}.yaml"
    subprocess.run([sys.executable, str(CELL_PARAMS), "--scenario", "paper", "--mode", mode,
                    "--bag", "/bags/cell.mcap", "-o", str(out)], check=True, timeout=60, cwd=tmp_path)
    params = yaml.safe_load(out.read_text())
    assert set(params) == set(NODE_EXECUTABLES)
    assert params["plant"]["ros__parameters"]["mode"] == mode
    assert params["recorder"]["ros__parameters"]["path"] == "/bags/cell.mcap"
    check = ("import sys, rclpy; rclpy.init(args=['--ros-args', '--params-file', sys.argv[1]]); "
             "rclpy.shutdown()")
    proc = subprocess.run([sys.executable, "-c", check, str(out)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]


# ---- a real colcon build ---------------------------------------------------------------------------

def _colcon() -> Path | None:
    local = Path(sys.executable).parent / "colcon"
    found = local if local.is_file() else shutil.which("colcon")
    return Path(found) if found else None


def test_colcon_symlink_install(tmp_path):
    colcon = _colcon()
    if colcon is None:
        pytest.skip("colcon is not installed (it is in requirements.txt)")
    build, install, log = tmp_path / "build", tmp_path / "install", tmp_path / "log"
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
               COLCON_HOME=str(tmp_path / "colcon_home"))
    for var in ("COLCON_PREFIX_PATH", "PYTHONPATH"):
        env.pop(var, None)
    cmd = [str(colcon), "--log-base", str(log), "build", "--symlink-install",
           "--base-paths", str(REPO / "ros2_ws" / "src"),
           "--build-base", str(build), "--install-base", str(install),
           "--event-handlers", "console_cohesion+", "desktop_notification-", "status-"]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    assert elapsed < 60, f"colcon build took {elapsed:.1f} s"

    interpreter = colcon.read_text().splitlines()[0]  # the python colcon runs under: the venv's here
    modules = {}
    for package in PACKAGES:
        prefix = install / package
        # every console script is an executable in lib/<pkg>, with colcon's python in the shebang
        for name, target in console_scripts(package).items():
            script = prefix / "lib" / package / name
            assert script.is_file() and os.access(script, os.X_OK), f"{script} missing"
            assert script.read_text().splitlines()[0] == interpreter, f"{script}: shebang"
            modules[target.partition(":")[0]] = None
        assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).exists()
        assert (prefix / "share" / package / "package.xml").resolve() == (REPO / package / "package.xml").resolve()
        # symlink install: the egg-link points at the build folder, whose package is a link into the repo
        (egg_link,) = (prefix / "lib").glob("python3*/site-packages/*.egg-link")
        assert Path(egg_link.read_text().splitlines()[0]) == build / package
        linked = build / package / package
        assert linked.is_symlink() and linked.resolve() == (REPO / package / package).resolve()
    launch = install / "fivebar_control" / "share" / "fivebar_control" / "launch" / "cell.launch.py"
    assert launch.resolve() == LAUNCH.resolve()

    # after sourcing setup.bash, the packages and every entry-point module come from the workspace
    probe = ("import importlib, importlib.util, json, os, sys\n"
             "mods = json.loads(sys.argv[1])\n"
             "out = {'packages': {p: importlib.import_module(p).__file__ for p in mods['packages']},\n"
             "       'modules': {m: getattr(importlib.util.find_spec(m), 'origin', None) for m in mods['modules']},\n"
             "       'ament_prefix_path': os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)}\n"
             "print(json.dumps(out))\n")
    shell = 'source "$1/setup.bash" && exec "$2" -c "$3" "$4"'
    arg = json.dumps({"packages": PACKAGES, "modules": sorted(modules)})
    proc = subprocess.run(["bash", "-c", shell, "bash", str(install), sys.executable, probe, arg],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-4000:]
    found = json.loads(proc.stdout.strip().splitlines()[-1])
    for package, file in found["packages"].items():
        assert Path(file).is_relative_to(build / package), f"{package} imported from {file}, not the workspace"
        assert Path(file).resolve() == (REPO / package / package / "__init__.py").resolve()
    for module, origin in found["modules"].items():
        assert origin is not None, f"entry-point module {module} does not resolve in the workspace"
        assert Path(origin).is_relative_to(build), f"{module} resolves to {origin}, not the workspace"
        assert Path(origin).resolve() == module_file(module).resolve()
    for package in PACKAGES:  # every package registered as a ROS (ament) package
        assert str(install / package) in found["ament_prefix_path"], f"{package} not in AMENT_PREFIX_PATH"
