"""Property-based fuzzing of every node's input path: any bytes on any topic a node takes are decoded,
checked and used, or refused and counted (InputGuard); no exception escapes a callback, and a refused
sample produces no output. The callbacks are called directly (no graph), what the nodes publish is
captured, and the core path is reached with well-formed samples carrying fuzzed values."""
from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fivebar_msgs_py import layout, wire

from fivebar_control.cell import NODES

FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, -0.0, 1e-300, 1e300, math.pi, -math.pi]))
STAMPS = st.integers(min_value=0, max_value=2 ** 40)
FRESH_STAMPS = itertools.count(10 ** 15, 1_000_000)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))


def mutations(valid: st.SearchStrategy[bytes]) -> st.SearchStrategy[bytes]:
    """Valid payloads, their truncations and single-bit flips."""
    def cut(data_and_k):
        data, k = data_and_k
        return data[:k % (len(data) + 1)]

    def flip(data_and_k):
        data, k = data_and_k
        i = k % (8 * len(data))
        b = bytearray(data)
        b[i // 8] ^= 1 << (i % 8)
        return bytes(b)
    pairs = st.tuples(valid, st.integers(min_value=0, max_value=1 << 20))
    return st.one_of(valid, pairs.map(cut), pairs.map(flip))


JOINT_STATES = st.builds(lambda s, p, v, e: wire.encode_joint_state(s, p, v, e), STAMPS,
                         st.lists(FLOATS, min_size=5, max_size=5), st.lists(FLOATS, min_size=5, max_size=5),
                         st.lists(FLOATS, min_size=2, max_size=2))
ARRAYS = st.lists(FLOATS, min_size=0, max_size=16).map(
    lambda v: wire.encode_array(v, tuple(f"f{i}" for i in range(len(v)))))
PAYLOADS = st.one_of(st.binary(max_size=400), st.just(b"\x01\x00\x00\x00"), mutations(JOINT_STATES),
                     mutations(ARRAYS))


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """Every node of the cell in one private context, with what they publish captured."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.publisher import Publisher

    published: list[tuple[str, object]] = []
    original = Publisher.publish
    Publisher.publish = lambda self, msg: published.append((self.topic_name.lstrip("/"), msg))
    context = Context()
    rclpy.init(context=context, args=[])
    overrides = {"recorder": {"path": str(tmp_path_factory.mktemp("fuzz") / "fuzz.mcap")},
                 "plant": {"start_delay_s": 0.0}}
    nodes = {}
    try:
        for name, (module, cls, _) in NODES.items():
            params = [Parameter(k, value=v) for k, v in overrides.get(name, {}).items()]
            nodes[name] = getattr(__import__(module, fromlist=[cls]), cls)(context=context,
                                                                            parameter_overrides=params)
        yield nodes, published
    finally:
        Publisher.publish = original
        for n in nodes.values():
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def callbacks(node) -> dict[str, object]:
    return {s.topic_name.lstrip("/"): s.callback for s in node.subscriptions}


def check_outputs(published, torque_limit) -> None:
    """What a node sent after fuzzed input: commands finite and inside the limit, states finite."""
    for topic, msg in published:
        if topic == layout.COMMAND:
            tau = wire.decode_array(msg)[:2]
            assert all(math.isfinite(t) for t in tau), tau
        elif topic == layout.JOINT_STATES:
            _, position, velocity, effort = wire.decode_joint_state(msg)
            assert all(map(math.isfinite, (*position, *velocity, *effort)))
            assert abs(effort[0]) <= torque_limit[0] + 1e-12 and abs(effort[1]) <= torque_limit[1] + 1e-12


@pytest.mark.parametrize("name", list(NODES))
@SETTINGS
@given(payloads=st.lists(st.tuples(st.integers(min_value=0, max_value=1 << 10), PAYLOADS), min_size=1,
                         max_size=8))
def test_fuzz_any_bytes_on_any_topic_are_refused_or_used(graph, name, payloads):
    nodes, published = graph
    node = nodes[name]
    subs = callbacks(node)
    topics = sorted(subs)
    published.clear()
    for k, data in payloads:
        subs[topics[k % len(topics)]](data)         # raises nothing, whatever the bytes
    check_outputs(published, nodes["plant"].params.torque_limit_Nm)


@pytest.mark.parametrize("name", ["ctc_controller", "vc_controller", "supervisor", "trajectory_generator"])
@SETTINGS
@given(position=st.lists(FLOATS, min_size=5, max_size=5),
       velocity=st.lists(FLOATS, min_size=5, max_size=5), desired=st.lists(FLOATS, min_size=10, max_size=10),
       candidates=st.lists(FLOATS, min_size=4, max_size=4))
def test_fuzz_core_path_never_answers_a_refused_sample(graph, name, position, velocity, desired, candidates):
    """Well-formed samples with fuzzed values reach the laws; an output exists only for a sample that was
    accepted, answers its stamp and (the supervisor's command) is finite."""
    nodes, published = graph
    node = nodes[name]
    subs = callbacks(node)
    published.clear()
    before = node.inputs.refused
    stamp = next(FRESH_STAMPS)   # a stamp of its own: parts left over from an earlier example never join
    inputs = {layout.JOINT_STATES: wire.encode_joint_state(stamp, position, velocity, (0.0, 0.0)),
              layout.DESIRED_MOTION: wire.encode_array((*desired, 0, stamp), layout.DESIRED_FIELDS),
              layout.CTC_COMMAND: wire.encode_command(candidates[:2], stamp),
              layout.VC_COMMAND: wire.encode_command(candidates[2:], stamp)}
    for topic in (layout.DESIRED_MOTION, layout.CTC_COMMAND, layout.VC_COMMAND, layout.JOINT_STATES):
        if topic in subs:
            subs[topic](inputs[topic])
    refused = node.inputs.refused - before
    sample_values = (*position, *velocity)
    if not all(map(math.isfinite, sample_values)):
        assert refused >= 1 and not published      # a non-finite state is refused and answered by nothing
    for topic, msg in published:
        if topic == layout.PLANNED_PATH:
            continue
        values = wire.decode_array(msg)
        if topic == layout.DESIRED_MOTION:      # for the sample, or announced for the next one on its grid
            ahead = int(values[-1]) - stamp
            assert ahead == 0 or 0.5 * node.period_ns <= ahead <= 1.5 * node.period_ns, (topic, values)
        else:
            assert int(values[-1]) == stamp, (topic, values)
        if topic == layout.COMMAND:
            assert all(map(math.isfinite, values[:2])), values


def test_fuzz_refusals_are_counted_per_reason_and_reported(graph):
    nodes, published = graph
    node = nodes["ctc_controller"]
    subs = callbacks(node)
    published.clear()
    bad = {"undecodable": b"\x01\x00\x00\x00",
           "non_finite": wire.encode_joint_state(0, [math.nan] * 5, [0.0] * 5, (0.0, 0.0)),
           "size": wire.encode_array([0.0] * 3, ("a", "b", "c"))}
    counts = dict(node.inputs.refusals)
    subs[layout.JOINT_STATES](bad["undecodable"])
    subs[layout.JOINT_STATES](bad["non_finite"])
    subs[layout.DESIRED_MOTION](bad["size"])
    new = {k: v - counts.get(k, 0) for k, v in node.inputs.refusals.items() if v != counts.get(k, 0)}
    assert new == {(layout.JOINT_STATES, "undecodable"): 1, (layout.JOINT_STATES, "non_finite"): 1,
                   (layout.DESIRED_MOTION, "size"): 1}
    node.inputs.report()
    (topic, diag), = [(t, m) for t, m in published if t == layout.DIAGNOSTICS]
    status, = diag.status
    values = {kv.key: kv.value for kv in status.values}
    assert status.name == "ctc_controller inputs" and status.level == status.WARN
    assert int(values[f"refused/{layout.JOINT_STATES}/undecodable"]) >= 1
    assert not [t for t, _ in published if t == layout.CTC_COMMAND]
