"""The Foxglove bridge over real DDS and a real WebSocket: a sim, the bridge, protocol clients.

The clients speak Foxglove's WebSocket protocol as the app does (foxglove-sdk 0.30 accepts the
subprotocols `foxglove.sdk.v1` and `foxglove.sdk.v1.1` only; the older name
`foxglove.websocket.v1` gets HTTP 400; the v1 messages are the same): read `serverInfo` and
`advertise`, `subscribe`, and decode the binary message frames (opcode 1, subscription id u32,
log time u64, CDR payload) with the schema the channel advertised (parsed by rosbags, not taken
from the ROS wheels), cross-checked with rclpy's own deserialiser. One client drops its TCP
connection in the middle of a frame; the next one must still get data, and a late subscriber
must still get the latched Sigma.
"""

import asyncio
import base64
import json
import os
import re
import socket
import struct
from pathlib import Path

import pytest
import rclpy
from ports import free_port
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray, String

from dart_bringup.foxglove import CONTRACT, ros2msg_schema
from dart_bringup.launch import NodeProcess
from dart_interface import names, qos

websockets = pytest.importorskip("websockets.asyncio.client")
InvalidStatus = pytest.importorskip("websockets.exceptions").InvalidStatus

pytestmark = pytest.mark.graph

LAYOUT = Path(__file__).parents[1] / "docs/foxglove/dart_session_layout.json"
SUBPROTOCOL = "foxglove.sdk.v1"
SIM = {"lockstep": False, "image_width": 32, "image_height": 32, "control_rate_hz": 10.0,
       "horizon": 100000}  # fmt: skip
EXTRA = "dart_test/extra"  # outside the contract: bridged once the graph shows its type
SIGMA = [0.01, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.03]


def frame(data: bytes) -> tuple[int, int, bytes]:
    """(subscription id, log time, payload) of a message data frame."""
    assert data[0] == 1, f"opcode {data[0]}"
    sub_id, log_time = struct.unpack_from("<IQ", data, 1)
    return sub_id, log_time, data[13:]


def decoder(channel: dict):
    """Decode CDR payloads of `channel` with the ros2msg schema it advertised (rosbags)."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(channel["schema"], channel["schemaName"]))
    return lambda payload: store.deserialize_cdr(payload, channel["schemaName"])


async def handshake(ws, want: set[str]) -> tuple[dict, dict[str, dict]]:
    """serverInfo, then advertised channels by topic until those of `want` are there."""
    info = json.loads(await ws.recv())
    assert info["op"] == "serverInfo", info
    channels = {}
    while not want <= set(channels):
        message = json.loads(await ws.recv())
        if message["op"] == "advertise":
            channels.update({c["topic"]: c for c in message["channels"]})
    return info, channels


async def receive(ws, wanted: dict[int, int]) -> dict[int, list[bytes]]:
    """Payloads per subscription id until each has `wanted[id]` of them."""
    got = {sub: [] for sub in wanted}
    while any(len(got[s]) < n for s, n in wanted.items()):
        data = await ws.recv()
        if isinstance(data, bytes) and data[0] == 1:
            sub_id, _, payload = frame(data)
            got.setdefault(sub_id, []).append(payload)
    return got


async def client(port: int, topics: dict[int, str], counts: dict[int, int]):
    """Connect, subscribe subscription id -> topic, collect `counts` payloads per id."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                                  max_size=None) as ws:  # fmt: skip
        assert ws.subprotocol == SUBPROTOCOL
        want = {names.resolve(t) for t in [*CONTRACT, EXTRA]}
        info, channels = await asyncio.wait_for(handshake(ws, want), 60)
        subs = [{"id": sub, "channelId": channels[t]["id"]} for sub, t in topics.items()]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        return info, channels, await asyncio.wait_for(receive(ws, counts), 60)


async def refused_status(port: int, subprotocol: str) -> int:
    """The HTTP status of a handshake that offers only `subprotocol`."""
    with pytest.raises(InvalidStatus) as refused:
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[subprotocol]):
            pass
    return refused.value.response.status_code


def _recv_exact(sock, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        assert chunk, "server closed the connection"
        data += chunk
    return data


def drop_mid_frame(port: int, channel_id: int) -> int:
    """A raw client: handshake, subscribe, read the first bytes of a binary frame, then reset
    the connection (RST) with the rest of the frame unread. Returns that frame's length."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                 f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                 f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n"
                 .encode())  # fmt: skip
    head = b""
    while b"\r\n\r\n" not in head:
        head += _recv_exact(sock, 1)
    assert head.startswith(b"HTTP/1.1 101"), head
    body = json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel_id}]})
    mask, payload = os.urandom(4), body.encode()
    assert len(payload) < 126
    masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    sock.sendall(bytes([0x81, 0x80 | len(payload)]) + mask + masked)
    while True:
        first, second = _recv_exact(sock, 2)
        length = second & 0x7F
        if length == 126:
            length = struct.unpack(">H", _recv_exact(sock, 2))[0]
        elif length == 127:
            length = struct.unpack(">Q", _recv_exact(sock, 8))[0]
        if first & 0x0F == 0x2:  # binary: a message data frame; stop inside it
            assert _recv_exact(sock, 13)[0] == 1
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            sock.close()
            return length
        _recv_exact(sock, length)  # serverInfo, advertise, ...


def test_bridge_serves_the_contract_to_foxglove_clients(domain, ros_context, tmp_path):
    port = free_port()
    node = rclpy.create_node("sigma_pub", context=ros_context)
    sigma_pub = node.create_publisher(Float64MultiArray, names.SIGMA, qos.LATCHED_QOS)
    sigma_pub.publish(Float64MultiArray(data=SIGMA))
    extra_pub = node.create_publisher(String, EXTRA, qos.LATCHED_QOS)
    extra_pub.publish(String(data="hello foxglove"))
    sim = NodeProcess("hsr_sim", "sim", SIM, domain=domain, log_dir=tmp_path)
    bridge = NodeProcess("dart_bringup", "foxglove", {"port": port, "topics": [*CONTRACT, EXTRA]},
                         domain=domain, log_dir=tmp_path)  # fmt: skip
    try:
        assert bridge.wait_for_log(f"on ws://127.0.0.1:{port}", 60), bridge.log()
        image, sigma = names.resolve(names.IMAGE), names.resolve(names.SIGMA)
        extra = names.resolve(EXTRA)
        info, channels, got = asyncio.run(
            client(port, {1: image, 2: sigma, 5: extra}, {1: 3, 2: 1, 5: 1})
        )

        # Every contract topic is a ROS 2 channel: CDR with its ros2msg schema.
        for topic, (type_name, _) in CONTRACT.items():
            channel = channels[names.resolve(topic)]
            assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
            assert channel["schemaName"] == type_name
            assert channel["schema"] == ros2msg_schema(type_name)
        assert "MSG: std_msgs/Header" in channels[image]["schema"]
        assert info["name"] == "dart_teleop /foxglove"

        # The images decode with the advertised schema (rosbags), as with rclpy's own types.
        decode = decoder(channels[image])
        for payload in got[1]:
            msg = decode(payload)
            assert (msg.width, msg.height, msg.encoding, msg.step) == (32, 32, "rgb8", 96)
            assert len(msg.data) == 32 * 32 * 3
            ros = deserialize_message(payload, Image)
            assert (ros.width, ros.height, bytes(ros.data)) == (32, 32, msg.data.tobytes())
        stamps = [decode(p).header.stamp for p in got[1]]
        assert len({(s.sec, s.nanosec) for s in stamps}) == 3  # three distinct frames
        assert list(decoder(channels[sigma])(got[2][0]).data) == SIGMA
        # A name outside the contract: its type (and latching) from the graph.
        assert channels[extra]["schemaName"] == "std_msgs/msg/String"
        assert decoder(channels[extra])(got[5][0]).data == "hello foxglove"

        # The pre-SDK name of the subprotocol is refused by this server (see the docstring).
        assert asyncio.run(refused_status(port, "foxglove.websocket.v1")) == 400

        # A client that resets its connection in the middle of an image frame ...
        length = drop_mid_frame(port, channels[image]["id"])
        assert length == 13 + len(got[1][0])
        # ... does not stop the next one: it gets images and (latched, sent again on its
        # subscribe) the Sigma published before either client came.
        _, _, again = asyncio.run(client(port, {3: image, 4: sigma}, {3: 2, 4: 1}))
        assert list(decoder(channels[sigma])(again[4][0]).data) == SIGMA
        assert decoder(channels[image])(again[3][-1]).width == 32

        # A second bridge on the same port is refused, naming the field.
        (tmp_path / "clash").mkdir()
        clash = NodeProcess("dart_bringup", "foxglove", {"port": port}, domain=domain,
                            log_dir=tmp_path / "clash")  # fmt: skip
        assert clash.process.wait(60) == 2
        assert f"address/port: cannot listen on 127.0.0.1:{port}" in clash.log()
        assert "Address already in use" in clash.log()
        assert bridge.alive() and sim.alive()
    finally:
        codes = [bridge.stop(), sim.stop()]
        node.destroy_node()
    assert codes == [0, 0], bridge.log()
    assert "Traceback" not in bridge.log()


def test_a_namespaced_bridge_on_any_free_port_advertises_the_namespaced_names(domain, tmp_path):
    bridge = NodeProcess("dart_bringup", "foxglove", {"port": 0}, domain=domain, log_dir=tmp_path,
                         remaps={"__ns": "/robot2"})  # fmt: skip
    try:
        assert bridge.wait_for_log("serving 20 channels on ws://127.0.0.1:", 60), bridge.log()
        port = int(re.search(r"ws://127\.0\.0\.1:(\d+)", bridge.log())[1])
        assert port != 0

        async def advertised():
            async with websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]
            ) as ws:
                want = {names.resolve(t, "/robot2") for t in CONTRACT}
                return (await asyncio.wait_for(handshake(ws, want), 30))[1]

        channels = asyncio.run(advertised())
        assert "/robot2/hsr/cmd_vel" in channels and "/clock" in channels
        assert "/hsr/cmd_vel" not in channels
    finally:
        assert bridge.stop() == 0, bridge.log()


@pytest.mark.parametrize("port", [70000, -1])
def test_port_out_of_range_is_refused_naming_the_field(domain, tmp_path, port):
    bridge = NodeProcess("dart_bringup", "foxglove", {"port": port}, domain=domain,
                         log_dir=tmp_path)  # fmt: skip
    assert bridge.process.wait(60) == 2
    log = bridge.log()
    assert "invalid start-up parameters" in log and "port" in log, log
    assert "65535" in log, log  # the range it must be in


def test_schema_lists_each_nested_type_once_depth_first():
    schema = ros2msg_schema("geometry_msgs/msg/PoseArray")
    sections = schema.split("\n" + "=" * 80 + "\n")
    heads = [s.splitlines()[0] for s in sections[1:]]
    assert heads == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time",
                     "MSG: geometry_msgs/Pose", "MSG: geometry_msgs/Point",
                     "MSG: geometry_msgs/Quaternion"]  # fmt: skip
    assert "Pose[] poses" in sections[0]
    assert ros2msg_schema("std_msgs/msg/String").count("MSG:") == 0


def test_layout_shows_the_session_topics():
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    contract = {names.resolve(t) for t in CONTRACT}

    def kind(prefix):
        return [c for k, c in panels.items() if k.startswith(prefix + "!")]

    assert [p["imageMode"]["imageTopic"] for p in kind("Image")] == [names.resolve(names.IMAGE)]
    plotted = {}
    for plot in kind("Plot"):
        paths = [p["value"] for p in plot["paths"]]
        axis = {path.rsplit(".", 2)[-2] + "." + path.rsplit(".", 1)[-1] for path in paths}
        assert len(axis) == 1, paths
        plotted[axis.pop()] = {path.split(".")[0] for path in paths}
    executed, label = names.resolve(names.EXECUTED_CMD), names.resolve(names.SUPERVISOR_CMD)
    assert plotted == {a: {executed, label} for a in ("linear.x", "linear.y", "angular.z")}
    shown = {p["topicPath"].split(".")[0] for p in kind("RawMessages") + kind("Table")}
    assert {names.resolve(names.SIGMA), names.resolve(names.EPISODE)} <= shown
    topics = {p["value"].split(".")[0] for c in kind("Plot") for p in c["paths"]} | shown
    assert topics <= contract

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel placed, once
