"""Any message on any topic of a running cell: a hostile process sends a few hundred random and
adversarial payloads on every topic of the cell's interface while a lock-step run goes on. Every node
stays alive, the run completes, and the bag (read with the project's reader) shows no non-finite and no
over-limit torque applied."""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from fivebar_control.bag.reader import read_run
from fivebar_control.cell import run_cell
from fivebar_control.scenario import load_scenario
from fivebar_msgs_py import layout

#: Payloads per topic, sent over about ATTACK_S seconds.
PAYLOADS_PER_TOPIC = 300
ATTACK_S = 2.5

ATTACKER = f"""
import math, random, sys, time
import rclpy
from fivebar_control.bag.definitions import message_class
from fivebar_msgs_py import layout, qos, wire

rng = random.Random(7)
BAD = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 1e9, -1e9]

def junk(topic):
    kind = rng.randrange(7)
    if kind == 0:
        return b"\\x01\\x00\\x00\\x00"                                   # the payload that killed four nodes
    if kind == 1:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
    if kind == 2:
        return b"\\x00\\x01\\x00\\x00" + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 120)))
    if kind == 3:                                                       # a cell JointState, hostile values
        stamp = rng.randrange(0, 10 ** 10)
        pos = [rng.choice(BAD + [0.0] * 4) for _ in range(5)]
        return wire.encode_joint_state(stamp, pos, [rng.choice(BAD) for _ in range(5)], (0.0, 0.0))
    if kind == 4:                                                       # an array of any size and values
        n = rng.randrange(0, 16)
        return wire.encode_array([rng.choice(BAD) for _ in range(n)], tuple(f"f{{i}}" for i in range(n)))
    if kind == 5:                                                       # an unstamped huge command
        return wire.encode_array([1e9, -1e9], ("tau_q11_Nm", "tau_q21_Nm"))
    valid = wire.encode_joint_state(0, [0.0] * 5, [0.0] * 5, (0.0, 0.0))
    return valid[:rng.randrange(len(valid))]                            # truncated

rclpy.init()
node = rclpy.create_node("attacker")
pubs = {{}}
for topic, type_name in layout.MESSAGE_TYPES.items():
    profile = qos.LATCHED if topic == layout.PLANNED_PATH else qos.CLOCK if topic == layout.CLOCK else qos.STREAM
    pubs[topic] = node.create_publisher(message_class(type_name), topic, profile)
time.sleep(float(sys.argv[1]))                                          # discovery, the cell's start
sent = 0
for _ in range({PAYLOADS_PER_TOPIC}):
    for topic, pub in pubs.items():
        try:
            pub.publish(junk(topic))
            sent += 1
        except Exception:                   # the sender's DDS refuses some bytes itself (e.g. empty)
            pass
    time.sleep({ATTACK_S / PAYLOADS_PER_TOPIC})
print("sent", sent, flush=True)
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_reliability_hostile_payloads_on_every_topic(tmp_path, processes):
    spec = tmp_path / "shuttle.yaml"
    spec.write_text(yaml.safe_dump({"name": "shuttle", "waypoints": [[0.0, 0.15], [0.0, 0.035], [0.0, 0.15]],
                                    "segment_duration_s": 1.5, "controller": "multi", "hold_s": 0.2}))
    attacker = subprocess.Popen([sys.executable, "-c", ATTACKER, "3.0" if processes else "1.2"],
                                stdout=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        run = run_cell(str(spec), "lockstep", processes=processes, bag=tmp_path / "hostile.mcap", timeout_s=300.0)
        wall_s = time.monotonic() - t0
    finally:
        out, _ = attacker.communicate(timeout=60)
    sent = int(out.split()[-1])
    print(f"{sent} hostile payloads; the run took {wall_s:.1f} s")
    assert sent > 0.8 * PAYLOADS_PER_TOPIC * len(layout.MESSAGE_TYPES)
    if processes:                                       # nobody died, nobody was restarted
        assert run.summary["supervision"]["node_exits"] == []
    record, _ = read_run(run.bag_path)
    scenario = load_scenario(str(spec))
    limit = np.array(scenario.plant_params.torque_limit_Nm)
    # the bag holds the attacker's joint_states too (a recorder keeps what is on the topic): the plant's
    # samples are the ones on its sim-time grid k * control_period_s (the attacker's stamps are random ns)
    k = record.time_s / scenario.control_period_s
    plant = np.isclose(k, np.round(k), rtol=0.0, atol=1e-6) & (record.time_s <= scenario.duration_s + 1e-9)
    assert np.count_nonzero(plant) == round(scenario.duration_s / scenario.control_period_s) + 1   # completed
    assert np.all(np.isfinite(record.applied_torque[plant]))
    assert np.all(np.abs(record.applied_torque[plant]) <= limit + 1e-12)
    assert np.all(np.isfinite(record.joint_position[plant]))
