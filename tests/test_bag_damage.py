"""Damaged bags: a corpus of mutations made here (bit flips in every record kind, cuts, appended
bytes, swapped records) through all five bag commands. Never a traceback; a chunk that fails its CRC
or does not decompress is reported and its messages are never used."""
import struct

import numpy as np
import pytest

from bag_synthetic import write_record_bag
from fivebar_control.bag import analyze as analyze_module
from fivebar_control.bag import cli
from fivebar_control.bag import figures as figures_module
from fivebar_control.bag.mcapio import OP_CHUNK, OP_FOOTER
from fivebar_control.bag.reader import BagError, read_bag
from fivebar_control.headless import simulate
from fivebar_control.scenario import scenario_from_mapping

SHORT = {"name": "short", "waypoints": [[0.0, 0.15], [0.0, 0.035]], "segment_duration_s": 0.3,
         "controller": "multi", "hold_s": 0.02}
FIELDS = {"/joint_states": ("stamp_ns", "position"), "/command": ("data",)}


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, length) of every top-level record up to the footer."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, ln = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos, ln))
        if op == OP_FOOTER:
            break
        pos += 9 + ln
    return out


def flip(data: bytes, at: int, bit: int = 0) -> bytes:
    b = bytearray(data)
    b[at] ^= 1 << bit
    return bytes(b)


def corpus(data: bytes) -> dict[str, tuple[bytes, str | None]]:
    """name -> (mutated bytes, what must be reported: 'chunk' (a chunk excluded), 'trailing', 'cut' or None)."""
    recs = records(data)
    out = {}
    chunks = [r for r in recs if r[0] == OP_CHUNK]
    for op in sorted({r[0] for r in recs}):
        _, pos, ln = next(r for r in recs if r[0] == op)
        out[f"op{op:02x}-opcode"] = (flip(data, pos, 3), None)
        out[f"op{op:02x}-length"] = (flip(data, pos + 1, 2), None)
        if ln:
            out[f"op{op:02x}-body"] = (flip(data, pos + 9 + ln // 2, 5), "chunk" if op == OP_CHUNK else None)
    _, pos, ln = chunks[-1]
    out["last-chunk-body"] = (flip(data, pos + 9 + ln // 3, 6), "chunk")
    out["last-chunk-end"] = (flip(data, pos + 9 + ln - 1, 1), "chunk")
    _, pos, ln = chunks[1]
    out["chunk-crc-field"] = (flip(data, pos + 9 + 24, 0), "chunk")
    for fraction in (0.3, 0.77, 0.999):
        out[f"cut-{fraction}"] = (data[:int(len(data) * fraction)], "cut")
    out["appended"] = (data + b"\x00garbage after the end\xff" * 3, "trailing")
    out["appended-magic"] = (data + data[:8], "trailing")
    (_, a, la), (_, b, lb) = chunks[2], chunks[3]
    out["swapped-chunks"] = (data[:a] + data[b:b + 9 + lb] + data[a:a + 9 + la] + data[b + 9 + lb:], None)
    meta = [r for r in recs if r[0] == 0x0C][0]
    _, m, lm = meta
    out["swapped-metadata-chunk"] = (data[:m] + data[a:a + 9 + la] + data[m + 9 + lm:a] + data[m:m + 9 + lm]
                                     + data[a + 9 + la:], None)
    return out


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    d = tmp_path_factory.mktemp("damage")
    sc = scenario_from_mapping(SHORT)
    rec, _ = simulate(sc)
    path = d / "original.mcap"
    write_record_bag(path, rec, sc, chunk_size=16 * 1024)
    bag = read_bag(path)
    return d, path, {t: {f: bag.topics[t].fields[f] for f in fs} for t, fs in FIELDS.items()}


def _assert_values_never_changed(bag, reference) -> None:
    """Every row read is a row of the original bag (same stamp, same values)."""
    js = bag.topics.get("/joint_states")
    if js is None or "stamp_ns" not in js.fields:
        return
    ref = reference["/joint_states"]
    idx = np.searchsorted(ref["stamp_ns"], js.fields["stamp_ns"])
    assert np.all(idx < ref["stamp_ns"].size)
    np.testing.assert_array_equal(ref["stamp_ns"][idx], js.fields["stamp_ns"])
    np.testing.assert_array_equal(ref["position"][idx], js.fields["position"])
    cmd = bag.topics.get("/command")
    if cmd is not None and "data" in cmd.fields and cmd.fields["data"].size:
        rows = {r.tobytes() for r in reference["/command"]["data"]}
        assert all(r.tobytes() in rows for r in cmd.fields["data"])


def test_a_complete_bag_has_no_damage(original):
    _, path, _ = original
    r = read_bag(path).report
    assert r.complete and not r.damaged and r.problems() == []


def _content(bag) -> str:
    """What the figures of a bag are drawn from: every topic's messages (times, values, rejects) and the
    metadata records."""
    return repr([bag.metadata] + [(t, v.count, v.rejected, v.log_time.tobytes(), v.info,
                                   [(f, np.asarray(a).tobytes()) for f, a in sorted(v.fields.items())],
                                   [repr(m) for m in v.messages]) for t, v in sorted(bag.topics.items())])


def _figure_closed_unsaved(fig, out, name: str) -> str:
    """figures._save without the layout and the raster (which dominate compare's time): the figure was
    built from the bags' arrays all the same."""
    figures_module._plt().close(fig)
    return name


def test_every_mutation_is_reported_or_harmless_never_a_traceback(original, capsys, monkeypatch):
    d, path, reference = original
    data = path.read_bytes()
    mutations = corpus(data)
    assert len(mutations) > 40
    reported = {"chunk": 0, "trailing": 0, "cut": 0}
    saved_content = set()      # a bag read to the same messages as one already drawn draws the same figures
    for name, (mutated, expect) in mutations.items():
        bad = d / f"{name}.mcap"
        bad.write_bytes(mutated)
        try:
            content = _content(read_bag(bad))
        except BagError:
            content = None
        with monkeypatch.context() as m:
            if content in saved_content:      # the same figures as a bag drawn before: not drawn again
                m.setattr(analyze_module, "figures", lambda *args: [])
                m.setattr(analyze_module, "_save", _figure_closed_unsaved)
            saved_content.add(content)
            capsys.readouterr()
            codes = [cli.main(["bag", "info", str(bad)]),
                     cli.main(["analyze", str(bad), "--out", str(d / f"{name}_a")]),
                     cli.main(["compare", str(path), str(bad), "--out", str(d / f"{name}_c")]),
                     cli.main(["bag", "recover", str(bad), str(d / f"{name}_r.mcap")])]
        out = capsys.readouterr()
        assert set(codes) <= {0, 2}, (name, codes, out.err)
        assert "Traceback" not in out.err, (name, out.err)
        try:
            bag = read_bag(bad)
        except BagError:
            assert codes[0] == 2, name
            continue
        _assert_values_never_changed(bag, reference)
        if codes[3] == 0:                              # the recovered copy never holds a changed value
            _assert_values_never_changed(read_bag(d / f"{name}_r.mcap"), reference)
        if expect == "chunk":
            assert any(x.record == "chunk" for x in bag.report.damage), name
            assert "DAMAGED" in out.out and "dropped: chunk" in out.out, (name, out.out)
            if codes[1] == 0:
                assert "damaged: chunk" in out.err and "Bag damaged" in (d / f"{name}_a" / "report.md").read_text()
        elif expect == "trailing":
            assert bag.report.complete and bag.report.trailing_bytes > 0, name
            assert "bytes after the closing magic" in out.out, name
        elif expect == "cut":
            assert bag.report.truncated and "TRUNCATED" in out.out, name
        if expect:
            reported[expect] += 1
    assert reported == {"chunk": 4, "trailing": 2, "cut": 3}


def test_a_chunk_with_a_bad_crc_is_excluded_and_recover_drops_it(original, tmp_path, capsys):
    _, path, reference = original
    data = path.read_bytes()
    chunks = [r for r in records(data) if r[0] == OP_CHUNK]
    _, pos, ln = chunks[2]
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(flip(data, pos + 9 + ln - 3, 4))
    bag = read_bag(bad)
    (damage,) = bag.report.damage
    assert damage.record == "chunk" and damage.offset == pos and damage.seconds > 0
    start, end = struct.unpack_from("<QQ", data, pos + 9)
    lost = (bag.topics["/joint_states"].log_time >= start) & (bag.topics["/joint_states"].log_time <= end)
    assert not lost.any()                                        # none of its messages is used
    n_js = reference["/joint_states"]["stamp_ns"].size
    assert 0 < bag.topics["/joint_states"].count < n_js
    assert cli.main(["bag", "recover", str(bad), str(tmp_path / "r.mcap")]) == 0
    assert f"dropped: chunk at byte {pos}" in capsys.readouterr().out
    again = read_bag(tmp_path / "r.mcap")
    assert again.report.complete and again.topics["/joint_states"].count == bag.topics["/joint_states"].count
    assert "chunk at byte" in again.metadata["fivebar_recovered"]["dropped"]


@pytest.mark.parametrize("name", ["chunk-crc-field", "last-chunk-body", "cut-0.77", "appended", "swapped-chunks",
                                  "op04-body", "op03-length"])
def test_replay_of_a_damaged_bag_skips_what_is_damaged(original, tmp_path, capfd, name):
    """(capfd: the EventsExecutor enables faulthandler on the real stderr.)"""
    _, path, _ = original
    mutated, expect = corpus(path.read_bytes())[name]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(mutated)
    code = cli.main(["replay", str(bad), "--rate", "1000", "--wait-subscribers-s", "0"])
    out = capfd.readouterr()
    assert code in (0, 2) and "Traceback" not in out.err, out.err
    if expect == "chunk":
        assert code == 0 and "damaged, not replayed: chunk" in out.err, out.err
    if code == 0:
        replayed = int(out.out.split("replayed ")[1].split()[0])
        assert 0 < replayed <= read_bag(path).report.messages
