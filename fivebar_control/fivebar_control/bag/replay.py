"""`fivebar replay BAG`: republish a cell bag's recorded CDR bytes (no decode, no re-encode).

* ``rate=R`` (default 1): each message at its recorded receive time, scaled by 1/R, from the start;
* ``lockstep``: instant by instant on ``/clock``: the instant's ``/clock`` (recorded, or made from the
  ``joint_states`` stamp when the bag has none) then the messages of that instant, as fast as
  possible; with ``gate_topic`` (a Float64MultiArray with the state stamp, e.g. the ``command`` of a
  controller under test) the next instant waits until a message on it answers the current stamp.

Only topics and types of the cell's interface (fivebar_msgs_py.layout.ALL_MESSAGE_TYPES: with an
actuated-only run's estimator topics and plant/truth, in any namespace) are replayed: a bag with others is refused unless ``topics`` picks known ones. Publishers
use the cell's QoS (latched plan, stream depth 100). Messages of damaged chunks are never replayed;
the result's ``damage`` lists what was skipped.
"""
from __future__ import annotations

import os
import time
from typing import Callable, Iterable, Sequence

import rclpy
from rclpy.node import Node

from fivebar_msgs_py import layout, qos, wire
from fivebar_msgs_py.rules import GATE_TIMEOUT_S, REPLAY_RATE
from fivebar_msgs_py.node_tools import make_executor

from . import cdr
from .definitions import DefinitionError, message_class
from .mcapio import McapFormatError, McapScanner
from .reader import BagError, find_namespace


def _relative(topic: str, ns: str) -> str | None:
    if topic == layout.CLOCK:
        return layout.CLOCK
    prefix = ns + "/"
    if topic.startswith(prefix):
        return topic[len(prefix):]
    return None


def plan_topics(path: str, topics: Sequence[str] | None = None) -> tuple[dict, str]:
    """{recorded topic: (relative name, type)} to replay and the namespace; raises BagError."""
    if not os.path.exists(path):
        raise BagError(f"{path}: no such file")
    try:
        scanner = McapScanner(path)
    except McapFormatError as exc:
        raise BagError(str(exc)) from None
    with scanner:
        if not scanner.report.summary_read:
            for _ in scanner.batches():   # truncated bag: one pass to learn its channels
                pass
        if scanner.profile and scanner.profile != "ros2" and not any(
                c.message_encoding == "cdr" for c in scanner.channels.values()):
            raise BagError(f"{path}: not a ROS 2 bag (MCAP profile {scanner.profile!r})")
        channels = {c.topic: (scanner.schemas[c.schema_id].name if c.schema_id in scanner.schemas else "",
                              c.message_encoding) for c in scanner.channels.values()}
    if not channels:
        raise BagError(f"{path}: empty bag (no channels)")
    ns = find_namespace(channels)
    chosen = {}
    unknown = []
    for topic, (type_name, enc) in sorted(channels.items()):
        rel = _relative(topic, ns)
        if topics is not None and not any(topic == t or rel == t or topic == "/" + t.lstrip("/") for t in topics):
            continue
        if enc != "cdr" or layout.ALL_MESSAGE_TYPES.get(rel) != type_name:
            unknown.append(f"{topic} ({type_name or 'no schema'}, {enc})")
            continue
        chosen[topic] = (rel, type_name)
    if unknown:
        raise BagError(f"{path}: cannot replay topic(s) the cell does not know: {', '.join(unknown)} "
                       f"(the cell's: {', '.join(layout.ALL_MESSAGE_TYPES)}); pick known ones with --topics")
    if topics is not None:
        missing = [t for t in topics if not any(t in (top, rel) or top == "/" + t.lstrip("/")
                                                for top, (rel, _) in chosen.items())]
        if missing:
            raise BagError(f"{path}: topic(s) {missing} are not in the bag (it has {sorted(channels)})")
    if not chosen:
        raise BagError(f"{path}: nothing to replay")
    return chosen, ns


class Replayer(Node):
    """Publishers for the chosen topics of a bag; :meth:`play` republishes the messages."""

    def __init__(self, path: str | os.PathLike, *, topics: Sequence[str] | None = None, rate: float = 1.0,
                 lockstep: bool = False, gate_topic: str | None = None, gate_timeout_s: float = 5.0,
                 node_name: str = "replay", plan: tuple[dict, str] | None = None, **kwargs):
        REPLAY_RATE.check(rate)
        GATE_TIMEOUT_S.check(gate_timeout_s)
        super().__init__(node_name, **kwargs)
        self.path = os.fspath(path)
        self.plan, self.namespace = plan if plan is not None else plan_topics(self.path, topics)
        self.rate, self.lockstep = float(rate), bool(lockstep)
        self.publishers_by_topic = {}
        for topic, (rel, type_name) in self.plan.items():
            try:
                cls = message_class(type_name)
            except DefinitionError as exc:
                raise BagError(str(exc)) from None
            profile = qos.LATCHED if rel == layout.PLANNED_PATH else qos.CLOCK if rel == layout.CLOCK else qos.STREAM
            self.publishers_by_topic[topic] = self.create_publisher(cls, topic, profile)
        if lockstep and layout.CLOCK not in self.publishers_by_topic:
            from rosgraph_msgs.msg import Clock
            self._clock_pub = self.create_publisher(Clock, layout.CLOCK, qos.CLOCK)
        else:
            self._clock_pub = self.publishers_by_topic.get(layout.CLOCK)
        self.published: dict[str, int] = {t: 0 for t in self.plan}
        self.published[layout.CLOCK] = self.published.get(layout.CLOCK, 0)
        self.instants = 0
        self.gate_timeouts = 0
        self.damage: list[str] = []
        self._gate_stamp = None
        self._gate_timeout_s = float(gate_timeout_s)
        self._gated = bool(gate_topic)
        if gate_topic:
            from std_msgs.msg import Float64MultiArray
            self.create_subscription(Float64MultiArray, gate_topic, self._on_gate, qos.STREAM, raw=True)

    def _on_gate(self, data: bytes) -> None:
        s = cdr.source_stamp_ns(cdr.FLOAT64_MULTI_ARRAY, data)
        if s is not None:
            self._gate_stamp = s if self._gate_stamp is None else max(self._gate_stamp, s)

    def wait_for_subscribers(self, executor, timeout_s: float) -> bool:
        """Spin until every publisher has a subscriber (then settle 0.1 s) or ``timeout_s``."""
        end = time.monotonic() + timeout_s
        pubs = list(self.publishers_by_topic.values())
        ok = False
        while time.monotonic() < end and self.context.ok():
            if all(p.get_subscription_count() > 0 for p in pubs):
                ok = True
                break
            executor.spin_once(timeout_sec=0.02)
        settle = time.monotonic() + 0.1
        while time.monotonic() < settle and self.context.ok():
            executor.spin_once(timeout_sec=0.02)
        return ok

    def _sleep_until(self, executor, due: float) -> bool:
        while self.context.ok():
            left = due - time.monotonic()
            if left <= 0:
                return True
            executor.spin_once(timeout_sec=min(left, 0.05))
        return False

    def play(self, executor) -> dict:
        """Republish the bag; returns the published counts per topic."""
        with McapScanner(self.path, read_summary=False) as scanner:
            start_wall = time.monotonic()
            first = None
            has_clock = layout.CLOCK in self.plan
            current = None
            for ch, lt, pt, data in scanner.messages():
                if not self.context.ok():
                    break
                pub = self.publishers_by_topic.get(ch.topic)
                if pub is None:
                    continue
                rel = self.plan[ch.topic][0]
                if not self.lockstep:
                    if first is None:
                        first = lt
                    if not self._sleep_until(executor, start_wall + (lt - first) * 1e-9 / self.rate):
                        break
                else:
                    starts = rel == layout.CLOCK if has_clock else rel == layout.JOINT_STATES
                    if starts:
                        if current is not None:
                            self._end_instant(executor, current)
                        current = pt
                        self.instants += 1
                        if not has_clock:
                            self._clock_pub.publish(wire.encode_clock(pt))
                            self.published[layout.CLOCK] += 1
                pub.publish(data)
                self.published[ch.topic] += 1
                executor.spin_once(timeout_sec=0)
            if self.lockstep and current is not None:
                self._end_instant(executor, current)
            self.damage = scanner.report.problems()
        return dict(self.published)

    def _end_instant(self, executor, stamp: int) -> None:
        if not self._gated:
            executor.spin_once(timeout_sec=0)
            return
        end = time.monotonic() + self._gate_timeout_s
        while self.context.ok() and (self._gate_stamp is None or self._gate_stamp < stamp):
            if time.monotonic() > end:
                self.gate_timeouts += 1
                self.get_logger().warning(f"gate: no answer to stamp {stamp} within {self._gate_timeout_s} s")
                return
            executor.spin_once(timeout_sec=0.01)


def replay(path: str | os.PathLike, *, topics: Sequence[str] | None = None, rate: float = 1.0,
           lockstep: bool = False, gate_topic: str | None = None, gate_timeout_s: float = 5.0,
           wait_subscribers_s: float = 1.0, context=None, extra_nodes: Iterable[Node] = (),
           until: Callable[[], bool] | None = None, linger_s: float = 0.5, executor_kind: str = "events") -> dict:
    """Build a :class:`Replayer` in ``context`` (default: the global one, already initialised), play the
    bag, then keep spinning ``linger_s`` (or until ``until()``) so the last messages get delivered."""
    plan = plan_topics(os.fspath(path), topics)   # refuse a bag before any ROS object exists
    ctx = context if context is not None else rclpy.get_default_context()
    node = Replayer(path, topics=topics, rate=rate, lockstep=lockstep, gate_topic=gate_topic,
                    gate_timeout_s=gate_timeout_s, context=ctx, plan=plan)
    executor = make_executor(executor_kind, ctx)
    executor.add_node(node)
    for n in extra_nodes:
        executor.add_node(n)
    try:
        node.wait_for_subscribers(executor, wait_subscribers_s)
        counts = node.play(executor)
        end = time.monotonic() + linger_s
        while ctx.ok() and time.monotonic() < end and not (until is not None and until()):
            executor.spin_once(timeout_sec=0.01)
        counts = {k: v for k, v in counts.items() if v or k in node.plan}
        return {"published": counts, "instants": node.instants, "gate_timeouts": node.gate_timeouts,
                "damage": node.damage}
    finally:
        executor.remove_node(node)
        for n in extra_nodes:
            executor.remove_node(n)
        node.destroy_node()
        executor.shutdown()
