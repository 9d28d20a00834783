"""`fivebar foxglove`: the cell's topics on Foxglove's WebSocket protocol, read back by a minimal client."""
import base64
import json
import os
import socket
import struct
import time

import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from fivebar_control.bag.definitions import message_definition
from fivebar_msgs_py import convert, layout, qos

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (requirements.txt)")
from fivebar_control.view.foxglove import FoxgloveBridge  # noqa: E402
from fivebar_msgs_py.node_tools import make_executor  # noqa: E402


class Client:
    """A WebSocket client speaking just enough of RFC 6455 for the protocol's JSON and binary frames."""

    def __init__(self, port: int, protocol: str = "foxglove.sdk.v1"):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {protocol}\r\n\r\n").encode())
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            self.buf += self.sock.recv(4096)
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        assert head.startswith(b"HTTP/1.1 101"), head

    def _take(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(65536)
            assert chunk, "server closed the connection"
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def frame(self, timeout_s: float = 5.0):
        """(opcode, payload) of the next data frame (1: text, 2: binary)."""
        self.sock.settimeout(timeout_s)
        while True:
            b0, b1 = self._take(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._take(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._take(8))[0]
            payload = self._take(n)
            if b0 & 0x0F in (1, 2):
                return b0 & 0x0F, payload

    def send_json(self, obj) -> None:
        data, mask = json.dumps(obj).encode(), os.urandom(4)
        assert len(data) < 126
        self.sock.sendall(bytes([0x81, 0x80 | len(data)]) + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def close(self):
        self.sock.sendall(bytes([0x88, 0x80]) + os.urandom(4))        # a close frame, then the socket
        self.sock.close()


def test_bridge_advertises_the_contract_and_forwards_cdr_unchanged(ctx):
    bridge = FoxgloveBridge(context=ctx, parameter_overrides=[Parameter("port", value=0)])
    peer = rclpy.create_node("bridge_peer", context=ctx)
    pub = peer.create_publisher(JointState, layout.JOINT_STATES, qos.STREAM)
    ex = make_executor("single", ctx)
    ex.add_node(bridge)
    ex.add_node(peer)
    client = Client(bridge.server.port)
    try:
        channels = {}
        while len(channels) < len(layout.ALL_MESSAGE_TYPES):
            kind, payload = client.frame()
            msg = json.loads(payload) if kind == 1 else {}
            if msg.get("op") == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        assert set(channels) == {"/" + t.lstrip("/") for t in layout.ALL_MESSAGE_TYPES}
        for topic, c in channels.items():
            type_name = layout.ALL_MESSAGE_TYPES[topic.lstrip("/") if topic != layout.CLOCK else topic]
            assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == ("cdr", type_name, "ros2msg")
            assert c["schema"] == message_definition(type_name)
        client.send_json({"op": "subscribe",
                          "subscriptions": [{"id": 7, "channelId": channels["/joint_states"]["id"]}]})
        msg = convert.joint_state_msg(42_000_000, [0.1, 0.2, 0.3, 0.4, 0.5], [0.0] * 5, [0.01, 0.02, 0, 0, 0])
        end = time.monotonic() + 10.0
        while bridge.forwarded["/joint_states"] < 3 and time.monotonic() < end:   # the subscription
            pub.publish(msg)                                                        # reaches the server
            for _ in range(20):                                                     # asynchronously
                ex.spin_once(timeout_sec=0.01)
        assert bridge.forwarded["/joint_states"] >= 3
        kind, payload = client.frame()
        assert kind == 2 and payload[0] == 0x01                       # binary "message data"
        subscription, log_time = struct.unpack_from("<IQ", payload, 1)
        assert subscription == 7 and abs(log_time - time.time_ns()) < 60e9
        got = deserialize_message(payload[13:], JointState)            # the CDR of the graph (its padding
        assert len(payload) - 13 == len(serialize_message(msg))       # bytes are the publisher's)
        assert (convert.time_to_ns(got.header.stamp), list(got.name), list(got.position), list(got.effort)) == (
            42_000_000, list(msg.name), list(msg.position), list(msg.effort))
    finally:
        client.close()
        bridge.destroy_node()
        peer.destroy_node()
