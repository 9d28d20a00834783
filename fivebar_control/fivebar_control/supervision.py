"""Supervision of a cell run as one process per node, like launch's ``respawn`` (ROS-free).

A node process that dies is restarted after a back-off (``backoff_s`` doubling per restart, at most
``max_restarts`` per node) when it is one of the ``restartable`` nodes, with a Fast DDS participant ID
that no participant of the run had (fivebar_msgs_py.dds.participant: with the dead node's ID, which
Fast DDS hands out again, a node restarted after a SIGKILL was often matched but received nothing);
meanwhile the plant goes on and its watchdog brings the torque to zero. A dead node's DDS participant
is announced gone to its peers at once (its SPDP dispose, sent on its behalf: fivebar_msgs_py.dds.dispose;
otherwise they keep it for the 20 s lease, every write to it re-creating its shared-memory port). With
``warm_spares`` each restartable node has a spare process that has done its imports (~0.65 s of CPU for
a controller) and waits (:func:`wait_if_spare`): a restart activates it, and its imports (which a
real-time cell across processes, both cores at SCHED_FIFO, leaves a process at normal priority little
of) are off the restart's path (docs/realtime.md: the recovery there still took 6-24 s, with or
without). A node that may not be restarted (the plant: a new one would restart the physics; the
recorder: a new one would refuse the existing bag) or that has used up its restarts ends
the run with :class:`NodeFailure`.

Signals: every child starts with SIGINT and SIGTERM ignored, so a signal that arrives while it is still
importing cannot end it with a traceback; ``run_nodes`` then installs its own handlers (a stop flag).
:meth:`ProcessSupervisor.stop` therefore repeats SIGINT until the process exits (or kills it at the
deadline). The cell stops the plant first (no new samples), then the recorder while every other writer
is still there to deliver what it sent (reliable QoS resends from the writer), then the rest.

A child never outlives its cell: it asks the kernel for a signal when the cell dies (PR_SET_PDEATHSIG):
SIGTERM for a node that has a file to finalise (the recorder: its handler ends it cleanly), SIGKILL for
the others, which hold nothing and may be blocked inside Fast DDS where no Python handler can run
(measured: a plant blocked in a write held the GIL for minutes and ignored SIGTERM). ``run_nodes`` also
stops at once if the cell (``CELL_PID_VARIABLE``) was gone before its handlers were in place. Without
this, a cell killed with SIGKILL left its nodes running at SCHED_FIFO, and Fast DDS's writer threads in
them spun at 90 % of a CPU each on the dead peers (measured: two orphans starved this 2-core machine,
load average 65).
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

from fivebar_msgs_py.dds import PROFILE_VARIABLES
from fivebar_msgs_py.dds.dispose import RECORDS_VARIABLE, announce_gone, records_directory
from fivebar_msgs_py.dds.participant import fresh_participant_id, profile_with_participant_id
from fivebar_msgs_py.dds.shm import remove_zombie_segments
from fivebar_msgs_py.realtime import CELL_PID_VARIABLE

#: Prefix of a child's ``python -c`` code: signals ignored until run_nodes takes them over, and the
#: signal {death} from the kernel when the parent dies (prctl PR_SET_PDEATHSIG = 1; Linux).
_BOOTSTRAP = "import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); " \
             "signal.signal(signal.SIGTERM, signal.SIG_IGN); " \
             "import ctypes; ctypes.CDLL(None).prctl(1, {death}); "


#: Exit code of run_nodes for a refused parameter: a restart would be refused the same way.
REFUSED_EXIT_CODE = 2
#: "1" in a warm spare's environment: the node process does its imports, then waits (wait_if_spare).
SPARE_VARIABLE = "FIVEBAR_SPARE"
#: What the supervisor writes on a spare's stdin to activate it.
ACTIVATE = b"run\n"


def wait_if_spare() -> None:
    """In a warm spare (SPARE_VARIABLE): block until the supervisor activates it (a line on stdin); exit
    quietly when stdin closes without one (the run ended). Elsewhere: nothing."""
    if os.environ.pop(SPARE_VARIABLE, "") != "1":
        return
    if not sys.stdin.buffer.readline():
        sys.exit(0)


class NodeFailure(RuntimeError):
    """A node process died and is not (or no longer) restarted."""


def node_command(module: str, function: str, ros_args: list[str], finalises: bool = False) -> list[str]:
    """The command line of one node process: ``function`` of ``module`` as its main; ``finalises``: the
    node has a file to finish when its cell dies (SIGTERM then, else SIGKILL)."""
    death = int(signal.SIGTERM if finalises else signal.SIGKILL)
    code = f"{_BOOTSTRAP.format(death=death)}import sys; from {module} import {function} as main; " \
           "from fivebar_control.supervision import wait_if_spare; wait_if_spare(); sys.exit(main())"
    return [sys.executable, "-c", code, "--ros-args", *ros_args]


@dataclasses.dataclass
class NodeExit:
    """One unplanned exit of a node process, ``time_s`` after the start of the supervision."""

    node: str
    time_s: float
    returncode: int
    restarted_after_s: float | None = None     # None: not restarted (yet)


class ProcessSupervisor:
    """Starts, watches, restarts and stops the node processes of one cell run."""

    def __init__(self, commands: dict[str, list[str]], env: dict[str, str], restartable=(),
                 max_restarts: int = 3, backoff_s: float = 0.2, warm_spares: bool = False,
                 log: Callable[[str], None] | None = None):
        self.commands = commands
        # the children know their cell (realtime.cell_gone); spawned from the thread that supervises
        # (PR_SET_PDEATHSIG fires when the spawning thread ends)
        self.env = {**env, CELL_PID_VARIABLE: str(os.getpid())}
        self.restartable = frozenset(restartable)
        self.max_restarts = max_restarts
        self.backoff_s = backoff_s
        self.warm_spares = warm_spares
        self.log = log or (lambda text: print(f"[fivebar cell] {text}", file=sys.stderr))
        self.procs: dict[str, subprocess.Popen] = {}
        self.restarts = {name: 0 for name in commands}
        self.exits: list[NodeExit] = []
        self._due: dict[str, float] = {}           # node -> monotonic time of its restart
        self._t0 = time.monotonic()
        self.shm_segments_removed = 0
        self.participant_ids: dict[str, int] = {}   # restarted node -> the fresh participant ID it got
        self._handed_out: set[int] = set()          # every fresh participant ID given
        self._profiles: Path | None = None          # their Fast DDS profiles (a temporary directory)
        self._spares: dict[str, tuple[subprocess.Popen, int]] = {}   # node -> (waiting spare, its ID)
        self._records: Path | None = None           # where each node records its DDS participant
        self.participants_disposed = 0

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._remove_zombie_shm()                   # what killed participants of earlier runs left
        self._records = records_directory()
        self.env[RECORDS_VARIABLE] = str(self._records)
        for name in self.commands:
            self._spawn(name)
        if self.warm_spares:
            for name in self.commands:
                if name in self.restartable:
                    self._spawn_spare(name)

    def _remove_zombie_shm(self) -> None:
        """Fast DDS shared-memory segments of participants that are gone (a SIGKILLed node leaves its
        own): removed, counted and said (fivebar_msgs_py.dds.shm)."""
        result = remove_zombie_segments()
        self.shm_segments_removed += result.segments_removed
        if result.segments_removed:
            self.log(str(result))

    def _dispose_participant(self, name: str, proc: subprocess.Popen) -> None:
        """Tell every participant on this machine's domain that the dead process's participant is gone
        (its SPDP dispose, sent on its behalf: fivebar_msgs_py.dds.dispose), so that its peers drop its
        readers now and not after the 20 s lease, during which each write to them re-creates their
        shared-memory port. Nothing when it recorded no participant (it died before rclpy started)."""
        if self._records is None:
            return
        prefix = announce_gone(self._records, proc.pid, int(self.env.get("ROS_DOMAIN_ID") or 0))
        if prefix is None:
            return
        self.participants_disposed += 1
        self.log(f"node {name} gone (code {proc.returncode}): its DDS participant {prefix.hex()} "
                 "announced gone to its peers")

    def _spawn(self, name: str) -> None:
        self.procs[name] = subprocess.Popen(self.commands[name], env=self.env)

    def _fresh_environment(self, name: str) -> tuple[dict[str, str], int]:
        """The environment of a restart of ``name``: a Fast DDS participant ID that no participant of this
        run had (with the dead node's ID, Fast DDS's choice, the surviving writers kept writing into the
        dead shared-memory port), in a copy of the run's profile. Returns (environment, ID)."""
        if self._profiles is None:
            self._profiles = Path(tempfile.mkdtemp(prefix="fivebar-dds-"))
        participant_id = fresh_participant_id(int(self.env.get("ROS_DOMAIN_ID") or 0), self._handed_out)
        self._handed_out.add(participant_id)
        profile = profile_with_participant_id(self.env.get(PROFILE_VARIABLES[0]), participant_id,
                                              self._profiles / f"{name}-{participant_id}.xml")
        return {**self.env, **{v: str(profile) for v in PROFILE_VARIABLES}}, participant_id

    def _spawn_spare(self, name: str) -> None:
        env, participant_id = self._fresh_environment(name)
        proc = subprocess.Popen(self.commands[name], env={**env, SPARE_VARIABLE: "1"}, stdin=subprocess.PIPE)
        self._spares[name] = (proc, participant_id)

    def _restart(self, name: str) -> None:
        """Activate ``name``'s warm spare, or start a new process; then a new spare while restarts remain."""
        spare, participant_id = self._spares.pop(name, (None, None))
        activated = False
        if spare is not None and spare.poll() is None:
            try:
                spare.stdin.write(ACTIVATE)
                spare.stdin.close()
                activated = True
            except OSError:                  # it died just now
                pass
        if activated:
            self.procs[name] = spare
        else:
            env, participant_id = self._fresh_environment(name)
            self.procs[name] = subprocess.Popen(self.commands[name], env=env)
        self.participant_ids[name] = participant_id
        if self.warm_spares and self.restarts[name] < self.max_restarts:
            self._spawn_spare(name)

    def poll(self) -> None:
        """Handle exits and due restarts; raises NodeFailure for a death the run cannot survive."""
        now = time.monotonic()
        for name, proc in self.procs.items():
            if name in self._due or proc.poll() is None:
                continue
            self.exits.append(NodeExit(name, now - self._t0, proc.returncode))
            self._dispose_participant(name, proc)
            if proc.returncode < 0:         # killed by a signal: its shared-memory files stay behind
                self._remove_zombie_shm()
            if name not in self.restartable or self.restarts[name] >= self.max_restarts or \
                    proc.returncode == REFUSED_EXIT_CODE:
                why = "may not be restarted" if name not in self.restartable else \
                    "refused its parameters" if proc.returncode == REFUSED_EXIT_CODE else \
                    f"was restarted {self.restarts[name]} times already"
                raise NodeFailure(f"node {name} exited (code {proc.returncode}) and {why}")
            delay = self.backoff_s * 2 ** self.restarts[name]
            self._due[name] = now + delay
            self.log(f"node {name} exited (code {proc.returncode}); restarting it in {delay:.2f} s")
        for name, due in list(self._due.items()):
            if now >= due:
                del self._due[name]
                self.restarts[name] += 1
                exit_ = next(e for e in reversed(self.exits) if e.node == name)
                exit_.restarted_after_s = now - self._t0 - exit_.time_s
                self._restart(name)

    def poller(self, period_s: float, *checks: Callable[[], None]) -> Callable[[], None]:
        """A check to call as often as wanted (a spin loop's every turn): :meth:`poll`, then each of
        ``checks``, at most every ``period_s``, so a death the run cannot survive raises NodeFailure."""
        due = [time.monotonic()]

        def check() -> None:
            now = time.monotonic()
            if now >= due[0]:
                due[0] = now + period_s
                self.poll()
                for c in checks:
                    c()
        return check

    def pids(self) -> dict[str, int]:
        return {name: p.pid for name, p in self.procs.items()}

    def stop(self, order: tuple[str, ...] = (), grace_s: float = 3.0, resend_s: float = 0.2) -> None:
        """SIGINT, repeated until they exit, to the nodes of ``order`` one after the other, then to all
        others together; a process still there ``grace_s`` after its first SIGINT is killed. Warm spares
        first: their stdin closed, they exit (they hold no DDS participant yet; killed after 2 s)."""
        self._due.clear()
        spares = [proc for proc, _ in self._spares.values()]
        self._spares.clear()
        for proc in spares:
            with contextlib.suppress(OSError):
                proc.stdin.close()
        for proc in spares:
            try:
                proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        groups = [[n] for n in order if n in self.procs] + [[n for n in self.procs if n not in order]]
        for group in groups:
            deadline = time.monotonic() + grace_s
            while True:
                alive = [n for n in group if self.procs[n].poll() is None]
                if not alive or time.monotonic() > deadline:
                    break
                for n in alive:
                    self.procs[n].send_signal(signal.SIGINT)
                t_next = time.monotonic() + resend_s
                while time.monotonic() < t_next and any(self.procs[n].poll() is None for n in alive):
                    time.sleep(0.01)
            for n in group:
                if self.procs[n].poll() is None:
                    self.log(f"node {n} did not stop within {grace_s} s of SIGINT: killed")
                    self.procs[n].kill()
                    self.procs[n].wait()
                    self._dispose_participant(n, self.procs[n])
        if any(p.returncode < 0 for p in self.procs.values()):
            self._remove_zombie_shm()
        for directory in (self._profiles, self._records):
            if directory is not None:
                shutil.rmtree(directory, ignore_errors=True)
        self._profiles = self._records = None

    def report(self) -> dict:
        """Restarts per node and every unplanned exit, with the time each node was down [s]."""
        down = {}
        for e in self.exits:
            down[e.node] = down.get(e.node, 0.0) + (e.restarted_after_s or 0.0)
        return {"restarts": {n: k for n, k in self.restarts.items() if k},
                "node_exits": [dataclasses.asdict(e) for e in self.exits],
                "node_downtime_s": down, "dds_shm_zombie_segments_removed": self.shm_segments_removed,
                "dds_participants_disposed": self.participants_disposed}
