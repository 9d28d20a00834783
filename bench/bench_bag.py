"""Bag decoding speed: the project's numpy reader vs mcap_ros2's decoder vs rosbags' deserializer.

    .venv/bin/python bench/bench_bag.py [--repeat 6] [--bag PATH] [--json]

Builds a long cell bag (the headless paper run repeated and re-stamped, >= 200k messages), then decodes
the same file into numpy arrays (the fixed-layout topics: joint_states, imu, the Float64MultiArray
streams, /clock) three ways, and reports messages/s, the ratio of the project's reader to the faster
of the other two, and the reader's peak traced memory (tracemalloc) against the size of its output
arrays.
"""
from __future__ import annotations

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

FIXED = ("sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu", "std_msgs/msg/Float64MultiArray",
         "rosgraph_msgs/msg/Clock")


def build_bag(path: Path, repeat: int) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))   # the synthetic bag fixture
    from bag_synthetic import write_record_bag
    from fivebar_control.headless import run_scenario
    from fivebar_control.metrics import RunRecord
    from fivebar_control.scenario import load_scenario
    sc = load_scenario("paper")
    rec = run_scenario(sc)
    span = rec.time_s[-1] + sc.control_period_s
    fields = [f.name for f in dataclasses.fields(RunRecord)]
    parts = {f: [] for f in fields}
    for i in range(repeat):
        for f in fields:
            v = getattr(rec, f)
            parts[f].append(v + i * span if f == "time_s" else v)
    long = RunRecord(**{f: np.concatenate(parts[f]) for f in fields})
    w = write_record_bag(path, long, sc)
    return sum(w.message_counts.values())


# ---- the three decoders, all into the same numpy arrays ----------------------------------------------
def _t(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _extract(type_name: str, m):
    if type_name == "sensor_msgs/msg/JointState":
        return (_t(m.header.stamp), list(m.position), list(m.velocity), list(m.effort))
    if type_name == "sensor_msgs/msg/Imu":
        a, w, q = m.linear_acceleration, m.angular_velocity, m.orientation
        return (_t(m.header.stamp), (a.x, a.y, a.z), (w.x, w.y, w.z), (q.x, q.y, q.z, q.w))
    if type_name == "std_msgs/msg/Float64MultiArray":
        return (list(m.data),)
    return (_t(m.clock),)


def _to_arrays(rows: dict) -> dict:
    out = {}
    for topic, items in rows.items():
        cols = list(zip(*items))
        out[topic] = [np.asarray(c) for c in cols]
    return out


def decode_project(path: Path) -> tuple[int, dict]:
    from fivebar_control.bag.reader import read_bag
    bag = read_bag(path, keep_messages=False)
    n = sum(d.count for d in bag.topics.values() if d.type in FIXED)
    return n, {t: d.fields for t, d in bag.topics.items() if d.type in FIXED}


def decode_mcap_ros2(path: Path) -> tuple[int, dict]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    rows: dict = {}
    n = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            if schema.name in FIXED:
                rows.setdefault(channel.topic, []).append(_extract(schema.name, msg))
                n += 1
    return n, _to_arrays(rows)


def decode_rosbags(path: Path) -> tuple[int, dict]:
    from rosbags.highlevel import AnyReader
    rows: dict = {}
    n = 0
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if c.msgtype in FIXED]
        for c, _, raw in r.messages(connections=conns):
            rows.setdefault(c.topic, []).append(_extract(c.msgtype, r.deserialize(raw, c.msgtype)))
            n += 1
    return n, _to_arrays(rows)


def timed(fn, path, runs: int = 1) -> tuple[float, int, dict]:
    best, n, out = float("inf"), 0, None
    for _ in range(runs):
        out = None
        gc.collect()
        t0 = time.perf_counter()
        n, out = fn(path)
        best = min(best, time.perf_counter() - t0)
    return best, n, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=6, help="paper runs in the bag (34k messages each)")
    ap.add_argument("--bag", help="use (or keep) this bag file instead of a temporary one")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    tmp = None
    if args.bag and Path(args.bag).exists():
        path = Path(args.bag)
        build_s = 0.0
    else:
        tmp = tempfile.TemporaryDirectory()
        path = Path(args.bag) if args.bag else Path(tmp.name) / "long.mcap"
        t0 = time.perf_counter()
        build_n = build_bag(path, args.repeat)
        build_s = time.perf_counter() - t0
        print(f"built {path} ({build_n} messages, {path.stat().st_size / 1e6:.1f} MB) in {build_s:.1f} s")
    # the project's reader: best of 3; the others once (they are slow)
    t_p, n_p, arrays = timed(decode_project, path, 3)
    out_bytes = sum(a.nbytes for fields in arrays.values() for a in fields.values())
    del arrays
    t_m, n_m, _ = timed(decode_mcap_ros2, path)
    t_r, n_r, _ = timed(decode_rosbags, path)
    assert n_p == n_m == n_r, (n_p, n_m, n_r)
    gc.collect()
    tracemalloc.start()
    n_p2, arrays = decode_project(path)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rate = {"project": n_p / t_p, "mcap_ros2": n_m / t_m, "rosbags": n_r / t_r}
    faster = max(rate["mcap_ros2"], rate["rosbags"])
    result = {"messages": n_p, "file_MB": path.stat().st_size / 1e6,
              "seconds": {"project": t_p, "mcap_ros2": t_m, "rosbags": t_r},
              "messages_per_s": rate, "ratio_vs_faster_other": rate["project"] / faster,
              "peak_traced_MB": peak / 1e6, "output_arrays_MB": out_bytes / 1e6,
              "peak_over_output": peak / out_bytes}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{n_p} messages decoded into numpy arrays (same bag, same run):")
        for k in ("project", "mcap_ros2", "rosbags"):
            print(f"  {k:<10} {rate[k]:>12,.0f} msg/s  ({result['seconds'][k]:.3f} s)")
        print(f"  ratio project / faster of the others: {result['ratio_vs_faster_other']:.1f}x (goal >= 5x)")
        print(f"  project reader peak traced memory {peak / 1e6:.1f} MB for {out_bytes / 1e6:.1f} MB of output "
              f"arrays ({result['peak_over_output']:.2f}x)")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
