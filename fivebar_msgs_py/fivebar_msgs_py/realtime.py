"""Real-time scheduling of a node's process, set before rclpy and DDS create their threads (they inherit it).

ros2_control's convention: a node takes ``realtime_priority`` (1..99 = SCHED_FIFO at that priority,
0 = the normal time-sharing scheduler), optionally locks its memory (mlockall) and pins itself to a
CPU set. When the OS refuses (no CAP_SYS_NICE, RLIMIT_RTPRIO too low, no memlock limit) the node
runs on with one clear warning, and :func:`granted_scheduling` reports what the process really has.
Pure Python (no ROS import): the request is read from the node's command line before ``rclpy.init``.

Priorities stay modest (at most :data:`MAX_PRIORITY`), below the kernel's threads, and the kernel's
RT throttling (``sched_rt_runtime_us``) keeps 5 % of every core for normal tasks; no loop of the cell
busy-spins (executors wait with a timeout), so a SCHED_FIFO node cannot starve the machine.
"""
from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import os
import sys
from pathlib import Path

import yaml

#: Highest priority a node may request: modest, below the kernel's own real-time threads (50, 99).
MAX_PRIORITY = 49
#: SCHED_FIFO priority of a real-time cell's control path unless told otherwise (`fivebar cell --rt-priority`).
DEFAULT_RT_PRIORITY = 40
PARAMETER_NAMES = ("realtime_priority", "realtime_lock_memory", "realtime_cpus")
_MCL_CURRENT, _MCL_FUTURE = 1, 2


#: Set by the cell for the node processes it starts: its pid. A node whose parent is no longer that
#: process (the cell died before the node's signal handlers were installed) stops at once: a node
#: left running at SCHED_FIFO without its cell only takes CPU from the machine.
CELL_PID_VARIABLE = "FIVEBAR_CELL_PID"


def cell_gone() -> bool:
    """True in a node process started by a cell that is no longer its parent (the cell died)."""
    pid = os.environ.get(CELL_PID_VARIABLE, "")
    return pid.isdigit() and os.getppid() != int(pid)


class SchedulingError(ValueError):
    """A scheduling request that is not valid (the message names the parameter and the rule)."""


@dataclasses.dataclass(frozen=True)
class SchedulingRequest:
    """What a node asks for: SCHED_FIFO ``priority`` (0: normal), mlockall, CPU set ('' = all)."""

    priority: int = 0
    lock_memory: bool = False
    cpus: tuple[int, ...] = ()

    def __post_init__(self):
        if isinstance(self.priority, bool) or not isinstance(self.priority, int) or \
                not 0 <= self.priority <= MAX_PRIORITY:
            raise SchedulingError(f"realtime_priority: must be an integer in 0..{MAX_PRIORITY} "
                                  f"(0 = normal scheduling), got {self.priority!r}")
        if any(c < 0 for c in self.cpus):
            raise SchedulingError(f"realtime_cpus: CPU numbers must be >= 0, got {list(self.cpus)}")


@dataclasses.dataclass(frozen=True)
class SchedulingGrant:
    """What the process really has after :func:`apply_scheduling`, and why not more."""

    requested: SchedulingRequest
    policy: str                 # "SCHED_FIFO", "SCHED_OTHER", ...
    priority: int
    memory_locked: bool
    cpus: tuple[int, ...]
    refusals: tuple[str, ...]

    def as_dict(self) -> dict:
        return {"requested_priority": self.requested.priority, "policy": self.policy, "priority": self.priority,
                "memory_locked": self.memory_locked, "cpus": ",".join(map(str, self.cpus)),
                "refused": "; ".join(self.refusals)}


def parse_cpus(text: str) -> tuple[int, ...]:
    """'0,1' or '0-1' or '' (all) -> CPU numbers."""
    cpus: list[int] = []
    try:
        for part in filter(None, (p.strip() for p in str(text).split(","))):
            lo, _, hi = part.partition("-")
            cpus.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise SchedulingError(f"realtime_cpus: expected CPU numbers like '0,1' or '0-1', got {text!r}") from None
    return tuple(sorted(set(cpus)))


def _policy_name(policy: int) -> str:
    for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE"):
        if getattr(os, name, None) == policy:
            return name
    return str(policy)


def _memory_locked(pid: int | str = "self") -> bool:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmLck:"):
                return int(line.split()[1]) > 0
    except (OSError, ValueError, IndexError):
        pass
    return False


def granted_scheduling(pid: int = 0, requested: SchedulingRequest = SchedulingRequest(),
                       refusals: tuple[str, ...] = ()) -> SchedulingGrant:
    """The scheduling process ``pid`` (0: this one) really has, read from the OS."""
    policy = os.sched_getscheduler(pid)
    return SchedulingGrant(requested, _policy_name(policy), os.sched_getparam(pid).sched_priority,
                           _memory_locked(pid or "self"), tuple(sorted(os.sched_getaffinity(pid))), refusals)


def apply_scheduling(request: SchedulingRequest, who: str = "node", warn=None) -> SchedulingGrant:
    """Set this process's scheduling as requested; what the OS refuses is skipped with one warning
    (``warn(text)``, default: stderr) and the node runs on. Returns what was really granted."""
    refusals: list[str] = []
    if request.cpus:
        try:
            os.sched_setaffinity(0, request.cpus)
        except OSError as exc:
            refusals.append(f"CPU set {list(request.cpus)}: {exc.strerror or exc}")
    if request.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(request.priority))
        except OSError as exc:
            refusals.append(f"SCHED_FIFO priority {request.priority}: {exc.strerror or exc} "
                            "(needs CAP_SYS_NICE or `ulimit -r` >= the priority)")
    elif os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
        # normal priority asked for, a real-time policy inherited (a child of a SCHED_FIFO cell or of
        # `chrt`): a watcher must not compete with the control path
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if request.lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            refusals.append(f"mlockall: {os.strerror(ctypes.get_errno())} (needs CAP_IPC_LOCK or `ulimit -l`)")
    if refusals:
        text = f"{who}: real-time scheduling refused, running on without it: " + "; ".join(refusals)
        (warn or (lambda t: print(f"[WARN] {t}", file=sys.stderr, flush=True)))(text)
    return granted_scheduling(0, request, tuple(refusals))


@contextlib.contextmanager
def scheduled(request: SchedulingRequest, who: str = "cell"):
    """:func:`apply_scheduling` for a with-block (this thread and the threads started in it), then the
    previous policy, priority and CPU set again, and the memory unlocked: for a caller that goes on
    after the real-time part (the one-process cell, a test)."""
    policy, param, cpus = os.sched_getscheduler(0), os.sched_getparam(0), os.sched_getaffinity(0)
    try:
        yield apply_scheduling(request, who)
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)
            os.sched_setaffinity(0, cpus)
        if request.lock_memory:
            ctypes.CDLL(None).munlockall()


def request_from_ros_args(args: list[str] | None, node_name: str | None = None) -> SchedulingRequest:
    """The scheduling request from a node's command line (``--ros-args``): ``-p NAME:=VALUE`` and the
    ``--params-file`` sections ``/**`` and ``node_name`` (``-r __node:=NAME`` overrides that name)."""
    args = list(sys.argv if args is None else args)
    ros = args[args.index("--ros-args") + 1:] if "--ros-args" in args else []
    files, inline = [], {}
    for flag, value in zip(ros, ros[1:]):
        if flag in ("-r", "--remap") and value.startswith("__node:="):
            node_name = value.split(":=", 1)[1]
        elif flag == "--params-file":
            files.append(value)
        elif flag in ("-p", "--param") and ":=" in value:
            key, text = value.split(":=", 1)
            inline[key.rsplit(":", 1)[-1]] = yaml.safe_load(text)
    values: dict = {}
    for path in files:
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue  # rcl reports an unreadable parameter file itself
        for section in ("/**", node_name, f"/{node_name}"):
            params = (data.get(section) or {}).get("ros__parameters", {}) if section else {}
            values.update({k: v for k, v in params.items() if k in PARAMETER_NAMES})
    values.update({k: v for k, v in inline.items() if k in PARAMETER_NAMES})
    return SchedulingRequest(values.get("realtime_priority", 0), bool(values.get("realtime_lock_memory", False)),
                             parse_cpus(values.get("realtime_cpus", "")))
