"""MP4 video with PyAV, encoded as LeRobot encodes it, and its info block for meta/info.json.

LeRobot's defaults: codec libsvtav1 (AV1), pixel format yuv420p, a key frame every 2 frames
(g=2), crf 30, svt preset 12. Frame k of a file has pts k at time base 1/fps, so a frame's
timestamp in the file is k / fps exactly; several episodes share a file one after another,
each found by its from_timestamp. yuv420p needs an even width and height.

    with VideoWriter(path, fps=10, width=128, height=128) as video:
        video.write(images)  # (n, H, W, 3) uint8 rgb
    info = video_info(path)
    frames = read_frames(path)  # (n, H, W, 3) uint8, decoded
"""

import os
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

CODECS = ("libsvtav1", "h264", "hevc")  # LeRobot's software encoders; libsvtav1 its default
PIX_FMT = "yuv420p"


def codec_options(codec: str, gop: int = 2, crf: int = 30) -> dict[str, str]:
    """LeRobot's encoder options (video_utils._get_codec_options) for a software codec."""
    options = {"g": str(gop), "crf": str(crf)}
    if codec == "libsvtav1":
        options["preset"] = "12"
    return options


class VideoWriter:
    """One MP4 file; frames are appended in order, pts counting on across write calls."""

    def __init__(self, path: Path, *, fps: int, width: int, height: int, codec: str = "libsvtav1"):
        if codec not in CODECS:
            raise ValueError(f"--vcodec {codec!r}: expected one of {', '.join(CODECS)}")
        if width % 2 or height % 2:
            raise ValueError(f"observation.images.head is {width}x{height}: expected an even "
                             f"width and height for {PIX_FMT} video")  # fmt: skip
        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1's banner and warnings: errors only
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.frames, self.bytes = path, 0, 0  # bytes: of the packets so far
        self.container = av.open(str(path), "w")
        self.stream = self.container.add_stream(codec, fps, options=codec_options(codec))
        self.stream.pix_fmt, self.stream.width, self.stream.height = PIX_FMT, width, height
        self.stream.time_base = Fraction(1, fps)

    def write(self, images: np.ndarray) -> None:
        for image in images:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = self.frames
            self.frames += 1
            self._mux(self.stream.encode(frame))

    def _mux(self, packets) -> None:
        self.bytes += sum(p.size for p in packets)
        self.container.mux(packets)

    def close(self) -> None:
        if self.container is not None:
            self._mux(self.stream.encode())
            self.container.close()
            self.container = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def video_info(path: Path) -> dict:
    """The `info` of a video feature, as LeRobot's get_video_info reads it from the file."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate),
            "video.channels": 3,
            "has_audio": bool(container.streams.audio),
        }


def read_frames(path: Path) -> np.ndarray:
    """Every frame of the file, decoded, in order: (n, H, W, 3) uint8 rgb."""
    with av.open(str(path)) as container:
        return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])
