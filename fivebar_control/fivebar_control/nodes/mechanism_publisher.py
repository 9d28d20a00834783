"""`mechanism_publisher` node: the five-bar as a visualization_msgs/MarkerArray on `mechanism`.

Off the control path: it only listens (``state_topic``, supervisor/status, the latched planned_path;
best-effort, depth 1) and draws one state sample per 1/``rate_hz`` of the samples' own stamps (sim time
in lock-step, so a lock-step bag holds rate_hz frames per simulated second), with the sigma of that same
sample (supervisor/status with its stamp; the latest sigma if that never comes before the next sample).
Every message holds the whole drawing (:mod:`fivebar_control.mechanism`), so a bag player showing the
last message shows everything:

  ns links          LINE_LIST   the five links, coloured by assembly mode (the base link grey)
  ns joints         SPHERE_LIST A11, A21 (base colour) and the elbows A12, A22 (assembly-mode colour)
  ns platform       SPHERE      the platform A13
  ns planned_path   LINE_STRIP  the plan's waypoints (DELETE until a plan arrives)
  ns type2_locus    LINE_LIST   the Type 2 locus of the current working mode, in the whole workspace
  ns free_direction ARROW       t_s from the platform, sigma * l / 2 long (DELETE while sigma = 0)

Frame: layout.WORLD_FRAME ('base': origin midway between A11 and A21, x towards A21, z up), z = 0; the
header stamp is the state sample's stamp. Parameters: model.* (the geometry), state_topic (a
sensor_msgs/JointState in layout.JOINT_NAMES order: joint_states, or the state estimator's output),
rate_hz (changeable at run time). Inputs it cannot use are refused and counted by its InputGuard
(reported on `diagnostics`); nothing is published for them.
"""
from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from fivebar_msgs_py import layout, qos, wire
from fivebar_msgs_py.convert import MessageError, planned_path_waypoints
from fivebar_msgs_py.node_tools import InputGuard, Output, ParameterSpec, declare_parameters, run_nodes

from .. import mechanism as mech
from .common import MODEL_PARAMETERS, node_model

#: Latest sample only: a slow viewer never holds a publisher of the control loop back.
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Points of the Type 2 locus per message at most (the locus is resampled to this).
MAX_LOCUS_POINTS = 120
LINK_WIDTH_M = 0.003
JOINT_DIAMETER_M = 0.008
PLATFORM_DIAMETER_M = 0.012
THIN_LINE_M = 0.0012

PARAMETERS = MODEL_PARAMETERS + (
    ParameterSpec("state_topic", layout.JOINT_STATES,
                  "sensor_msgs/JointState topic drawn (layout.JOINT_NAMES order), e.g. the state estimator's",
                  read_only=True, check=lambda v: None if v.strip() else "must name a topic"),
    ParameterSpec("rate_hz", 50.0, "publishing rate of the drawing [Hz]", minimum=0.1, maximum=1000.0),
)


def _colour(hex_colour: str, alpha: float = 1.0) -> tuple[float, float, float, float]:
    return (*mech.colour_rgb(hex_colour), alpha)


def locus_segments(polylines, max_points: int = MAX_LOCUS_POINTS) -> list[tuple]:
    """The polylines as (start, end) pairs for a LINE_LIST, every polyline resampled by one common
    stride so that all of them together keep at most ``max_points`` points (ends kept)."""
    total = sum(len(p) for p in polylines)
    stride = max(1, math.ceil(total / max_points))
    out = []
    for p in polylines:
        idx = np.unique(np.r_[np.arange(0, len(p), stride), len(p) - 1])
        pts = p[idx]
        out.extend((tuple(pts[i]), tuple(pts[i + 1])) for i in range(len(pts) - 1))
    return out


def locus_marker(locus: list[tuple]) -> wire.MarkerData:
    """The type2_locus LINE_LIST (built once per working mode: its points are most of the message)."""
    return wire.MarkerData("type2_locus", Marker.LINE_LIST, Marker.ADD, (THIN_LINE_M, 0.0, 0.0),
                           _colour(mech.LOCUS_COLOUR), points=wire.pack_points([p for seg in locus for p in seg]))


def planned_path_marker(waypoints: list[tuple[float, float]] | None) -> wire.MarkerData:
    """The planned_path LINE_STRIP (built once per plan); DELETE without a plan."""
    return wire.MarkerData("planned_path", Marker.LINE_STRIP, Marker.ADD if waypoints else Marker.DELETE,
                           (THIN_LINE_M, 0.0, 0.0), _colour(mech.PLANNED_PATH_COLOUR),
                           points=wire.pack_points(waypoints or ()))


_BASE_JOINT_COLOURS = wire.pack_colours([_colour(mech.BASE_JOINT_COLOUR)] * 2)


def mechanism_markers(frame: mech.MechanismFrame, locus: wire.MarkerData,
                      path: wire.MarkerData) -> list[wire.MarkerData]:
    """The markers of one frame (see the module docstring for the namespaces), ``locus`` and ``path``
    (:func:`locus_marker`, :func:`planned_path_marker`) among them."""
    colour = _colour(frame.colour)
    segments = frame.links()
    links = wire.MarkerData(
        "links", Marker.LINE_LIST, Marker.ADD, (LINK_WIDTH_M, 0.0, 0.0), colour,
        points=wire.pack_points([p for seg in segments for p in seg]),
        colours=wire.pack_colours([colour] * (2 * len(segments) - 2) + [_colour(mech.BASE_LINK_COLOUR)] * 2))
    joints = wire.MarkerData("joints", Marker.SPHERE_LIST, Marker.ADD, (JOINT_DIAMETER_M,) * 3, colour,
                             points=wire.pack_points((*frame.base, *frame.elbows)),
                             colours=_BASE_JOINT_COLOURS + wire.pack_colours([colour] * 2))
    platform = wire.MarkerData("platform", Marker.SPHERE, Marker.ADD, (PLATFORM_DIAMETER_M,) * 3,
                               _colour(mech.PLATFORM_COLOUR), position=frame.platform)
    tip = frame.free_arrow_tip()
    arrow = wire.MarkerData("free_direction", Marker.ARROW, Marker.ADD if tip is not None else Marker.DELETE,
                            (0.002, 0.005, 0.006), _colour(mech.FREE_DIRECTION_COLOUR),
                            points=wire.pack_points((frame.platform, tip)) if tip is not None else b"")
    return [links, joints, platform, path, locus, arrow]


class MechanismPublisher(Node):
    def __init__(self, **kwargs):
        super().__init__("mechanism_publisher", **kwargs)
        values = declare_parameters(self, PARAMETERS, on_change=self._on_change)
        self.view = mech.MechanismView(node_model(self, values))
        self.state_topic = values["state_topic"]
        self.period_ns = round(1e9 / values["rate_hz"])
        self.samples = 0                       # state samples taken in, and frames published
        self.published = 0
        self._pending: tuple | None = None     # (stamp, position) of the sample to draw next
        self._last_ns: int | None = None       # stamp of the last sample taken for drawing
        self._sigma = 0.0
        self._path = planned_path_marker(None)
        self._loci: dict[tuple[int, int], wire.MarkerData] = {}
        self._locus(self.view.params.working_mode_branches)   # the model's, now: ~30 ms, not in the first frame
        self.pub = Output(self, MarkerArray, layout.MECHANISM, qos.STREAM)
        self.inputs = InputGuard(self)
        self.inputs.subscribe(JointState, self.state_topic, self._on_state, LATEST)
        self.inputs.subscribe(Float64MultiArray, layout.SUPERVISOR_STATUS, self._on_status, LATEST)
        self.inputs.subscribe(PoseArray, layout.PLANNED_PATH, self._on_plan, qos.LATCHED)

    def _on_change(self, name: str, value) -> None:
        if name == "rate_hz":
            self.period_ns = round(1e9 / float(value))

    def _on_state(self, data: bytes) -> None:
        """Take one sample per 1/rate_hz of the samples' own time (sim time in lock-step: the bag holds
        rate_hz frames per simulated second); it is drawn when its supervisor/status arrives, else with
        the latest sigma when the next sample comes."""
        stamp, position, _, _ = wire.decode_joint_state(data)
        self.samples += 1
        if self._pending is not None:
            self._draw(self._sigma)
        if self._last_ns is not None and 0 <= stamp - self._last_ns < self.period_ns:
            return
        self._last_ns = stamp
        self._pending = (stamp, position)

    def _on_status(self, data: bytes) -> None:
        values = wire.decode_array(data)
        if len(values) != len(layout.SUPERVISOR_FIELDS):
            raise MessageError(f"supervisor/status: {len(values)} values, expected {list(layout.SUPERVISOR_FIELDS)}")
        sigma = values[layout.SUPERVISOR_FIELDS.index("sigma")]
        if not math.isfinite(sigma):
            raise MessageError(f"supervisor/status: sigma {sigma!r} is not finite")
        self._sigma = sigma
        stamp = values[layout.SUPERVISOR_FIELDS.index("state_stamp_ns")]
        if self._pending is not None and layout.array_stamp(self._pending[0]) == stamp:
            self._draw(sigma)

    def _on_plan(self, data: bytes) -> None:
        points = planned_path_waypoints(deserialize_message(data, PoseArray))
        if not all(math.isfinite(v) for p in points for v in p):
            raise MessageError(f"planned_path: non-finite waypoint in {points}")
        self._path = planned_path_marker(points)

    def _draw(self, sigma: float) -> None:
        (stamp, position), self._pending = self._pending, None
        frame = self.view.frame(position, sigma)
        self.pub.publish(wire.encode_marker_array(stamp, layout.WORLD_FRAME, mechanism_markers(
            frame, self._locus(frame.working_mode), self._path)))
        self.published += 1

    def _locus(self, working_mode: tuple[int, int]) -> wire.MarkerData:
        """The type2_locus marker of a working mode, built at its first use."""
        if working_mode not in self._loci:
            self._loci[working_mode] = locus_marker(locus_segments(self.view.locus(working_mode)))
        return self._loci[working_mode]


def main(args=None) -> int:
    return run_nodes([MechanismPublisher], args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
