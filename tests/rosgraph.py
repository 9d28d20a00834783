"""Helpers for tests that spin real nodes in-process on a private rclpy Context."""
from __future__ import annotations

import contextlib
import time

import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from fivebar_msgs_py.node_tools import make_executor, spin_until


class Graph:
    """A private context + EventsExecutor; nodes added with `add`, spun with `spin_for` / `spin_until`."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context, args=[])
        self.executor = make_executor("events", self.context)
        self.nodes = []

    def add(self, cls, **parameters):
        node = cls(context=self.context, parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()])
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def node(self, name: str):
        node = rclpy.create_node(name, context=self.context)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def spin_until(self, done, timeout_s: float) -> bool:
        t_end = time.monotonic() + timeout_s
        spin_until(self.executor, self.context, lambda: done() or time.monotonic() > t_end, timeout_s=0.005)
        return done()

    def spin_for(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        spin_until(self.executor, self.context, lambda: time.monotonic() > t_end, timeout_s=0.005)

    def close(self) -> None:
        for n in self.nodes:
            with contextlib.suppress(Exception):
                self.executor.remove_node(n)
            n.destroy_node()
        rclpy.try_shutdown(context=self.context)


@contextlib.contextmanager
def graph():
    g = Graph()
    try:
        yield g
    finally:
        g.close()
