"""Cell-like bags without a running graph: a :class:`RunRecord` (e.g. from the headless simulation)
turned into the messages the cell's nodes publish, written with :class:`.writer.BagWriter`.

Per row k (stamp t_k): ``/clock`` (lock-step mode), ``joint_states`` (effort = applied torque),
``imu``, ``desired_motion``, ``supervisor/status`` (1/cond(A) from the joint positions, sigma),
``ctc/command`` and ``vc/command`` (optional; the record has only the blend, so both carry it), and
``command``; ``planned_path`` once at the start. Log times are ``start_ns + t_k`` plus a few
microseconds per topic in that order, as a recorder would see them.
"""
from __future__ import annotations

import os
from typing import Sequence

import numpy as np
import yaml
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from fivebar_msgs_py import convert, layout
from fivebar_sim.kinematics import FiveBarKinematics

from fivebar_control.metrics import RunRecord, inverse_condition_numbers
from fivebar_control.bag.writer import CELL_METADATA, BagWriter

#: Receive delay of each topic after the sample instant [ns] in a synthetic bag.
LOG_DELAYS_NS = {layout.CLOCK: 0, layout.JOINT_STATES: 20_000, layout.IMU: 25_000, layout.DESIRED_MOTION: 60_000,
                 layout.SUPERVISOR_STATUS: 110_000, layout.CTC_COMMAND: 120_000, layout.VC_COMMAND: 125_000,
                 layout.COMMAND: 150_000}


def cell_metadata(scenario, mode: str = "lockstep", controller: str | None = None, **extra) -> dict:
    """The 'fivebar_cell' metadata of a run of ``scenario`` (a fivebar_control.scenario.Scenario)."""
    meta = {"scenario": yaml.safe_dump(dict(scenario.source), sort_keys=False),
            "scenario_name": scenario.name,
            "parameters": yaml.safe_dump(scenario.plant_params.to_mapping(), sort_keys=False),
            "controller": controller or scenario.controller, "mode": mode,
            "control_period_s": repr(scenario.control_period_s)}
    meta.update({k: str(v) for k, v in extra.items()})
    return meta


class _Desired:
    __slots__ = ("position", "velocity", "acceleration", "path_point", "path_tangent", "segment_index")


def write_record_bag(path: str | os.PathLike, record: RunRecord, scenario, *, mode: str = "lockstep",
                     namespace: str = "", start_ns: int = 1_700_000_000_000_000_000,
                     candidates: bool = True, flush_period_s: float = 1.0, compression: str = "zstd",
                     chunk_size: int = 1 << 20, topics: Sequence[str] | None = None,
                     metadata: dict | None = None, finish: bool = True, stamp_offset_ns: int = 0) -> BagWriter:
    """Write ``record`` as a cell bag at ``path``; returns the (finished) writer.

    ``topics`` (relative names) limits what is written (e.g. to make a bag with a topic missing);
    ``finish=False`` leaves the file without summary (call ``writer.finish()`` or not);
    ``stamp_offset_ns`` shifts every stamp (e.g. 1.7e18: wall-clock stamps as in real-time mode)."""
    ns = namespace.rstrip("/")

    def full(rel: str) -> str:
        return rel if rel.startswith("/") else f"{ns}/{rel}"

    wanted = set(layout.MESSAGE_TYPES) if topics is None else set(topics)
    if mode != "lockstep":
        wanted.discard(layout.CLOCK)
    if not candidates:
        wanted -= {layout.CTC_COMMAND, layout.VC_COMMAND}
    meta = cell_metadata(scenario, mode, **(metadata or {}))
    w = BagWriter(path, flush_period_s=flush_period_s, compression=compression, chunk_size=chunk_size,
                  metadata={CELL_METADATA: meta})
    from fivebar_msgs_py import qos as cell_qos
    qos_of = {layout.CLOCK: cell_qos.CLOCK, layout.PLANNED_PATH: cell_qos.LATCHED}
    order = [layout.PLANNED_PATH, layout.CLOCK, layout.JOINT_STATES, layout.IMU, layout.DESIRED_MOTION,
             layout.SUPERVISOR_STATUS, layout.CTC_COMMAND, layout.VC_COMMAND, layout.COMMAND]
    for rel in order:
        if rel in wanted:
            w.add_topic(full(rel), layout.MESSAGE_TYPES[rel], qos_profiles=[qos_of.get(rel, cell_qos.STREAM)])

    traj = scenario.trajectory()
    kin = FiveBarKinematics(scenario.plant_params)
    inv = inverse_condition_numbers(kin, record.joint_position)
    stamps = np.round(record.time_s * 1e9).astype(np.int64) + int(stamp_offset_ns)
    p = scenario.plant_params
    if layout.PLANNED_PATH in wanted:
        w.write(full(layout.PLANNED_PATH), serialize_message(convert.planned_path_msg(scenario.waypoints, int(stamps[0]))),
                start_ns + int(stamps[0]) - int(stamp_offset_ns), int(stamps[0]))
    for k in range(len(record)):
        s = int(stamps[k])
        t0 = start_ns + s - int(stamp_offset_ns)

        def put(rel, msg):
            if rel in wanted:
                w.write(full(rel), serialize_message(msg), t0 + LOG_DELAYS_NS[rel], s)

        if layout.CLOCK in wanted:
            put(layout.CLOCK, Clock(clock=convert.ns_to_time(s)))
        put(layout.JOINT_STATES, convert.joint_state_msg(s, record.joint_position[k], record.joint_velocity[k],
                                                         record.applied_torque[k]))
        if layout.IMU in wanted:
            v = record.joint_velocity[k]
            put(layout.IMU, convert.imu_msg(s, record.imu_acceleration[k], (0.0, 0.0, float(v[0] + v[2])),
                                            p.imu_accel_noise_std_mps2, p.imu_gyro_noise_std_rad_s))
        if layout.DESIRED_MOTION in wanted:
            ref = traj.sample(float(record.time_s[k]))
            d = _Desired()
            d.position, d.velocity = tuple(record.desired_position[k]), tuple(record.desired_velocity[k])
            d.acceleration = tuple(record.desired_acceleration[k])
            d.path_point, d.path_tangent, d.segment_index = ref.path_point, ref.path_tangent, ref.segment_index
            put(layout.DESIRED_MOTION, convert.desired_msg(d, s))
        put(layout.SUPERVISOR_STATUS, convert.supervisor_msg(float(inv[k]), float(record.sigma[k]), s))
        put(layout.CTC_COMMAND, convert.command_msg(record.command[k], s))
        put(layout.VC_COMMAND, convert.command_msg(record.command[k], s))
        put(layout.COMMAND, convert.command_msg(record.command[k], s))
    if finish:
        w.finish()
    else:
        w.flush()
    return w


#: Wall-clock origin of the stamps of :func:`write_answered_bag` [ns].
WALL_START_NS = 1_700_000_000_000_000_000


def write_answered_bag(path, record: RunRecord, scenario, answers: dict, diagnostics: Sequence = ()) -> np.ndarray:
    """A real-time bag (wall-clock stamps from WALL_START_NS) whose commands are ``answers``:
    {row: [receive delay after the sample's stamp, ns, ...]}; ``diagnostics``: [(row, {key: value})]
    as one-status DiagnosticArrays of the plant, logged at that row. Returns the stamps."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from fivebar_msgs_py import wire
    w = write_record_bag(path, record, scenario, mode="realtime", finish=False, stamp_offset_ns=WALL_START_NS,
                         topics=[t for t in layout.MESSAGE_TYPES if t != layout.COMMAND])
    w.add_topic("/command", layout.MESSAGE_TYPES[layout.COMMAND])
    w.add_topic("/diagnostics", layout.MESSAGE_TYPES[layout.DIAGNOSTICS])
    stamps = np.round(record.time_s * 1e9).astype(np.int64) + WALL_START_NS
    for k, delays in sorted(answers.items()):
        for delay in delays:
            w.write("/command", wire.encode_command(record.command[k], int(stamps[k])), int(stamps[k]) + delay,
                    int(stamps[k]))
    for k, values in diagnostics:
        msg = DiagnosticArray(status=[DiagnosticStatus(name="fivebar plant", values=[
            KeyValue(key=key, value=str(v)) for key, v in values.items()])])
        msg.header.stamp = convert.ns_to_time(int(stamps[k]))
        w.write("/diagnostics", serialize_message(msg), int(stamps[k]), int(stamps[k]))
    w.finish()
    return stamps
