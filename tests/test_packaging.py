"""Packaging of the cell: the three ament_python packages, the colcon workspace (a real
`colcon build --symlink-install` and `colcon test`), the launch file and the Docker files, checked
against what the packages install and what the cell runs."""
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
import types
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from fnmatch import fnmatch
from pathlib import Path, PurePosixPath

import pytest
import yaml

from fivebar_msgs_py import dependencies

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("fivebar_msgs_py", "fivebar_sim", "fivebar_control")
DOCKERFILE = REPO / "docker" / "Dockerfile"
DOCKERIGNORE = REPO / "docker" / "Dockerfile.dockerignore"
COMPOSE = REPO / "docker" / "compose.yaml"
LAUNCH = REPO / "fivebar_control" / "launch" / "cell.launch.py"
CELL_PARAMS = REPO / "docker" / "cell_params.py"
PIP_REQUIREMENTS = REPO / "ros2_ws" / "pip-requirements.txt"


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


def cell_nodes() -> dict[str, tuple[str, str]]:
    """node name -> (package, 'module:function') of every node the cell runs (fivebar_control.cell.NODES,
    what `fivebar cell` starts in-process or as processes)."""
    from fivebar_control.cell import NODES
    return {name: (module.split(".")[0], f"{module}:{func}") for name, (module, _, func) in NODES.items()}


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


def requirement_pins(path: Path = REPO / "requirements.txt") -> dict[str, str]:
    """name (lower case) -> pinned version of a pip requirements file."""
    pins = {}
    for line in path.read_text().splitlines():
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


def test_every_node_of_the_cell_is_a_console_script_running_it():
    """`ros2 run <package> <node name>` runs the same function that `fivebar cell` runs for that node."""
    for name, (package, target) in cell_nodes().items():
        assert console_scripts(package).get(name) == target, f"{package} has no console script {name} = {target}"


def test_pip_only_imports_are_the_containers_pip_requirements():
    """Modules with no rosdep key reach the container through ros2_ws/pip-requirements.txt, pinned as
    in requirements.txt (the venv)."""
    needed = set().union(*(dependencies.pip_requirements(REPO / p) for p in PACKAGES))
    assert needed, "no package imports a pip-only module: drop ros2_ws/pip-requirements.txt"
    container, venv = requirement_pins(PIP_REQUIREMENTS), requirement_pins()
    assert needed <= set(container), f"ros2_ws/pip-requirements.txt lacks {sorted(needed - set(container))}"
    for name, version in container.items():
        assert venv.get(name) == version, f"pip-requirements.txt pins {name}=={version}, requirements.txt {venv.get(name)}"


def test_dependency_check_names_the_missing_key_and_the_file(tmp_path):
    """fivebar_msgs_py.dependencies (what each package's test runs) catches an undeclared import, an
    unknown module, a launch folder without its runner and a stale declaration, and accepts what is
    declared."""
    pkg = tmp_path / "demo_pkg"
    (pkg / "demo_pkg").mkdir(parents=True)
    (pkg / "test").mkdir()
    (pkg / "package.xml").write_text(
        '<package format="3"><name>demo_pkg</name><exec_depend>python3-numpy</exec_depend>'
        "<exec_depend>std_msgs</exec_depend><test_depend>python3-pytest</test_depend></package>")
    (pkg / "demo_pkg" / "core.py").write_text(
        "import os\nimport numpy as np\nfrom . import other\nfrom demo_pkg import core\n"
        "def f():\n    import yaml\n    import mcap\n")
    (pkg / "test" / "test_core.py").write_text("import pytest\nimport not_a_known_module\n")
    (pkg / "launch").mkdir()
    (pkg / "launch" / "demo.launch.py").write_text("import os\n")
    problems = dependencies.dependency_problems(pkg)
    assert len(problems) == 4, problems
    assert any("lacks <exec_depend>ros2launch</exec_depend>" in p for p in problems)
    assert any("core.py:6 imports yaml" in p and "<exec_depend>python3-yaml</exec_depend>" in p for p in problems)
    assert any("test_core.py:2 imports not_a_known_module" in p and "no rosdep key" in p for p in problems)
    assert any("declares std_msgs" in p for p in problems)
    assert dependencies.pip_requirements(pkg) == {"mcap"}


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
               "ros_arguments", "arguments", "output", "emulate_tty", "respawn", "respawn_delay",
               "respawn_max_retries", "additional_env"}

    def __init__(self, **kwargs):
        unknown = set(kwargs) - self.ALLOWED
        assert not unknown, f"Node() got unknown keywords {unknown}"
        super().__init__(**kwargs)


class _OpaqueFunction(_Recorder):
    pass


class _RegisterEventHandler(_Recorder):
    pass


class _OnProcessExit(_Recorder):
    pass


class _EmitEvent(_Recorder):
    pass


class _Shutdown(_Recorder):
    pass


class _LogInfo(_Recorder):
    pass


def _stub_launch_modules(monkeypatch):
    modules = {
        "launch": {"LaunchDescription": _Recorder},
        "launch.actions": {"DeclareLaunchArgument": _DeclareLaunchArgument, "OpaqueFunction": _OpaqueFunction,
                           "RegisterEventHandler": _RegisterEventHandler, "EmitEvent": _EmitEvent,
                           "LogInfo": _LogInfo},
        "launch.event_handlers": {"OnProcessExit": _OnProcessExit},
        "launch.events": {"Shutdown": _Shutdown},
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

    (opaque,) = [e for e in entities if isinstance(e, _OpaqueFunction)]
    actions = opaque.kwargs["function"](context)
    nodes = {n.kwargs["name"]: n for n in actions if isinstance(n, _Node)}
    started = {name: n.kwargs for name, n in nodes.items()}
    # each node of the cell, started through an installed console script that runs that node's code
    assert {name: (kw["package"], console_scripts(kw["package"]).get(kw["executable"]))
            for name, kw in started.items()} == cell_nodes()

    from fivebar_control import cell  # the parameters must be the ones `fivebar cell` uses
    from fivebar_control.scenario import load_scenario
    expected = cell.node_parameters(load_scenario("paper"), mode, bag, processes=True)
    for name, kw in started.items():
        (params,) = kw["parameters"]
        want = dict(expected[name])
        if name != "plant":
            want["use_sim_time"] = mode == "lockstep"
        else:  # the plant ends the run after the scenario: it gets the time to let the recorder finish
            assert params.pop("exit_after_finish_s") > 0.0
        assert params == want, name
    assert started["plant"]["parameters"][0]["mode"] == mode
    # the controllers and the generator come back when they die, as in `fivebar cell --processes`
    assert {name for name, kw in started.items() if kw.get("respawn")} == set(cell.RESTARTABLE)
    # the plant's exit shuts the whole launch down
    handlers = [a.args[0] for a in actions if isinstance(a, _RegisterEventHandler)]
    assert all(isinstance(h, _OnProcessExit) for h in handlers) and len(handlers) == 2
    (on_exit,) = [h for h in handlers if h.kwargs.get("target_action") is nodes["plant"]]
    assert [type(e.kwargs["event"]) for e in on_exit.kwargs["on_exit"] if isinstance(e, _EmitEvent)] == [_Shutdown]
    # a node that dies (any node) has its DDS participant announced gone, from the record every node makes
    # in the one directory the launch gives them all (fivebar_msgs_py.dds.dispose)
    from fivebar_msgs_py.dds.dispose import RECORDS_VARIABLE
    (records,) = {kw["additional_env"][RECORDS_VARIABLE] for kw in started.values()}
    (on_death,) = [h.kwargs["on_exit"] for h in handlers if "target_action" not in h.kwargs]
    dead, ended = Path(records) / "999001", Path(records) / "999002"
    for record in (dead, ended):
        record.write_text(bytes(range(12)).hex())
    said = on_death(types.SimpleNamespace(returncode=-9, pid=999001, process_name="ctc_controller-4"), context)
    assert isinstance(said, _LogInfo) and "announced gone" in said.kwargs["msg"] and not dead.exists()
    assert on_death(types.SimpleNamespace(returncode=0, pid=999002, process_name="vc_controller-5"), context) is None
    assert ended.exists()                            # a clean exit said goodbye itself
    assert started["recorder"]["parameters"][0]["path"] == str(bag)
    assert bag.parent.is_dir()


# ---- Docker ----------------------------------------------------------------------------------------

@dataclass
class DockerStep:
    instruction: str
    argument: str
    workdir: str  # the image's working directory when the step runs


def dockerfile_steps() -> list[DockerStep]:
    workdir, steps = "/", []
    for word, arg in dockerfile_instructions():
        if word == "WORKDIR":
            workdir = arg if arg.startswith("/") else str(PurePosixPath(workdir) / arg)
        steps.append(DockerStep(word, arg, workdir))
    return steps


def in_build_context(path: str) -> bool:
    """Whether Dockerfile.dockerignore lets a repository path into the build context (the last
    matching pattern decides; a pattern also matches everything under a directory it names)."""
    included = True
    for pattern in DOCKERIGNORE.read_text().split():
        negated, pat = pattern.startswith("!"), pattern.lstrip("!")
        parts = PurePosixPath(path).parts
        prefixes = ["/".join(parts[:i]) for i in range(1, len(parts) + 1)]
        anywhere = pat.startswith("**/")  # also at the top of the context
        if pat == "**" or any(fnmatch(p, pat) or (anywhere and fnmatch(p, pat[3:])) for p in prefixes):
            included = negated
    return included


def copies(steps: list[DockerStep]) -> list[tuple[str, str, int]]:
    """(repository source, absolute destination, step index) of every COPY."""
    out = []
    for i, step in enumerate(steps):
        if step.instruction == "COPY":
            *sources, dest = [a for a in shlex.split(step.argument) if not a.startswith("--")]
            dest = dest if dest.startswith("/") else str(PurePosixPath(step.workdir) / dest)
            out.extend((source, dest, i) for source in sources)
    return out


def shell_commands(step: DockerStep) -> list[list[str]]:
    """A RUN step's commands, split at && and parsed like the shell's words."""
    return [shlex.split(part) for part in step.argument.split("&&") if part.strip()]


def test_dockerfile_installs_what_the_packages_declare():
    steps = dockerfile_steps()
    assert steps[0].instruction == "FROM" and steps[0].argument.startswith("ros:jazzy-")
    users = [s.argument for s in steps if s.instruction == "USER"]
    assert users and users[-1] not in ("root", "0"), "the image must run as a non-root user"

    copied = copies(steps)
    for source, _, _ in copied:
        assert (REPO / source).exists(), f"COPY {source}: not in the repository"
        assert in_build_context(source), f"Dockerfile.dockerignore keeps {source} out of the build context"
    build = next(i for i, s in enumerate(steps) if s.instruction == "RUN"
                 and any(cmd[:2] == ["colcon", "build"] for cmd in shell_commands(s)))
    src = PurePosixPath(steps[build].workdir) / "src"
    for package in PACKAGES:  # every package is in the workspace that colcon builds
        assert any(s == package and d == str(src / package) and i < build for s, d, i in copied), package

    # rosdep installs the package.xml keys: every manifest is in src/ before `rosdep install --from-paths src`
    (rosdep,) = [(i, cmd) for i, s in enumerate(steps) if s.instruction == "RUN"
                 for cmd in shell_commands(s) if cmd[:2] == ["rosdep", "install"]]
    at, cmd = rosdep
    paths = PurePosixPath(steps[at].workdir) / cmd[cmd.index("--from-paths") + 1]
    assert paths == src and "--ignore-src" in cmd and "-y" in cmd
    for package in PACKAGES:
        manifest = str(src / package / "package.xml")
        assert any(d in (manifest, str(src / package)) and s in (f"{package}/package.xml", package) and i < at
                   for s, d, i in copied), f"{package}/package.xml is not in the image before rosdep runs"

    # pip installs ros2_ws/pip-requirements.txt, the file copied into the image
    (pip,) = [(i, cmd) for i, s in enumerate(steps) if s.instruction == "RUN"
              for cmd in shell_commands(s) if cmd[:2] == ["pip3", "install"]]
    at, cmd = pip
    requirement_file = cmd[cmd.index("-r") + 1]
    assert [s for s, d, i in copied if d == requirement_file and i < at] == ["ros2_ws/pip-requirements.txt"]
    assert not [a for a in cmd if "==" in a], "pins belong in ros2_ws/pip-requirements.txt"

    # the entrypoint sources ROS, then the workspace colcon built, then runs the command
    (entrypoint,) = [json.loads(s.argument) for s in steps if s.instruction == "ENTRYPOINT"]
    assert entrypoint[:2] == ["/bin/bash", "-c"]
    script = [shlex.split(part) for part in entrypoint[2].split("&&")]
    install = PurePosixPath(steps[build].workdir) / "install" / "setup.bash"
    assert script == [["source", "/opt/ros/jazzy/setup.bash"], ["source", str(install)], ["exec", "$@"]]
    (cmd,) = [json.loads(s.argument) for s in steps if s.instruction == "CMD"]
    assert cmd[:2] == ["ros2", "launch"]
    package, launch_file = cmd[2], cmd[3]  # a launch file the package installs
    assert f"launch/{launch_file}" in dict(setup_kwargs(package)["data_files"])[f"share/{package}/launch"]


def _expand(word: str, env: dict[str, str]) -> str:
    """compose's ${VAR:-default} interpolation."""
    return re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: env.get(m.group(1), m.group(2)), word)


def _ros_arguments(args: list[str]) -> tuple[dict, dict, list]:
    """(remaps, parameters, parameter files) of a `--ros-args ...` tail."""
    remaps, params, files = {}, {}, []
    for flag, value in zip(args[::2], args[1::2]):
        key, _, val = value.partition(":=")
        if flag == "-r":
            remaps[key] = val
        elif flag == "-p":
            params[key] = yaml.safe_load(val)
        elif flag == "--params-file":
            files.append(value)
        else:
            raise AssertionError(f"unexpected ROS argument {flag} {value}")
    return remaps, params, files


def _generated_parameter_files(steps: list[DockerStep]) -> set[str]:
    """The parameter files the image's `for mode in ...; do cell_params.py ... -o FILE` step writes."""
    out = set()
    for step in steps:
        m = re.search(r"for (\w+) in ([\w ]+);\s*do\s+(.*?);\s*done", step.argument)
        if step.instruction == "RUN" and m and "cell_params.py" in m.group(3):
            var, values, body = m.group(1), m.group(2).split(), shlex.split(m.group(3))
            target = body[body.index("-o") + 1]
            out |= {str(PurePosixPath(step.workdir) / target.replace(f"${var}", v)) for v in values}
    return out


@pytest.mark.parametrize("env", [{}, {"FIVEBAR_MODE": "realtime", "FIVEBAR_USE_SIM_TIME": "false"}],
                         ids=["defaults", "realtime"])
def test_compose_runs_every_node_of_the_cell(env):
    doc = compose()
    services = doc["services"]
    nodes = cell_nodes()
    assert set(services) == set(nodes)
    generated = _generated_parameter_files(dockerfile_steps())
    for name, service in services.items():
        build = service["build"]
        assert (COMPOSE.parent / build["context"]).resolve() == REPO
        assert (REPO / build["dockerfile"]).resolve() == DOCKERFILE
        # DDS stays on the host: host loopback with LOCALHOST discovery, shared memory between containers
        assert service["network_mode"] == "host" and service["ipc"] == "host"
        assert service["environment"]["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"

        command = [_expand(word, env) for word in service["command"]]
        assert command[:2] == ["ros2", "run"]
        package, executable = command[2], command[3]
        assert (package, console_scripts(package).get(executable)) == nodes[name], f"{name}: runs other code"
        remaps, params, files = _ros_arguments(command[command.index("--ros-args") + 1:])
        assert remaps == {"__node": name}, "the parameter file is keyed by node name"
        assert files and all(f in generated for f in files), f"{name}: {files} is not written by the image"
        # the plant owns /clock; in lock-step every other node follows it
        want_sim_time = env.get("FIVEBAR_USE_SIM_TIME", "true") == "true"
        assert params.get("use_sim_time") == (None if name == "plant" else want_sim_time)
        assert files[0].endswith(f"-{env.get('FIVEBAR_MODE', 'lockstep')}.yaml")

    # the recorder writes into the named volume; no other service mounts anything
    recorder = services["recorder"]
    _, params, _ = _ros_arguments(recorder["command"][recorder["command"].index("--ros-args") + 1:])
    mounts = dict(v.split(":")[::-1] for v in recorder["volumes"])
    bag_dir = str(PurePosixPath(params["path"]).parent)
    assert bag_dir in mounts and mounts[bag_dir] in doc["volumes"], "the bag is not written to a volume"
    assert all("volumes" not in s for n, s in services.items() if n != "recorder")


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_cell_params_file_is_accepted_by_rcl(tmp_path, mode):
    """docker/cell_params.py writes a params file for every node that rcl parses (no YAML aliases)."""
    out = tmp_path / f"paper-{mode}.yaml"
    subprocess.run([sys.executable, str(CELL_PARAMS), "--scenario", "paper", "--mode", mode,
                    "--bag", "/bags/cell.mcap", "-o", str(out)], check=True, timeout=60, cwd=tmp_path)
    params = yaml.safe_load(out.read_text())
    assert set(params) == set(cell_nodes())
    assert params["plant"]["ros__parameters"]["mode"] == mode
    assert params["recorder"]["ros__parameters"]["path"] == "/bags/cell.mcap"
    check = ("import sys, rclpy; rclpy.init(args=['--ros-args', '--params-file', sys.argv[1]]); "
             "rclpy.shutdown()")
    proc = subprocess.run([sys.executable, "-c", check, str(out)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]


# ---- a real colcon workspace -----------------------------------------------------------------------

def _colcon() -> Path | None:
    local = Path(sys.executable).parent / "colcon"
    found = local if local.is_file() else shutil.which("colcon")
    return Path(found) if found else None


@dataclass
class Workspace:
    colcon: Path
    base: Path
    env: dict

    build = property(lambda self: self.base / "build")
    install = property(lambda self: self.base / "install")

    def colcon_run(self, verb: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
        cmd = [str(self.colcon), "--log-base", str(self.base / "log"), verb,
               "--base-paths", str(REPO / "ros2_ws" / "src"),
               "--build-base", str(self.build), "--install-base", str(self.install), *args,
               "--event-handlers", "console_cohesion+", "desktop_notification-", "status-"]
        return subprocess.run(cmd, cwd=self.base, env=self.env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Workspace:
    """`colcon build --symlink-install` of ros2_ws/src into a temporary directory, once per module."""
    colcon = _colcon()
    if colcon is None:
        pytest.skip("colcon is not installed (it is in requirements.txt)")
    base = tmp_path_factory.mktemp("colcon")
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
               COLCON_HOME=str(base / "colcon_home"))
    for var in ("COLCON_PREFIX_PATH", "PYTHONPATH"):
        env.pop(var, None)
    ws = Workspace(colcon, base, env)
    proc = ws.colcon_run("build", "--symlink-install", timeout=180)
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    return ws


def test_colcon_symlink_install(workspace):
    build, install, colcon = workspace.build, workspace.install, workspace.colcon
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
    for name, (package, _) in cell_nodes().items():  # what the launch file and compose run
        assert os.access(install / package / "lib" / package / name, os.X_OK), f"{name} is not installed"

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
                          cwd=workspace.base, env=workspace.env, capture_output=True, text=True, timeout=60)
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


def _junit_cases(path: Path) -> list[ET.Element]:
    root = ET.parse(path).getroot()
    suites = [root] if root.tag == "testsuite" else root.findall("testsuite")
    return [case for suite in suites for case in suite.findall("testcase")]


def test_colcon_test_runs_each_packages_own_tests(workspace):
    """`colcon test` runs every package's test/ folder with pytest, and they pass."""
    results = workspace.base / "test_results"
    proc = workspace.colcon_run("test", "--test-result-base", str(results))
    assert proc.returncode == 0, f"colcon test failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    for package in PACKAGES:
        own = {path.stem for path in (REPO / package / "test").glob("test_*.py")}
        assert own, f"{package} has no test/test_*.py"
        cases = _junit_cases(results / package / "pytest.xml")
        ran = {case.get("classname").split(".")[-1] for case in cases}
        assert ran == own, f"{package}: colcon test ran {sorted(ran)}, the package has {sorted(own)}"
        failed = [f"{case.get('classname')}::{case.get('name')}: {bad.get('message', '')[:500]}"
                  for case in cases for bad in case if bad.tag in ("failure", "error")]
        assert not failed, f"{package}:\n" + "\n".join(failed)
    summary = subprocess.run([str(workspace.colcon), "test-result", "--test-result-base", str(results)],
                             env=workspace.env, capture_output=True, text=True, timeout=60)
    assert summary.returncode == 0, summary.stdout[-4000:]
    counts = re.search(r"Summary: (\d+) tests, (\d+) errors, (\d+) failures, (\d+) skipped", summary.stdout)
    assert counts and int(counts.group(1)) > 0 and counts.group(2, 3) == ("0", "0"), summary.stdout[-2000:]


def test_make_test_runs_every_package_test_folder():
    """`make test` runs the cross-package tests and each package's own test/ folder."""
    proc = subprocess.run(["make", "-n", "-o", ".venv/.installed", "test"], cwd=REPO, capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    (pytest_line,) = [shlex.split(line) for line in proc.stdout.splitlines() if "pytest" in line]
    paths = {a for a in pytest_line[pytest_line.index("pytest") + 1:] if not a.startswith("-")}
    want = {"tests"} | {f"{p}/test" for p in PACKAGES if (REPO / p / "test").is_dir()}
    assert paths == want
