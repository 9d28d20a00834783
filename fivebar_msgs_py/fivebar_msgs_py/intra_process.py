"""Intra-process delivery of the per-period topics in a one-process cell (rclpy has no counterpart of
rclcpp's ``use_intra_process_comms``; this is one, for the cell's serialized samples).

Why: in one process every sample of the 1 kHz chain crossed Fast DDS to subscribers of the same
process. Measured here (real-time paper run, recorder in its own process): 46-100 us per publish
(the local deliveries run in the publishing thread, then the hand-off to the recorder process), about
450 us of every 1 ms period in ``publish`` alone, plus one executor dispatch per subscriber.

How: an :class:`IntraProcessBus` attached to a context (:func:`attach`) carries the topics of
:data:`INTRA_PROCESS_TOPICS` between the nodes of that context. A node's :class:`Output` still
publishes every sample on DDS while the topic has DDS subscribers (the drawing, ``ros2 topic echo`` and
Foxglove outside the process see every topic as before; the count is read again every
DDS_MATCH_CHECK_PERIOD_NS, so a new subscriber gets the samples from at most that long after it
matched, and a topic nobody outside reads costs no DDS write: measured, ~3-6 us a sample) and queues
it for the in-process subscribers, which take those topics from the bus only (no DDS subscription of
theirs, so no sample is received twice). The queue is
delivered by the spin loop between executor callbacks (:func:`fivebar_msgs_py.node_tools.spin_until`),
never inside ``publish``: no callback re-enters the node that published, as with DDS.

In a lock-step cell the recorder and the drawing run in the process too and take the bus's topics from
the bus (a real-time cell keeps them in their own processes, fed by the DDS copies).

What changes for a user: in-process subscribers of these topics do not appear in the graph
(``ros2 topic info`` counts the DDS endpoints), and a sample published on one of these topics from
outside the process does not reach the in-process nodes (the plant still sees a foreign publisher on
``command`` in the graph and refuses every command while it is there). Without a bus (one process per
node, ``ros2 run``, the node tests) nothing changes.
"""
from __future__ import annotations

import collections
import time
from typing import Callable

from . import layout

#: The per-period topics of the control path, /clock and the drawing (relative names as in layout): the bus
#: carries these.
INTRA_PROCESS_TOPICS = frozenset((
    layout.CLOCK, layout.JOINT_STATES, layout.IMU, layout.DESIRED_MOTION, layout.CTC_COMMAND, layout.VC_COMMAND,
    layout.SUPERVISOR_STATUS, layout.COMMAND, layout.ESTIMATED_JOINT_STATES, layout.ESTIMATOR_STATE,
    layout.PLANT_TRUTH, layout.MECHANISM,
))

#: Most deliveries in one turn of the spin loop before the executor gets its turn (timers, services,
#: DDS samples): a lock-step cell's chain never ends, and 64 deliveries are about five periods.
DELIVERIES_PER_TURN = 64
#: How often the bus reads a DDS publisher's subscriber count again [ns]: between two reads a topic's DDS
#: copies are sent, or not, as the last read said.
DDS_MATCH_CHECK_PERIOD_NS = 100_000_000

_BUSES: dict[int, "IntraProcessBus"] = {}


class BusSubscription:
    """An in-process subscription (what InputGuard.subscribe returns when the bus carries the topic)."""

    def __init__(self, bus: "IntraProcessBus", topic_name: str, node_name: str, callback: Callable[[bytes], None]):
        self.bus, self.topic_name, self.node_name, self.callback = bus, topic_name, node_name, callback

    def destroy(self) -> None:
        self.bus.unsubscribe(self)


class IntraProcessBus:
    """Serialized samples from the publishers of one process to its subscribers, in publish order."""

    def __init__(self, topics=INTRA_PROCESS_TOPICS, deliveries_per_turn: int = DELIVERIES_PER_TURN,
                 dds_match_check_period_ns: int = DDS_MATCH_CHECK_PERIOD_NS):
        self.topics = frozenset(topics)
        self.deliveries_per_turn = deliveries_per_turn
        self.dds_match_check_period_ns = dds_match_check_period_ns
        self._dds_matched: dict = {}           # DDS publisher -> (has subscribers, read at [ns])
        self._subscriptions: dict[str, list[BusSubscription]] = collections.defaultdict(list)
        self._publishers: dict[str, list[str]] = collections.defaultdict(list)
        self._pending: collections.deque = collections.deque()
        self._outbox: collections.deque = collections.deque()

    def carries(self, topic: str) -> bool:
        """Whether ``topic`` (a relative name of layout) goes over the bus."""
        return topic in self.topics

    def subscribe(self, topic_name: str, node_name: str, callback: Callable[[bytes], None]) -> BusSubscription:
        sub = BusSubscription(self, topic_name, node_name, callback)
        self._subscriptions[topic_name].append(sub)
        return sub

    def unsubscribe(self, sub: BusSubscription) -> None:
        subs = self._subscriptions.get(sub.topic_name, [])
        if sub in subs:
            subs.remove(sub)

    def advertise(self, topic_name: str, node_name: str) -> None:
        """Register a publisher of ``topic_name`` (node ``node_name``) in this process."""
        self._publishers[topic_name].append(node_name)

    def publisher_count(self, topic_name: str) -> int:
        """Publishers of ``topic_name`` in this process (the in-process counterpart of a DDS match)."""
        return len(self._publishers.get(topic_name, ()))

    def subscriber_count(self, topic_name: str) -> int:
        return len(self._subscriptions.get(topic_name, ()))

    def subscriber_names(self, topic_name: str) -> list[str]:
        return [s.node_name for s in self._subscriptions.get(topic_name, ())]

    def publish(self, topic_name: str, data: bytes, dds_publisher=None) -> None:
        """Queue ``data`` for every in-process subscriber of ``topic_name`` and, with ``dds_publisher``,
        for DDS (both sent by :meth:`deliver`)."""
        for sub in self._subscriptions.get(topic_name, ()):
            self._pending.append((sub.callback, data))
        if dds_publisher is not None:
            self._outbox.append((dds_publisher, data))

    @property
    def pending(self) -> int:
        return len(self._pending)

    def deliver(self) -> int:
        """Run the queued callbacks, and those their publishes queue, up to ``deliveries_per_turn``;
        then publish the queued samples on DDS, in publish order, those of the publishers that have DDS
        subscribers (:meth:`dds_wanted`). Returns how many callbacks ran.

        The DDS copies leave after the in-process chain has run (a real-time period's answer is in
        before them): publishing to the recorder's process costs 6-60 us a sample here, about 200 us of
        a period, which would otherwise sit between the sample and its answer. Each callback is a node's
        guarded handler (InputGuard): it refuses what it cannot use and never raises."""
        pending, n = self._pending, 0
        while pending and n < self.deliveries_per_turn:
            callback, data = pending.popleft()
            callback(data)
            n += 1
        outbox = self._outbox
        if outbox:
            now_ns = time.monotonic_ns()
            while outbox:
                publisher, data = outbox.popleft()
                if self.dds_wanted(publisher, now_ns):
                    publisher.publish(data)
        return n

    def dds_wanted(self, publisher, now_ns: int) -> bool:
        """Whether ``publisher`` has DDS subscribers, as its count said when last read (at most
        dds_match_check_period_ns before ``now_ns``)."""
        entry = self._dds_matched.get(publisher)
        if entry is None or now_ns - entry[1] >= self.dds_match_check_period_ns:
            entry = self._dds_matched[publisher] = (publisher.get_subscription_count() > 0, now_ns)
        return entry[0]


def attach(context, bus: IntraProcessBus | None = None) -> IntraProcessBus:
    """Give the nodes created in ``context`` from now on an intra-process bus; returns it."""
    bus = bus if bus is not None else IntraProcessBus()
    _BUSES[id(context)] = bus
    return bus


def detach(context) -> None:
    _BUSES.pop(id(context), None)


def bus_of(context) -> IntraProcessBus | None:
    """The bus attached to ``context``, or None (every topic over DDS)."""
    return _BUSES.get(id(context))


def bus_for(context, topic: str) -> IntraProcessBus | None:
    """The bus of ``context`` when it carries ``topic`` (a relative name of layout), else None (DDS)."""
    bus = _BUSES.get(id(context))
    return bus if bus is not None and bus.carries(topic) else None
