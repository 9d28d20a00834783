"""ProcessSupervisor (fivebar_control.supervision, ROS-free): restarts of a dead restartable node wait
the back-off and get a Fast DDS participant ID of their own; a node that may not be restarted ends the
run."""
from __future__ import annotations

import sys
import time

import pytest

from fivebar_control.supervision import NodeFailure, ProcessSupervisor

DIES = [sys.executable, "-c", "import sys; sys.exit(1)"]
LIVES = [sys.executable, "-c", "import time; time.sleep(30)"]


def poll_until(procs: ProcessSupervisor, done, timeout_s: float = 20.0) -> None:
    t_end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < t_end:
        procs.poll()
        time.sleep(0.01)


def test_supervision_restart_waits_for_the_backoff_doubling_per_restart():
    procs = ProcessSupervisor({"dies": DIES}, env={}, restartable=("dies",), max_restarts=2, backoff_s=0.3,
                              log=lambda text: None)
    procs.start()
    try:
        poll_until(procs, lambda: procs.restarts["dies"] == 2)
        first, second = procs.exits[:2]
        assert first.restarted_after_s >= 0.3 and second.restarted_after_s >= 0.6
        with pytest.raises(NodeFailure, match="restarted 2 times already"):
            poll_until(procs, lambda: False, timeout_s=5.0)
    finally:
        procs.stop()


def test_supervision_a_restarted_node_gets_a_participant_id_no_participant_of_the_run_had(tmp_path):
    """Fast DDS gives a new participant the lowest free ID: a node restarted after a SIGKILL took the dead
    node's, and with it the shared-memory port the surviving writers still wrote into. Each restart
    runs with a profile (the cell's, plus participantID) fixing an ID not handed out before."""
    import os
    import xml.etree.ElementTree as ET
    from fivebar_msgs_py.dds import PROFILE, PROFILE_VARIABLES
    from fivebar_msgs_py.dds.participant import NAMESPACE, PROBED_PARTICIPANT_IDS
    seen = tmp_path / "profiles.txt"
    node = [sys.executable, "-c", f"import os, sys; open({str(seen)!r}, 'a').write("
            f"os.environ[{PROFILE_VARIABLES[0]!r}] + ' ' + os.environ[{PROFILE_VARIABLES[1]!r}] + '\\n'); sys.exit(1)"]
    env = {"ROS_DOMAIN_ID": "97", PROFILE_VARIABLES[0]: str(PROFILE), PROFILE_VARIABLES[1]: str(PROFILE)}
    procs = ProcessSupervisor({"node": node}, env=env, restartable=("node",), max_restarts=2, backoff_s=0.01,
                              log=lambda text: None)
    procs.start()
    ids = []
    try:
        with pytest.raises(NodeFailure):
            poll_until(procs, lambda: False, timeout_s=10.0)
        lines = [line.split() for line in seen.read_text().splitlines()]
        assert len(lines) == 3 and lines[0] == [str(PROFILE)] * 2     # the first start: the cell's profile
        ns = f"{{{NAMESPACE}}}"
        for fastrtps, fastdds in lines[1:]:
            assert fastrtps == fastdds != str(PROFILE)
            root = ET.parse(fastrtps).getroot()
            participant = root.find(f"{ns}profiles/{ns}participant[@is_default_profile='true']")
            ids.append(int(participant.find(f"{ns}rtps/{ns}participantID").text))
            # the cell's transports are kept
            assert [t.text for t in participant.findall(f"{ns}rtps/{ns}userTransports/{ns}transport_id")] == \
                [t.text for t in ET.parse(PROFILE).getroot().iter(f"{ns}transport_id")][:2]
    finally:
        procs.stop()
    assert len(set(ids)) == 2 and all(0 <= i < PROBED_PARTICIPANT_IDS for i in ids)
    assert procs.participant_ids == {"node": ids[-1]}
    assert procs._profiles is None and not os.path.exists(lines[1][0])     # removed at the stop


def test_supervision_a_node_that_may_not_be_restarted_ends_the_run():
    procs = ProcessSupervisor({"plant": DIES, "other": LIVES}, env={}, restartable=("other",), log=lambda text: None)
    procs.start()
    try:
        with pytest.raises(NodeFailure, match="node plant exited .* may not be restarted"):
            poll_until(procs, lambda: False, timeout_s=10.0)
    finally:
        procs.stop(grace_s=1.0)
    assert procs.procs["other"].poll() is not None


def test_supervision_removes_the_shared_memory_files_a_killed_node_leaves(tmp_path):
    """A node process with a Fast DDS participant, SIGKILLed: its segment stays in /dev/shm until the
    supervisor sees the death and removes it (counted in the report); the restarted node's stays."""
    import os
    import signal
    from fivebar_msgs_py.dds import shm
    ready = tmp_path / "ready"
    node = [sys.executable, "-c", "import pathlib, sys, time, rclpy; rclpy.init(); n = rclpy.create_node('shm_node');"
            f"pathlib.Path({str(ready)!r}).write_text(str(time.time())); time.sleep(60)"]
    procs = ProcessSupervisor({"node": node}, env=dict(os.environ), restartable=("node",), backoff_s=0.01,
                              log=lambda text: None)
    procs.start()
    try:
        t_end = time.monotonic() + 30.0
        while not ready.exists() and time.monotonic() < t_end:
            time.sleep(0.05)
        assert ready.exists(), "the node never came up"
        time.sleep(shm.MIN_AGE_S + 0.5)             # its files are older than the cleanup's minimum age
        locked = {n for n in os.listdir(shm.SHM_DIR) if shm._SEGMENT_LOCK.match(n) and shm.lock_held(shm.SHM_DIR / n)}
        pid = procs.pids()["node"]
        os.kill(pid, signal.SIGKILL)
        poll_until(procs, lambda: procs.exits)
        left = set(os.listdir(shm.SHM_DIR))
        unlocked_now = {n for n in locked & left if not shm.lock_held(shm.SHM_DIR / n)}
        assert not unlocked_now, f"the killed node's lock files are still there: {unlocked_now}"
        assert procs.report()["dds_shm_zombie_segments_removed"] >= 1
        poll_until(procs, lambda: procs.restarts["node"] == 1)
    finally:
        procs.stop()


def test_supervision_announces_a_killed_nodes_participant_gone_to_its_peers():
    """A node that recorded its DDS participant and is then SIGKILLed: the supervisor sends its SPDP
    dispose to the discovery port of every participant ID of the domain (here one port, held by this
    test in place of a peer) and counts it; a node that recorded nothing gets none."""
    import socket
    from fivebar_msgs_py.dds.dispose import RECORDS_VARIABLE, spdp_dispose
    from fivebar_msgs_py.dds.participant import metatraffic_unicast_port
    domain, prefix = 98, bytes(range(20, 32))
    node = [sys.executable, "-c", "import os, signal; "
            "from fivebar_msgs_py.dds.dispose import write_participant_record; "
            f"write_participant_record(bytes.fromhex({prefix.hex()!r})); os.kill(os.getpid(), signal.SIGKILL)"]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", metatraffic_unicast_port(domain, 7)))
        peer.settimeout(10.0)
        reports = []
        for command in (node, DIES):
            procs = ProcessSupervisor({"node": command}, env={"ROS_DOMAIN_ID": str(domain)}, restartable=("node",),
                                      max_restarts=0, log=lambda text: None)
            procs.start()
            try:
                assert RECORDS_VARIABLE in procs.env
                with pytest.raises(NodeFailure):
                    poll_until(procs, lambda: False, timeout_s=10.0)
            finally:
                procs.stop()
            reports.append(procs.report()["dds_participants_disposed"])
            assert procs._records is None                   # the records' directory removed at the stop
        assert peer.recv(4096) == spdp_dispose(prefix)
    assert reports == [1, 0]


def test_supervision_a_restart_activates_a_warm_spare_that_has_done_its_imports(tmp_path):
    """warm_spares: beside each restartable node a spare process imports the node's module and waits; a
    restart activates it (no import on the restart's path: measured, a real-time cell across processes
    starved a restart importing at normal priority for 14 s), a new spare follows while restarts remain,
    and stop() ends the spares too."""
    import json
    import os
    import psutil
    from fivebar_control.supervision import node_command
    log = tmp_path / "log.jsonl"
    (tmp_path / "slow_node.py").write_text(
        "import json, os, sys, time\n"
        f"LOG = {str(log)!r}\n"
        "def note(what):\n"
        "    open(LOG, 'a').write(json.dumps([what, os.getpid(), time.monotonic()]) + '\\n')\n"
        "time.sleep(0.6)                      # a slow import\n"
        "note('imported')\n"
        "def main():\n"
        "    note('ran')\n"
        "    time.sleep(1.5 if sum(1 for line in open(LOG) if 'ran' in line) < 3 else 30)   # then it dies\n"
        "    return 1\n")
    env = {**os.environ, "ROS_DOMAIN_ID": "96",
           "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    procs = ProcessSupervisor({"node": node_command("slow_node", "main", [])}, env=env, restartable=("node",),
                              max_restarts=3, backoff_s=0.05, warm_spares=True, log=lambda text: None)
    procs.start()
    try:
        def ran() -> int:
            return sum(1 for line in log.read_text().splitlines() if "ran" in line) if log.exists() else 0
        poll_until(procs, lambda: ran() == 3 and len(procs.exits) == 2)
        events = [json.loads(line) for line in log.read_text().splitlines()]
        imported = {pid: t for what, pid, t in events if what == "imported"}
        runs = [(pid, t) for what, pid, t in events if what == "ran"]
        assert len(runs) == 3 and len(procs.exits) == 2
        for (pid, t), exit_ in zip(runs[1:], procs.exits):
            # the restart ran in a process that had imported before the death it replaces
            assert imported[pid] < procs._t0 + exit_.time_s and t - (procs._t0 + exit_.time_s) < 0.5
        assert len(procs.participant_ids) == 1
        children = psutil.Process().children()
        assert len(children) == 2                     # the running node and its next spare
    finally:
        procs.stop(grace_s=1.0)
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]


def test_supervision_a_control_node_imports_none_of_the_plants_dynamics():
    """A controller's process (its start, its restart, its warm spare) imports neither Pinocchio nor the
    plant's compiled kernels nor scipy: the plant's dynamics take ~0.5 s of CPU to import and ~120 MB, in
    a cell whose cores are busy with the control path (docs/realtime.md, a fault)."""
    import json
    import subprocess
    nodes = ("ctc_controller", "vc_controller", "supervisor", "trajectory_generator")
    code = ("import importlib, json, sys\n"
            "for name in sys.argv[1:]: importlib.import_module('fivebar_control.nodes.' + name)\n"
            "print(json.dumps(sorted(m for m in ('pinocchio', 'numba', 'scipy', 'fivebar_sim.dynamics', "
            "'fivebar_sim.plant') if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code, *nodes], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []
