"""rosbags' mcap writer without copying each message five times: the same file, byte for byte.

rosbags' `McapWriter.write` builds every Message record in a fresh BytesIO, appends it to the
chunk's BytesIO (which grows by an eighth at a time), and `close_chunk` copies the chunk out,
into a record BytesIO and into the file. For a 0.9 MB VGA image that is about 0.9 ms of
memcpy and reallocation per message, most of the recorder's time (benchmarks/
recorder_throughput.py). Here a chunk is a list of the pieces written to it, the message
payloads among them as the very objects the subscription handed over, and `close_chunk`
writes the chunk's header and then the pieces straight to the file: the kernel's copy is the
only one. Uncompressed chunks only; a zstd chunk is built by rosbags' own code.

`EpisodeWriter` is rosbags' `Writer` with this storage for mcap.
"""

import struct
from typing import ClassVar

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter

__all__ = ["ChunkPieces", "EpisodeWriter", "PieceMcapWriter"]

MESSAGE, CHUNK, MESSAGE_INDEX = 0x05, 0x06, 0x07  # mcap record opcodes


class ChunkPieces:
    """What rosbags writes to a pending chunk's BytesIO, kept as a list of pieces."""

    def __init__(self):
        self.pieces: list = []
        self.size = 0

    def write(self, data) -> int:
        # Small pieces come from rosbags' record builders as views of their BytesIO: copy them.
        data = data if isinstance(data, bytes) else bytes(data)
        self.pieces.append(data)
        self.size += len(data)
        return len(data)

    def tell(self) -> int:
        return self.size

    def getvalue(self) -> bytes:
        return b"".join(self.pieces)


class PieceMcapWriter(McapWriter):
    """rosbags' McapWriter whose chunks are `ChunkPieces`, written to the file without a copy."""

    def __init__(self, path, compression):
        super().__init__(path, compression)
        self.chunk.bio = ChunkPieces()

    def write(self, connection, timestamp: int, data) -> None:
        chunk = self.chunk
        self.message_start_time = min(timestamp, self.message_start_time)
        self.message_end_time = max(timestamp, self.message_end_time)
        self.channel_stats[connection.id] += 1
        chunk.message_start_time = min(timestamp, chunk.message_start_time)
        chunk.message_end_time = max(timestamp, chunk.message_end_time)
        chunk.msgs[connection.id].append((timestamp, chunk.bio.tell()))
        # Message: opcode, length; channel id u16, sequence u32 (0), log time, publish time.
        head = struct.pack("<BQHIQQ", MESSAGE, 22 + len(data), connection.id, 0, timestamp,
                           timestamp)  # fmt: skip
        chunk.bio.write(head)
        chunk.bio.write(data)  # a bytes payload is kept as it is, a view copied
        if chunk.bio.tell() > 2**20:
            self.close_chunk()

    def close_chunk(self) -> None:
        if self.compression:
            super().close_chunk()  # it compresses the chunk's getvalue()
            return
        chunk = self.chunk
        size = chunk.bio.tell()
        # Chunk: start, end, uncompressed size, crc (0: none), compression "", records size.
        body = 8 + 8 + 8 + 4 + 4 + 8 + size
        start = self.bio.tell()
        self.bio.write(struct.pack("<BQQQQIIQ", CHUNK, body, chunk.message_start_time,
                                   chunk.message_end_time, size, 0, 0, size))  # fmt: skip
        for piece in chunk.bio.pieces:
            self.bio.write(piece)
        end = self.bio.tell()
        offsets = []
        for cid, msgs in chunk.msgs.items():
            offsets.append((cid, self.bio.tell()))
            index = struct.pack(f"<HI{2 * len(msgs)}Q", cid, 16 * len(msgs),
                                *(v for pair in msgs for v in pair))  # fmt: skip
            self.bio.write(struct.pack("<BQ", MESSAGE_INDEX, len(index)) + index)
        # The chunk index, written by rosbags in the summary at close.
        entry = struct.pack("<QQQQI", chunk.message_start_time, chunk.message_end_time, start,
                            end - start, 10 * len(offsets))  # fmt: skip
        entry += b"".join(struct.pack("<HQ", cid, offset) for cid, offset in offsets)
        entry += struct.pack("<QIQQ", self.bio.tell() - end, 0, size, size)
        self.chunks.append(_Record(entry))
        chunk.message_start_time, chunk.message_end_time = 2**63 - 1, 0
        chunk.bio, chunk.msgs = ChunkPieces(), type(chunk.msgs)(list)


class _Record(bytes):
    """A finished record body, as rosbags keeps its chunk indexes: it asks `tell()` and
    `getbuffer()` of them when it writes the summary."""

    def tell(self) -> int:
        return len(self)

    def getbuffer(self) -> bytes:
        return self


class EpisodeWriter(Writer):
    """rosbags' Writer, mcap storage by `PieceMcapWriter`."""

    STORAGE_PLUGINS: ClassVar = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: PieceMcapWriter}
