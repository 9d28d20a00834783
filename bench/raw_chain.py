"""A raw rclpy chain with the cell's topology and message types but trivial callbacks: the transport's limit.

    plant --joint_states--> traj --desired--> ctc, vc --candidates--> supervisor --command--> plant
(ctc, vc and supervisor also take joint_states). Lock-step: the plant publishes the next sample when the
command for the last one arrives. Real time: the plant ticks a 1 kHz wall timer.
Run one node per process with `python bench/raw_chain.py NODE MODE SECONDS`, or use `run_chain`.
"""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "66")

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from fivebar_msgs_py import qos  # noqa: E402
from fivebar_msgs_py.node_tools import make_executor, spin_until  # noqa: E402

NAMES = ("plant", "traj", "ctc", "vc", "supervisor")


def _stamp(msg: JointState) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class RawPlant:
    def __init__(self, node, mode: str):
        self.node, self.mode = node, mode
        self.k = 0
        self.sent_at = 0
        self.latencies, self.periods = [], []
        self.answered = 0
        self.deadlines = self.missed = 0
        self.pub = node.create_publisher(JointState, "raw/joint_states", qos.STREAM)
        node.create_subscription(Float64MultiArray, "raw/command", self.on_command, qos.STREAM)
        self.last_tick = 0

    def publish(self) -> None:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.k * 1_000_000, 1_000_000_000)
        msg.name = ["q11", "q21", "q12", "q22", "q13"]
        msg.position = [0.1] * 5
        msg.velocity = [0.0] * 5
        msg.effort = [0.0] * 5
        self.sent_at = time.monotonic_ns()
        self.pub.publish(msg)

    def on_command(self, msg: Float64MultiArray) -> None:
        if int(msg.data[2]) != self.k * 1_000_000:
            return
        self.latencies.append((time.monotonic_ns() - self.sent_at) * 1e-9)
        self.answered = self.k
        if self.mode == "lockstep":
            self.k += 1
            self.publish()

    def tick(self) -> None:
        now = time.monotonic_ns()
        if self.last_tick:
            self.periods.append((now - self.last_tick) * 1e-9)
        self.last_tick = now
        self.deadlines += 1
        self.missed += self.answered != self.k
        self.k += 1
        self.publish()


def build(name: str, node, mode: str):
    """Create the endpoints of one chain node on ``node``; returns the plant object for 'plant'."""
    if name == "plant":
        return RawPlant(node, mode)
    if name == "traj":
        pub = node.create_publisher(Float64MultiArray, "raw/desired", qos.STREAM)
        node.create_subscription(JointState, "raw/joint_states",
                                 lambda m: pub.publish(Float64MultiArray(data=[0.0] * 11 + [float(_stamp(m))])),
                                 qos.STREAM)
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
    """Start the plant, run for ``seconds`` of wall time, return figures."""
    if mode == "lockstep":
        plant.publish()
    else:
        plant.node.create_timer(0.001, plant.tick)
    t0 = time.monotonic()
    spin_until(executor, context, lambda: time.monotonic() - t0 > seconds, timeout_s=0.01)
    wall = time.monotonic() - t0
    lat = np.array(plant.latencies) if plant.latencies else np.array([np.nan])
    per = np.array(plant.periods) if plant.periods else np.array([np.nan])
    return {"steps_per_s": plant.k / wall, "latency_p50_s": float(np.percentile(lat, 50)),
            "latency_p99_s": float(np.percentile(lat, 99)), "period_p50_s": float(np.percentile(per, 50)),
            "period_p99_s": float(np.percentile(per, 99)), "period_max_s": float(np.max(per)),
            "deadline_met_fraction": 1.0 - plant.missed / plant.deadlines if plant.deadlines else float("nan")}


def run_chain(mode: str, seconds: float, processes: bool) -> dict:
    context = Context()
    rclpy.init(context=context, args=[])
    procs = []
    try:
        executor = make_executor("events", context)
        if processes:
            import subprocess
            for name in NAMES[1:]:
                procs.append(subprocess.Popen([sys.executable, __file__, name, mode, str(seconds + 10)]))
            names = ["plant"]
        else:
            names = list(NAMES)
        plant = None
        for name in names:
            node = rclpy.create_node(f"raw_{name}", context=context, start_parameter_services=False)
            executor.add_node(node)
            plant = build(name, node, mode) or plant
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
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    ex = make_executor("events", ctx)
    n = rclpy.create_node(f"raw_{name}", context=ctx, start_parameter_services=False)
    ex.add_node(n)
    build(name, n, mode)
    t_end = time.monotonic() + seconds
    spin_until(ex, ctx, lambda: time.monotonic() > t_end)
    rclpy.try_shutdown(context=ctx)
