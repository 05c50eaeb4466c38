"""Crash-safe rosbag2 episode bags on rosbags' Writer, and their salvage after a kill.

rosbags writes rosbag2 version 9 but makes a bag whole only at close: metadata.yaml, the
mcap summary and footer, and the one sqlite3 transaction. `EpisodeBag.flush()` (called every
`flush_period`) closes the pending mcap chunk and hands it to the OS, or commits sqlite3, so a
SIGKILL loses at most one period. `salvage()` reads back whatever reached the disk of a bag
that was never closed and writes it as a new, whole bag; `summarize()` tells the same of a
whole bag. `recorded_namespace()` tells the namespace a bag's graph ran in from its resolved
topic names.
"""

import struct
import time
from collections import Counter
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter, get_qos
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
from rosbags.typesys import Stores, get_typestore

from dart_interface import names

from .mcap_chunks import EpisodeWriter

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
MCAP_MAGIC = b"\x89MCAP0\r\n"

__all__ = [
    "STORAGES",
    "TYPESTORE",
    "EpisodeBag",
    "SalvageError",
    "Salvaged",
    "header_stamps",
    "recorded_namespace",
    "salvage",
    "summarize",
]


class SalvageError(Exception):
    """Nothing readable could be recovered from a bag."""


def recorded_namespace(topics) -> str:
    """The namespace of the graph a bag's resolved `topics` came from (`/robot2`, or `/`).

    Found as `names.graph_namespace` finds it; `/` when no contract topic is there or several
    namespaces hold one: such a bag's names are taken as they are.
    """
    try:
        return names.graph_namespace(topics)
    except ValueError:
        return "/"


class EpisodeBag:
    """One rosbag2 bag, written from serialized messages, flushed every `flush_period` s."""

    def __init__(self, path: Path, *, storage: str = "mcap", flush_period: float = 0.5):
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {sorted(STORAGES)}; got {storage!r}")
        self.path = Path(path)
        self.storage = storage
        self.writer = EpisodeWriter(self.path, version=9, storage_plugin=STORAGES[storage])
        self.writer.open()  # refuses an existing path
        self.flush_period = flush_period
        self.connections = {}
        self.counts = Counter()
        self._last_flush = time.monotonic()
        self.closed = False

    def has_topic(self, topic: str) -> bool:
        return topic in self.connections

    def add_topic(self, topic: str, msgtype: str, qos: list[Qos], msgdef=None, rihs01=None):
        kwargs = {"msgdef": msgdef, "rihs01": rihs01} if msgdef else {"typestore": TYPESTORE}
        self.connections[topic] = self.writer.add_connection(
            topic, msgtype, offered_qos_profiles=qos, **kwargs
        )

    def write(self, topic: str, timestamp: int, data: bytes) -> None:
        self.writer.write(self.connections[topic], timestamp, data)
        self.counts[topic] += 1
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Hand everything written so far to the OS, in a form salvage() can read back."""
        storage = self.writer.storage
        if isinstance(storage, McapWriter):
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        else:
            storage.conn.commit()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the footer and metadata; a second call does nothing."""
        if not self.closed:
            self.closed = True
            self.writer.close()


@dataclass(frozen=True)
class Salvaged:
    counts: dict  # topic -> messages recovered
    log_times: dict  # topic -> set of their log times (ns)
    latest: dict  # topic -> serialized message with the latest log time
    lost_bytes: int  # bytes at the end of the storage file that could not be read (mcap)


def salvage(broken: Path, out: Path) -> Salvaged:
    """Write the readable part of an unclosed bag directory `broken` as a whole bag at `out`."""
    broken = Path(broken)
    files = sorted(broken.glob("*.mcap")) + sorted(broken.glob("*.db3"))
    if len(files) != 1:
        raise SalvageError(f"{broken}: expected one .mcap or .db3 file, found {len(files)}")
    lost = 0
    if files[0].suffix == ".mcap":
        channels, messages, lost = _read_mcap(files[0])
    else:
        channels, messages = _read_sqlite3(files[0])
    if not messages:
        raise SalvageError(f"{files[0]}: no complete message could be read")
    storage = "mcap" if files[0].suffix == ".mcap" else "sqlite3"
    bag = EpisodeBag(out, storage=storage, flush_period=float("inf"))
    for key, (topic, msgtype, msgdef, qos) in channels.items():
        if any(m[0] == key for m in messages):
            bag.add_topic(topic, msgtype, qos, *(msgdef or (None, None)))
    rows = [(channels[key][0], timestamp, data) for key, timestamp, data in messages]
    for row in rows:
        bag.write(*row)
    bag.close()
    return _summary(rows, lost)


def summarize(path: Path) -> Salvaged:
    """What a whole (closed) bag holds, as salvage() reports it; rosbags' error if unreadable."""
    with AnyReader([Path(path)], default_typestore=TYPESTORE) as reader:
        return _summary((c.topic, t, bytes(d)) for c, t, d in reader.messages())


def header_stamps(path: Path) -> dict[str, list[int]]:
    """Each topic's header stamps (ns) in a whole bag, in log order, read back with rosbags;
    topics without a std_msgs/Header are left out."""
    found = {}
    with AnyReader([Path(path)], default_typestore=TYPESTORE) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if hasattr(msg, "header"):
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                found.setdefault(connection.topic, []).append(stamp)
    return found


def _summary(rows, lost_bytes: int = 0) -> Salvaged:
    """Counts, log times and latest message per topic of (topic, log time, data) rows."""
    counts, log_times, latest = Counter(), {}, {}
    for topic, timestamp, data in rows:
        counts[topic] += 1
        log_times.setdefault(topic, set()).add(timestamp)
        if timestamp >= latest.get(topic, (timestamp, b""))[0]:
            latest[topic] = (timestamp, data)
    return Salvaged(dict(counts), log_times, {t: d for t, (_, d) in latest.items()}, lost_bytes)


def _read_sqlite3(path: Path):
    reader = Sqlite3Reader(path)
    reader.open()
    try:
        channels = {
            c.id: (c.topic, c.msgtype, (c.msgdef.data, c.digest), c.ext.offered_qos_profiles)
            for c in reader.connections
        }
        messages = [(c.id, t, bytes(d)) for c, t, d in reader.messages(reader.connections)]
    finally:
        reader.close()
    return channels, messages


def _read_mcap(path: Path):
    """Schemas, channels and messages of every complete chunk, in file order.

    An mcap file is magic, then records `opcode u8, length u64, content`; rosbags puts
    schemas, channels and messages inside Chunk records (0x06). A killed writer leaves a
    truncated last record and no summary or footer: reading stops at the first incomplete one.
    """
    data = path.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise SalvageError(f"{path}: not an mcap file (bad magic)")
    schemas, channels, messages = {}, {}, []
    pos = len(MCAP_MAGIC)
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > len(data):
            break  # truncated by the kill
        if opcode == 0x06:
            _read_chunk(data[pos + 9 : pos + 9 + length], schemas, channels, messages)
        elif opcode in (0x0F, 0x02):  # DataEnd, Footer: the file was closed after all
            pos = len(data)
            break
        pos += 9 + length
    return channels, messages, len(data) - pos


def _read_chunk(chunk: bytes, schemas: dict, channels: dict, messages: list) -> None:
    bio = BytesIO(chunk)
    bio.read(8 + 8 + 8 + 4)  # start time, end time, uncompressed size, crc
    compression = _string(bio)
    if compression:
        raise SalvageError(f"compressed mcap chunks ({compression}) are not salvaged")
    (size,) = struct.unpack("<Q", bio.read(8))
    records = bio.read(size)
    pos = 0
    while pos + 9 <= len(records):
        opcode, length = struct.unpack_from("<BQ", records, pos)
        body = BytesIO(records[pos + 9 : pos + 9 + length])
        pos += 9 + length
        if opcode == 0x03:  # Schema: id, name, encoding, data
            (key,) = struct.unpack("<H", body.read(2))
            name, _encoding = _string(body), _string(body)
            schemas[key] = (name, _string(body))
        elif opcode == 0x04:  # Channel: id, schema id, topic, encoding, metadata
            key, schema = struct.unpack("<HH", body.read(4))
            topic, _encoding = _string(body), _string(body)
            (meta_len,) = struct.unpack("<I", body.read(4))
            msgtype, msgdef = schemas[schema]
            rihs01 = TYPESTORE.hash_rihs01(msgtype)
            channels[key] = (topic, msgtype, (msgdef, rihs01), get_qos(body.read(meta_len)))
        elif opcode == 0x05:  # Message: channel, sequence, log time, publish time, data
            key, _seq, log_time, _pub = struct.unpack("<HIQQ", body.read(22))
            messages.append((key, log_time, body.read()))


def _string(bio: BytesIO) -> str:
    (length,) = struct.unpack("<I", bio.read(4))
    return bio.read(length).decode()
