"""Joining the cell's streams by stamp: each array row answers the joint_states sample it names.

Stamps inside Float64MultiArray are float64 (:func:`fivebar_msgs_py.layout.array_stamp`): exact below
2**53 ns, rounded above (wall-clock epoch stamps, ~1.8e18 ns, land on a 256 ns grid); they are matched
against float64(stamp_ns) of the joint_states, the value the publisher put in the array.
"""
from __future__ import annotations

import numpy as np

from fivebar_msgs_py import layout


def index_by_stamp(stamps: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each key, the index of the LAST message with that stamp (and a found mask)."""
    if stamps.size == 0:
        return np.zeros(keys.shape[0], dtype=np.int64), np.zeros(keys.shape[0], dtype=bool)
    order = np.argsort(stamps, kind="stable")
    s = stamps[order]
    pos = np.searchsorted(s, keys, side="right") - 1
    ok = pos >= 0
    pos = np.clip(pos, 0, None)
    ok &= s[pos] == keys
    return order[pos], ok


def hold(values: np.ndarray, found: np.ndarray, initial) -> np.ndarray:
    """Rows not found take the previous found row (``initial`` before the first one)."""
    if found.all():
        return values
    last = np.where(found, np.arange(found.shape[0]), -1)
    last = np.maximum.accumulate(last)
    out = values[np.clip(last, 0, None)].copy()
    out[last < 0] = initial
    return out


def column(data: np.ndarray, fields: tuple[str, ...], name: str) -> np.ndarray:
    """Column ``name`` of rows laid out as ``fields`` (NaN where a row is too narrow)."""
    col = layout.field_index(fields)[name]
    if data.shape[1] <= col:
        return np.full(data.shape[0], np.nan)
    return data[:, col]


def stamp_column(data: np.ndarray, fields: tuple[str, ...], name: str) -> tuple[np.ndarray, np.ndarray]:
    """A stamp column as it travels (-1 for invalid entries: never a key) and its valid mask."""
    v = column(data, fields, name)
    valid = np.isfinite(v) & (v >= 0)
    return np.where(valid, v, -1.0), valid


class Matched:
    """The rows of an array topic that answer each key stamp (the last one with that stamp wins)."""

    def __init__(self, topic, fields: tuple[str, ...], stamp_field: str, keys: np.ndarray):
        self.fields = fields
        n = keys.shape[0]
        if topic is None or topic.count == 0 or "data" not in topic.fields:
            self.rows, self.found, self.unstamped, self.log_time = None, np.zeros(n, bool), 0, np.full(n, -1)
            return
        stamps, valid = stamp_column(topic.fields["data"], fields, stamp_field)
        idx, self.found = index_by_stamp(stamps, keys)
        self.rows = topic.fields["data"][idx]
        self.unstamped = int(np.count_nonzero(~valid))
        self.log_time = np.where(self.found, topic.log_time[idx], -1)

    @property
    def missing(self) -> int:
        return int(self.found.shape[0] - np.count_nonzero(self.found))

    def values(self, names: tuple[str, ...], missing) -> np.ndarray:
        """(n, len(names)) of the matched rows; ``missing`` where no row answers the key."""
        n = self.found.shape[0]
        if self.rows is None:
            return np.full((n, len(names)), missing, dtype=float)
        out = np.stack([column(self.rows, self.fields, k) for k in names], axis=1)
        return np.where(self.found[:, None], out, missing)

    def held(self, names: tuple[str, ...], initial) -> np.ndarray:
        """As :meth:`values`, a missing row holding the previous answer (``initial`` before the first)."""
        if self.rows is None:
            return np.full((self.found.shape[0], len(names)), initial, dtype=float)
        out = np.stack([column(self.rows, self.fields, k) for k in names], axis=1)
        return hold(out, self.found, initial)
