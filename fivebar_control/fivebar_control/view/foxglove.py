"""`fivebar foxglove`: the cell's topics served live to Foxglove over its WebSocket protocol (foxglove-sdk).

Every topic of the contract (fivebar_msgs_py.layout.ALL_MESSAGE_TYPES, the estimator's too, in the node's
namespace) is subscribed raw and forwarded unchanged: CDR bytes with the ``ros2msg`` definition that rosbag2 writes
into bags (:func:`..bag.definitions.message_definition`), so Foxglove decodes the live cell exactly as
it decodes the cell's bags and docs/foxglove/fivebar-cell.json works on both. Log time = receive time
(wall clock). Nothing is published into the graph, and the bridge is no part of the control path.

Parameters: ``host`` (default 127.0.0.1: the cell keeps its traffic on this machine; forward the port
to look from elsewhere) and ``port`` (default 8765; 0 = any free port, see ``bridge.server.port``).
"""
from __future__ import annotations

import time

from rclpy.node import Node

from fivebar_msgs_py import layout, qos
from fivebar_msgs_py.node_tools import ParameterRefused, ParameterSpec, declare_parameters, run_nodes

from ..bag.definitions import message_class, message_definition

PARAMETERS = (
    ParameterSpec("host", "127.0.0.1", "address the WebSocket server binds", read_only=True),
    ParameterSpec("port", 8765, "TCP port of the WebSocket server (0: any free port)", minimum=0, maximum=65535,
                  read_only=True),
)


class FoxgloveBridge(Node):
    """One foxglove channel per topic of the cell; ``forwarded`` counts the messages per topic."""

    def __init__(self, **kwargs):
        super().__init__("foxglove_bridge", **kwargs)
        import foxglove
        values = declare_parameters(self, PARAMETERS)
        self._fox = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="fivebar-cell", host=values["host"], port=values["port"],
                                                context=self._fox)
        except (RuntimeError, ValueError, OSError) as exc:
            raise ParameterRefused(f"foxglove_bridge: cannot serve on {values['host']}:{values['port']}: {exc}") from None
        self.forwarded: dict[str, int] = {}
        for rel, type_name in layout.ALL_MESSAGE_TYPES.items():
            profile = qos.RECORDER_LATCHED if rel == layout.PLANNED_PATH else qos.RECORDER
            topic = self.resolve_topic_name(rel)
            channel = foxglove.Channel(topic, message_encoding="cdr", context=self._fox,
                                       schema=foxglove.Schema(name=type_name, encoding="ros2msg",
                                                              data=message_definition(type_name).encode()))
            self.forwarded[topic] = 0
            self.create_subscription(message_class(type_name), topic, self._forward(topic, channel), profile, raw=True)
        self.get_logger().info(f"serving {len(self.forwarded)} topics to Foxglove on "
                               f"ws://{values['host']}:{self.server.port}")

    def _forward(self, topic: str, channel):
        counts = self.forwarded

        def on_message(data: bytes) -> None:
            channel.log(data, log_time=time.time_ns())
            counts[topic] += 1
        return on_message

    def destroy_node(self):
        self.server.stop()
        return super().destroy_node()


def main(args=None) -> int:
    return run_nodes([FoxgloveBridge], args)
