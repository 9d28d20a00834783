"""A raw rclpy chain with the cell's topology and message types but trivial callbacks: the transport's limit.

    plant --joint_states--> ctc, vc --candidates--> supervisor --command--> plant
(traj publishes the desired motion of the next sample on each sample, off the critical path, as the
cell's trajectory generator does). Lock-step: the plant publishes the next sample when the
command for the last one arrives. Real time: the spin loop wakes the plant on the 1 kHz grid of the wall
clock, as the cell's plant (its ``next_wakeup_ns``/``wake``).
Run one node per process with `python bench/raw_chain.py NODE MODE SECONDS [PRIORITY]`, or use `run_chain`.
The answer to sample k is due at tick k + d (``pipeline_periods``), as in the cell's plant.
"""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "66")
# the cell's Fast DDS profile (loopback transports; the flow controllers' sender thread off SCHED_FIFO,
# where it busy-waits: without it a harness process held a core for 9 minutes) for this process and
# the chain's processes it starts, before the first participant
from fivebar_msgs_py.dds import profile_environment  # noqa: E402  (pure Python)
os.environ.update(profile_environment())

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from fivebar_msgs_py import qos  # noqa: E402
from fivebar_msgs_py.node_tools import make_executor, spin_until  # noqa: E402
from fivebar_msgs_py.realtime import SchedulingRequest, apply_scheduling, parse_cpus, scheduled  # noqa: E402
from fivebar_sim.loop import StepScheduler  # noqa: E402

NAMES = ("plant", "traj", "ctc", "vc", "supervisor")
PERIOD_NS = 1_000_000


def _stamp(msg: JointState) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class RawPlant:
    """The cell plant's protocol (fivebar_sim.loop.StepScheduler: deadlines, pipeline depth d, latency of
    every answer) with a trivial sample in place of the dynamics."""

    def __init__(self, node, mode: str, pipeline_periods: int = 1):
        self.node, self.mode = node, mode
        self.scheduler = StepScheduler(mode, PERIOD_NS, pipeline_periods)
        self.pub = node.create_publisher(JointState, "raw/joint_states", qos.STREAM)
        node.create_subscription(Float64MultiArray, "raw/command", self.on_command, qos.STREAM)

    def publish(self) -> None:
        msg = JointState()
        stamp = self.scheduler.steps * PERIOD_NS
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.name = ["q11", "q21", "q12", "q22", "q13"]
        msg.position = [0.1] * 5
        msg.velocity = [0.0] * 5
        msg.effort = [0.0] * 5
        self.scheduler.published(stamp, time.monotonic_ns())
        self.pub.publish(msg)

    def on_command(self, msg: Float64MultiArray) -> None:
        self.scheduler.answer((0.0, 0.0), int(msg.data[2]), time.monotonic_ns())
        if self.mode == "lockstep":
            self.advance_lockstep()

    def advance_lockstep(self) -> None:
        while self.scheduler.lockstep_periods(time.monotonic_ns()):
            self.publish()

    def next_wakeup_ns(self) -> int | None:
        return self.scheduler.next_tick_ns()

    def wake(self, now_ns: int) -> None:
        if self.scheduler.realtime_tick(now_ns):
            self.publish()


def build(name: str, node, mode: str, pipeline_periods: int = 1):
    """Create the endpoints of one chain node on ``node``; returns the plant object for 'plant'."""
    if name == "plant":
        return RawPlant(node, mode, pipeline_periods)
    if name == "traj":   # the desired motion one period ahead, as the cell's trajectory generator
        pub = node.create_publisher(Float64MultiArray, "raw/desired", qos.STREAM)
        ahead = {"next": None}

        def desired(m: JointState) -> None:
            stamp = _stamp(m)
            if stamp != ahead["next"]:          # the first sample, or one after a skip: not sent ahead
                pub.publish(Float64MultiArray(data=[0.0] * 11 + [float(stamp)]))
            ahead["next"] = stamp + PERIOD_NS
            pub.publish(Float64MultiArray(data=[0.0] * 11 + [float(ahead["next"])]))
        node.create_subscription(JointState, "raw/joint_states", desired, qos.STREAM)
        return None
    inputs = {"ctc": ("raw/joint_states", "raw/desired"), "vc": ("raw/joint_states", "raw/desired"),
              "supervisor": ("raw/joint_states", "raw/ctc", "raw/vc")}[name]
    out = {"ctc": "raw/ctc", "vc": "raw/vc", "supervisor": "raw/command"}[name]
    pub = node.create_publisher(Float64MultiArray, out, qos.STREAM)
    pending: dict[int, int] = {}

    def arrive(stamp: int) -> None:
        pending[stamp] = pending.get(stamp, 0) + 1
        if pending[stamp] == len(inputs):
            del pending[stamp]
            pub.publish(Float64MultiArray(data=[0.0, 0.0, float(stamp)]))
    for topic in inputs:
        if topic == "raw/joint_states":
            node.create_subscription(JointState, topic, lambda m: arrive(_stamp(m)), qos.STREAM)
        else:
            node.create_subscription(Float64MultiArray, topic, lambda m: arrive(int(m.data[-1])), qos.STREAM)
    return None


def drive(plant: RawPlant, executor, context, mode: str, seconds: float) -> dict:
    """Start the plant, run for ``seconds`` of wall time, return the scheduler's figures + steps/s."""
    plant.publish()
    if mode == "lockstep":
        plant.advance_lockstep()
        plant.node.create_timer(0.01, plant.advance_lockstep)      # an overdue answer, as the cell's plant
    t0 = time.monotonic()
    spin_until(executor, context, lambda: time.monotonic() - t0 > seconds, timeout_s=0.01,
               clocked=[plant] if mode == "realtime" else [])
    wall = time.monotonic() - t0
    return {"steps_per_s": plant.scheduler.steps / wall, **plant.scheduler.summary()}


#: The cell's node of each chain node (its CPU set in a cell across processes: fivebar_control.cell.cpu_split).
CELL_NODES = {"plant": "plant", "traj": "trajectory_generator", "ctc": "ctc_controller", "vc": "vc_controller",
              "supervisor": "supervisor"}


def run_chain(mode: str, seconds: float, processes: bool, priority: int = 0, pipeline_periods: int = 1,
              cpus: dict[str, str] | None = None) -> dict:
    """The chain in this process (``processes`` False) or one process per node; ``priority``: SCHED_FIFO
    priority of every chain process (0: normal), set before rclpy starts as the cell's nodes do; ``cpus``:
    each process's CPU set by cell node name ('0,1' strings, as realtime_cpus; None: unpinned)."""
    cpus = {name: (cpus or {}).get(CELL_NODES[name], "") for name in NAMES}
    with scheduled(SchedulingRequest(priority, cpus=parse_cpus(cpus["plant"])), "raw chain"):
        return _run_chain(mode, seconds, processes, priority, pipeline_periods, cpus)


def _run_chain(mode: str, seconds: float, processes: bool, priority: int, pipeline_periods: int,
               cpus: dict[str, str]) -> dict:
    context = Context()
    rclpy.init(context=context, args=[])
    procs = []
    try:
        executor = make_executor("events", context)
        if processes:
            import subprocess
            for name in NAMES[1:]:
                procs.append(subprocess.Popen([sys.executable, __file__, name, mode, str(seconds + 10), str(priority),
                                               cpus[name]]))
            names = ["plant"]
        else:
            names = list(NAMES)
        plant = None
        for name in names:
            node = rclpy.create_node(f"raw_{name}", context=context, start_parameter_services=False)
            executor.add_node(node)
            plant = build(name, node, mode, pipeline_periods) or plant
        deadline = time.monotonic() + 20
        while plant.pub.get_subscription_count() < 4 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        settle = time.monotonic() + 1.0
        spin_until(executor, context, lambda: time.monotonic() > settle, timeout_s=0.05)
        return drive(plant, executor, context, mode, seconds)
    finally:
        for p in procs:
            p.terminate()
            p.wait()
        rclpy.try_shutdown(context=context)


if __name__ == "__main__":
    name, mode, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    apply_scheduling(SchedulingRequest(int(sys.argv[4]) if len(sys.argv) > 4 else 0,
                                       cpus=parse_cpus(sys.argv[5] if len(sys.argv) > 5 else "")), f"raw_{name}")
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    ex = make_executor("events", ctx)
    n = rclpy.create_node(f"raw_{name}", context=ctx, start_parameter_services=False)
    ex.add_node(n)
    build(name, n, mode)
    t_end = time.monotonic() + seconds
    spin_until(ex, ctx, lambda: time.monotonic() > t_end)
    rclpy.try_shutdown(context=ctx)
