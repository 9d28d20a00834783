"""Wiring shared by every node of the cell (plant and controllers alike): validated parameters with
descriptors, guarded subscriptions (:class:`InputGuard`), the executor choice and a spin loop that ends
cleanly on SIGINT/SIGTERM (:class:`StopRequest`).

rclpy 7.1.6's EventsExecutor hangs in ``spin()`` (measured on this machine, see the project's notes on
its ROS wheels); a loop of ``spin_once(timeout_sec=...)`` works and exits on signals, so that is the
only way nodes are spun.
"""
from __future__ import annotations

import dataclasses
import math
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from . import layout, qos
from .dds.dispose import RECORDS_VARIABLE, guid_prefix_of, write_participant_record
from .intra_process import BusSubscription, bus_for, bus_of
from .realtime import MAX_PRIORITY, SchedulingError, apply_scheduling, cell_gone, request_from_ros_args
from .rules import Rule
from .yamlfile import YamlInputError, parse_yaml

EXECUTORS = ("events", "single")


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: default, unit-bearing description, bounds, choices, read-only flag.
    With ``rule`` (fivebar_msgs_py.rules), the bounds and the check are the quantity's one rule."""

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple | None = None
    read_only: bool = False
    check: Callable[[Any], str | None] | None = None  # extra rule: returns a reason or None
    rule: Rule | None = None

    @classmethod
    def from_rule(cls, rule: Rule, default: Any, name: str | None = None, description: str | None = None,
                  **kwargs) -> "ParameterSpec":
        """The parameter ``name`` (default: the rule's key) of a quantity, bounded by its rule."""
        return cls(name or rule.key, int(default) if rule.integer else float(default),
                   description or rule.description, minimum=rule.minimum, maximum=rule.maximum, rule=rule, **kwargs)

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is refused, or None."""
        if isinstance(self.default, bool) != isinstance(value, bool):
            return f"expected {type(self.default).__name__}, got {value!r}"
        if self.rule is not None:
            return self.rule.problem(value) or (self.check(value) if self.check else None)
        if isinstance(self.default, (int, float)) and not isinstance(self.default, bool):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                return f"expected a number, got {value!r}"
            if not math.isfinite(value):
                return f"must be finite, got {value!r}"
            if self.minimum is not None and value < self.minimum:
                return f"must be >= {self.minimum}, got {value!r}"
            if self.maximum is not None and value > self.maximum:
                return f"must be <= {self.maximum}, got {value!r}"
        if self.choices is not None and value not in self.choices:
            return f"must be one of {list(self.choices)}, got {value!r}"
        return self.check(value) if self.check else None

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.choices is not None:
            d.additional_constraints = f"one of {list(self.choices)}"
        lo = -sys.float_info.max if self.minimum is None else self.minimum
        hi = sys.float_info.max if self.maximum is None else self.maximum
        if isinstance(self.default, float) and (self.minimum is not None or self.maximum is not None):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        elif isinstance(self.default, int) and not isinstance(self.default, bool) and (
                self.minimum is not None or self.maximum is not None):
            d.integer_range = [IntegerRange(from_value=int(max(lo, -2 ** 63)), to_value=int(min(hi, 2 ** 63 - 1)),
                                            step=0)]
        return d


def yaml_mapping_problem(text: str) -> str | None:
    """ParameterSpec check for a string parameter holding a YAML mapping ('' allowed)."""
    if not text:
        return None
    try:
        value = parse_yaml(text, "value")       # the cell's YAML rules: no duplicate keys, no aliases
    except YamlInputError as exc:
        return str(exc)
    return None if isinstance(value, dict) else "must be a YAML mapping (key: value)"


class ParameterRefused(ValueError):
    """A start-up parameter value that the node refuses; the message names it and says why."""


def declare_parameters(node: Node, specs: Sequence[ParameterSpec],
                       on_change: Callable[[str, Any], None] | None = None) -> dict[str, Any]:
    """Declare and validate ``specs``; later changes are validated the same way and, once accepted,
    passed to ``on_change(name, value)``. Returns the start-up values."""
    by_name = {s.name: s for s in specs}
    values = {}
    for spec in specs:
        try:
            value = node.declare_parameter(spec.name, spec.default, spec.descriptor()).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            raise ParameterRefused(f"{node.get_name()}: parameter {spec.name!r} refused: {exc}") from None
        reason = spec.problem(value)
        if reason:
            raise ParameterRefused(f"{node.get_name()}: parameter {spec.name!r} refused: {reason}")
        values[spec.name] = value

    def validate(params) -> SetParametersResult:
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            reason = spec.problem(p.value)
            if reason:
                node.get_logger().warning(f"parameter {p.name!r} refused: {reason}")
                return SetParametersResult(successful=False, reason=f"{p.name}: {reason}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(validate)
    if on_change is not None:
        node.add_post_set_parameters_callback(
            lambda params: [on_change(p.name, p.value) for p in params if p.name in by_name])
    return values


def refusal_reason(exc: Exception) -> str:
    """Class of a refused input: the MessageError's reason ('undecodable', 'size', 'non_finite', 'names',
    'stamp', ...), 'undecodable' for bytes rclpy cannot deserialize, else the exception's class name
    (e.g. 'ModelEvaluationError' for a state the model cannot evaluate)."""
    reason = getattr(exc, "reason", None)
    if isinstance(reason, str):
        return reason
    if type(exc).__name__ == "RMWError":  # rclpy.serialization.deserialize_message on bad bytes
        return "undecodable"
    return type(exc).__name__


class PathLogger:
    """Logging from the control path: one message per ``period_s`` per key at most, the clock checked
    first. An rclpy log call costs about a millisecond here (its /rosout message and the console; measured
    0.9-1.1 ms), and its own throttle looks the caller up on the stack at every call, suppressed or not:
    on a 1 kHz path either is a missed deadline."""

    def __init__(self, node: Node, period_s: float = 1.0):
        self.node = node
        self.period_s = period_s
        self._logged_at: dict[str, float] = {}

    # one call site per severity: rclpy refuses a call site whose severity changes between calls
    _LEVELS = {"info": lambda logger, text: logger.info(text),
               "warning": lambda logger, text: logger.warning(text),
               "error": lambda logger, text: logger.error(text)}

    def __call__(self, level: str, key: str, text: Callable[[], str]) -> None:
        """Log ``text()`` at ``level`` ('info', 'warning', 'error') unless ``key`` was logged lately."""
        now = time.monotonic()
        if now - self._logged_at.get(key, -math.inf) >= self.period_s:
            self._logged_at[key] = now
            self._LEVELS[level](self.node.get_logger(), text())


def subscribe_serialized(node: Node, msg_type, topic: str, callback: Callable[[bytes], None],
                         qos_profile, on_matched: Callable[[int], None] | None = None
                         ) -> Subscription | BusSubscription:
    """``callback(cdr_bytes)`` for every sample of ``topic``: from the context's intra-process bus when it
    carries the topic (fivebar_msgs_py.intra_process), else a raw DDS subscription; ``on_matched(count)``
    with the number of publishers DDS has matched, whenever it changes (DDS only)."""
    bus = bus_for(node.context, topic)
    if bus is not None:
        return bus.subscribe(node.resolve_topic_name(topic), node.get_name(), callback)
    events = None if on_matched is None else \
        SubscriptionEventCallbacks(matched=lambda info: on_matched(info.current_count))
    return node.create_subscription(msg_type, topic, callback, qos_profile, raw=True, event_callbacks=events)


class InputGuard:
    """The one way a node of the cell subscribes: every sample arrives serialized and is handled inside
    a guard. Whatever the handler cannot use (undecodable bytes, wrong sizes, non-finite values, a state
    the model cannot evaluate: any exception it raises) is refused, counted per (topic, reason), logged at
    most once per ``log_period_s`` per topic and reason, and reported on ``diagnostics``; the node goes
    on. The exception stops the handler before it publishes, so a refused sample never produces an
    output. Handling a refusal costs a dictionary update, so a flood of bad samples cannot stall a loop.
    """

    def __init__(self, node: Node, report_period_s: float = 1.0, log_period_s: float = 1.0):
        self.node = node
        self.refusals: dict[tuple[str, str], int] = {}
        self.last_refusal = ""
        self.log_period_s = log_period_s
        self._logged_at: dict[tuple[str, str], float] = {}
        self._reported = 0
        self._pub = node.create_publisher(DiagnosticArray, layout.DIAGNOSTICS, qos.STREAM)
        node.create_timer(report_period_s, self.report)

    @property
    def refused(self) -> int:
        """Samples refused so far, all topics and reasons."""
        return sum(self.refusals.values())

    def subscribe(self, msg_type, topic: str, handle: Callable[[bytes], None],
                  qos_profile, on_matched: Callable[[int], None] | None = None) -> Subscription | BusSubscription:
        """A raw subscription whose callback runs ``handle(cdr_bytes)`` under the guard; on the context's
        intra-process bus (fivebar_msgs_py.intra_process) when it carries ``topic``; ``on_matched`` as
        :func:`subscribe_serialized`."""
        def callback(data: bytes) -> None:
            try:
                handle(data)
            except Exception as exc:  # noqa: BLE001 - any input must not kill the node: refuse and count it
                self.refuse(topic, exc)
        return subscribe_serialized(self.node, msg_type, topic, callback, qos_profile, on_matched)

    def intra_process(self, topic: str) -> bool:
        """Whether this node takes ``topic`` from the intra-process bus (not from DDS)."""
        return bus_for(self.node.context, topic) is not None

    def refuse(self, topic: str, exc: Exception) -> None:
        """Count one refused sample of ``topic``; log it unless that (topic, reason) was logged lately."""
        key = (topic, refusal_reason(exc))
        self.refusals[key] = self.refusals.get(key, 0) + 1
        self.last_refusal = f"{topic}: {exc}"
        now = time.monotonic()
        if now - self._logged_at.get(key, -math.inf) >= self.log_period_s:
            self._logged_at[key] = now
            text = f"{topic} sample refused ({key[1]}, {self.refusals[key]} so far): {exc}"
            # an exception that is no input check (AttributeError, TypeError, ...) may be a bug: say so louder
            if isinstance(exc, (ValueError, ArithmeticError)) or key[1] == "undecodable":
                self.node.get_logger().warning(text)
            else:
                self.node.get_logger().error(text)

    def status(self) -> DiagnosticStatus:
        """'<node> inputs': OK, or WARN with the refusal counts as ``refused/<topic>/<reason>`` values."""
        total = self.refused
        status = DiagnosticStatus(name=f"{self.node.get_name()} inputs", hardware_id="fivebar")
        status.level = DiagnosticStatus.WARN if total else DiagnosticStatus.OK
        status.message = f"{total} samples refused" if total else "no sample refused"
        status.values = [KeyValue(key=f"refused/{t}/{r}", value=str(n)) for (t, r), n in self.refusals.items()]
        if total:
            status.values.append(KeyValue(key="last_refusal", value=self.last_refusal[:500]))
        return status

    def report(self) -> None:
        """Publish the counts on ``diagnostics`` when they changed since the last report."""
        total = self.refused
        if total != self._reported and self.node.context.ok():
            self._reported = total
            self._pub.publish(DiagnosticArray(status=[self.status()]))


class Output:
    """The one way a node of the cell publishes a per-period topic: serialized samples (fivebar_msgs_py.wire)
    on DDS, and to the subscribers of the same process over the context's intra-process bus when it
    carries ``topic`` (fivebar_msgs_py.intra_process)."""

    def __init__(self, node: Node, msg_type, topic: str, qos_profile):
        self.publisher = node.create_publisher(msg_type, topic, qos_profile)
        self.topic_name = self.publisher.topic_name
        self._bus = bus_for(node.context, topic)
        if self._bus is not None:
            self._bus.advertise(self.topic_name, node.get_name())

    def publish(self, data: bytes) -> None:
        if self._bus is not None:
            self._bus.publish(self.topic_name, data, self.publisher)    # DDS after the in-process chain
        else:
            self.publisher.publish(data)

    def get_subscription_count(self) -> int:
        """Subscribers on DDS and, with a bus, in this process."""
        local = self._bus.subscriber_count(self.topic_name) if self._bus is not None else 0
        return self.publisher.get_subscription_count() + local


def subscriber_names(node: Node, topic: str) -> list[str]:
    """The nodes subscribed to ``topic`` (a relative name of layout): the graph's (DDS) and, when the
    context's intra-process bus carries it, the bus's (those the graph does not list)."""
    names = [i.node_name for i in node.get_subscriptions_info_by_topic(topic)]
    bus = bus_for(node.context, topic)
    if bus is not None:
        names += bus.subscriber_names(node.resolve_topic_name(topic))
    return names


class StopRequest:
    """While active, SIGINT and SIGTERM only record that a stop was asked for (any number of times):
    the spin loop ends at its next turn and the nodes are destroyed in the normal flow, so no
    KeyboardInterrupt can abort a callback inside the executor or a bag's finish. Restores the
    previous handlers on exit, or with ``then_ignore`` (a process's main that is about to exit) ignores
    both signals from then on. Only the main thread can own signal handlers; elsewhere it is inert."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, then_ignore: bool = False):
        self.signals: list[int] = []
        self.then_ignore = then_ignore
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return bool(self.signals)

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._previous[s] = signal.signal(s, self._on_signal)
        return self

    def _on_signal(self, signum, frame) -> None:
        self.signals.append(signum)

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, signal.SIG_IGN if self.then_ignore else handler)
        self._previous.clear()

    def describe(self) -> str:
        return ", ".join(signal.Signals(s).name for s in self.signals)


#: ros2_control's convention: every node's scheduling, applied by run_nodes before rclpy.init (realtime.py).
REALTIME_PARAMETERS = (
    ParameterSpec("realtime_priority", 0, f"SCHED_FIFO priority of the node's process (1..{MAX_PRIORITY}; "
                  "0: normal scheduling), set before rclpy starts", minimum=0, maximum=MAX_PRIORITY, read_only=True),
    ParameterSpec("realtime_lock_memory", False, "lock the process's memory (mlockall)", read_only=True),
    ParameterSpec("realtime_cpus", "", "CPU set of the process, e.g. '1' or '0-1' ('' = all)", read_only=True),
)


def make_executor(kind: str = "events", context=None):
    """EventsExecutor (fast; spin only with spin_once(timeout)) or SingleThreadedExecutor."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor must be one of {EXECUTORS}, got {kind!r}")


def clocked_nodes(executor) -> list:
    """The executor's nodes that keep a clock of their own: ``next_wakeup_ns()`` (time.monotonic_ns of
    the next wake-up, None for none) and ``wake(now_ns)``, called by :func:`spin_until` (the real-time
    plant)."""
    return [n for n in executor.get_nodes() if callable(getattr(n, "next_wakeup_ns", None))]


def _wake_due(clocked, now_ns: int) -> int | None:
    """Wake every clocked node that is due at ``now_ns``; the earliest next wake-up [ns] (None: none)."""
    earliest = None
    for node in clocked:
        t = node.next_wakeup_ns()
        if t is not None and t <= now_ns:
            node.wake(now_ns)
            t = node.next_wakeup_ns()
        if t is not None and (earliest is None or t < earliest):
            earliest = t
    return earliest


def spin_until(executor, context, done: Callable[[], bool] = lambda: False, timeout_s: float = 0.05,
               clocked: list | None = None) -> None:
    """spin_once in a loop until ``done()`` or the context shuts down (SIGINT/SIGTERM). The loop wakes
    the ``clocked`` nodes (default: :func:`clocked_nodes` of the executor) at their next wake-up: its
    wait for the executor's next event ends there. With an intra-process bus on ``context``, its queued
    samples are delivered between executor callbacks (the executor is not kept waiting while samples
    are queued)."""
    bus = bus_of(context)
    clocked = clocked_nodes(executor) if clocked is None else clocked
    earliest = None
    while context.ok() and not done():
        if clocked:
            earliest = _wake_due(clocked, time.monotonic_ns())
        if bus is not None:
            bus.deliver()           # what the wake published (the chain runs here)
        wait_s = timeout_s if earliest is None else min(timeout_s, max(earliest - time.monotonic_ns(), 0) * 1e-9)
        executor.spin_once(timeout_sec=0.0 if bus is not None and bus.pending else wait_s)
        if bus is not None:
            bus.deliver()


def record_participant(node: Node) -> None:
    """Record the process's DDS participant (its GUID prefix, from the node's own endpoints) for the
    supervisor that started it, which announces it gone if the process dies (fivebar_msgs_py.dds.dispose).
    Nothing when no supervisor asked (:data:`RECORDS_VARIABLE` unset); a warning when it cannot be done."""
    if not os.environ.get(RECORDS_VARIABLE):
        return
    gids = [info.endpoint_gid for topic in ("/parameter_events", "/rosout")
            for info in node.get_publishers_info_by_topic(topic)
            if info.node_name == node.get_name() and info.node_namespace == node.get_namespace()]
    prefix = guid_prefix_of(gids)
    try:
        if prefix is None:
            raise OSError("the node has no endpoint of its own in the graph")
        write_participant_record(prefix)
    except OSError as exc:
        print(f"{node.get_name()}: cannot record its DDS participant for the cell ({exc}); if this process "
              "is killed its peers keep it for the participant lease", file=sys.stderr)


def run_nodes(factories: Iterable[Callable[[], Node]], args: list[str] | None = None,
              executor: str = "events", until: Callable[[list[Node]], bool] | None = None) -> int:
    """Console-script main: init, build the nodes, spin until SIGINT/SIGTERM (once or twice, to the
    process or its group) or ``until(nodes)``, destroy the nodes, shut down. Returns an exit code:
    0 after a signal or ``until``, 2 for a refused parameter. It is the process's main: signals are
    ignored after it, while the process exits. The real-time scheduling
    (:data:`REALTIME_PARAMETERS`, read from the command line) is set before rclpy creates a thread."""
    factories = list(factories)
    try:
        apply_scheduling(request_from_ros_args(args, getattr(factories[0], "node_name", None) or None))
    except SchedulingError as exc:
        print(exc, file=sys.stderr)
        return 2
    with StopRequest(then_ignore=True) as stop:
        if cell_gone():         # the cell's SIGTERM (PR_SET_PDEATHSIG) came while signals were ignored
            print("the cell that started this node is gone: not starting", file=sys.stderr)
            return 0
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        context = rclpy.get_default_context()
        nodes = []
        try:
            nodes = [f() for f in factories]
            record_participant(nodes[0])        # every node of a process shares its participant
            for n in nodes:
                declare_parameters(n, [s for s in REALTIME_PARAMETERS if not n.has_parameter(s.name)])
            ex = make_executor(executor, context)
            for n in nodes:
                ex.add_node(n)
            spin_until(ex, context, lambda: stop.requested or (until is not None and until(nodes)))
            return 0
        except ParameterRefused as exc:
            print(exc, file=sys.stderr)
            return 2
        except ExternalShutdownException:
            return 0
        finally:
            for n in nodes:
                n.destroy_node()
            rclpy.try_shutdown()
