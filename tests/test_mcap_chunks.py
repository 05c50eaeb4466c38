"""The recorder's mcap storage (dart_teleop.mcap_chunks) writes rosbags' bytes exactly."""

import numpy as np
import pytest
from bagmaker import image_msg, twist_msg
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from dart_teleop.bag import TYPESTORE, EpisodeBag
from dart_teleop.mcap_chunks import EpisodeWriter

IMAGE, TWIST = "sensor_msgs/msg/Image", "geometry_msgs/msg/TwistStamped"


def messages():
    """VGA images (two to a 1 MiB chunk), small commands between them, a view among them."""
    rng = np.random.default_rng(3)
    for i in range(7):
        image = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
        data = TYPESTORE.serialize_cdr(image_msg(i * 10**8, image), IMAGE)
        yield "/hsr/head_camera/image_raw", IMAGE, i * 10**8, bytes(data)
        cmd = TYPESTORE.serialize_cdr(twist_msg(i * 10**8 + 5, (0.1 * i, 0, -0.2)), TWIST)
        yield "/hsr/cmd_vel", TWIST, i * 10**8 + 5, memoryview(bytes(cmd)) if i % 2 else cmd


def write(cls, path, compression=False, flush_at=()):
    path = path / "ep"  # the name is in the file's metadata
    writer = cls(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    connections = {}
    for k, (topic, msgtype, stamp, data) in enumerate(messages()):
        if topic not in connections:
            connections[topic] = writer.add_connection(topic, msgtype, typestore=TYPESTORE)
        writer.write(connections[topic], stamp, data)
        if k in flush_at:
            writer.storage.close_chunk()  # what EpisodeBag.flush does
    writer.close()
    return (path / f"{path.name}.mcap").read_bytes()


@pytest.mark.parametrize("flush_at", [(), (0, 3, 4, 9)])
def test_the_file_is_byte_for_byte_rosbags_own(tmp_path, flush_at):
    ours = write(EpisodeWriter, tmp_path / "ours", flush_at=flush_at)
    theirs = write(Writer, tmp_path / "theirs", flush_at=flush_at)
    assert len(ours) > 7 * 921_600 and ours == theirs


def test_compressed_chunks_are_rosbags_own_too(tmp_path):
    ours = write(EpisodeWriter, tmp_path / "ours", compression=True)
    assert b"zstd" in ours and ours == write(Writer, tmp_path / "theirs", compression=True)


def test_an_episode_bag_reads_back_with_rosbags(tmp_path):
    bag = EpisodeBag(tmp_path / "ep", flush_period=0.0)  # a chunk per message
    written = list(messages())
    for topic, msgtype, stamp, data in written:
        if not bag.has_topic(topic):
            bag.add_topic(topic, msgtype, [])
        bag.write(topic, stamp, data)
    bag.close()
    with AnyReader([tmp_path / "ep"], default_typestore=TYPESTORE) as reader:
        back = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
    assert back == [(topic, stamp, bytes(data)) for topic, _, stamp, data in written]


@pytest.mark.parametrize("frame_id", ["", "a", "abc", "head_camera", "0123456"])
def test_image_size_reads_height_and_width_behind_any_frame_id(frame_id):
    """dart_teleop.cdr.image_size, which the recorder's live camera_info check uses, on
    rclpy's own serialization (every alignment of the header's string)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import CameraInfo, Image

    from dart_teleop.cdr import image_size

    image, info = Image(height=4, width=6), CameraInfo(height=480, width=640)
    image.header.frame_id = info.header.frame_id = frame_id
    assert image_size(serialize_message(image)) == (4, 6)
    data = serialize_message(info)
    assert image_size(data) == (480, 640)
    with pytest.raises(ValueError, match="before its height and width"):
        image_size(data[: 20 + len(frame_id)])
