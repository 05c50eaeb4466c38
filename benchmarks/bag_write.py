"""The recorder's bag writes on VGA images: dart_teleop.mcap_chunks versus rosbags' own writer.

Both write the same serialized 640x480 rgb8 images (32 distinct frames in turn, so that the
source bytes are not all in cache) into an mcap bag through `EpisodeBag`, flushing every
0.5 s as the recorder does; runs alternate (rosbags, ours, rosbags, ...) and the best of each
is compared. Before mcap_chunks, rosbags' writer copied each message about five times
(record BytesIO, chunk BytesIO and its growth, getvalue, record BytesIO again, the file).
Target: ours at least 2x rosbags' writes per second; exit 1 when missed. `--json PATH`
writes the rows for benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/bag_write.py [--messages 600]
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np
from bench_result import add_json_argument, finish, row
from rosbags.rosbag2 import Writer

from dart_teleop import bag as bag_module
from dart_teleop.bag import TYPESTORE, EpisodeBag

IMAGE = "sensor_msgs/msg/Image"
TARGET = 2.0


def frames(n: int) -> list[bytes]:
    rng = np.random.default_rng(0)
    Image = TYPESTORE.types[IMAGE]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    out = []
    for i in range(n):
        data = rng.integers(0, 255, 480 * 640 * 3, dtype=np.uint8)
        msg = Image(Header(Time(i, 0), "head_camera"), 480, 640, "rgb8", 0, 1920, data)
        out.append(bytes(TYPESTORE.serialize_cdr(msg, IMAGE)))
    return out


def writes_per_s(path: Path, data: list[bytes], messages: int) -> float:
    bag = EpisodeBag(path, flush_period=0.5)
    bag.add_topic("/hsr/head_camera/image_raw", IMAGE, [])
    start = time.perf_counter()
    for i in range(messages):
        bag.write("/hsr/head_camera/image_raw", i * 10**8, data[i % len(data)])
    bag.close()
    return messages / (time.perf_counter() - start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=600, help="images per run")
    parser.add_argument("--repeats", type=int, default=3, help="alternating runs of each")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    data = frames(32)
    theirs, ours = [], []
    with tempfile.TemporaryDirectory(prefix="dart-bagwrite-") as tmp:
        for k in range(args.repeats):
            with mock.patch.object(bag_module, "EpisodeWriter", Writer):  # rosbags' own
                theirs.append(writes_per_s(Path(tmp) / f"theirs{k}", data, args.messages))
            ours.append(writes_per_s(Path(tmp) / f"ours{k}", data, args.messages))
    ratio = max(ours) / max(theirs)
    print(f"VGA images, {args.messages} per run, {len(data[0])} bytes each")
    print(f"rosbags' writer  writes/s: best {max(theirs):7.0f}  runs {[round(v) for v in theirs]}")
    print(f"mcap_chunks      writes/s: best {max(ours):7.0f}  runs {[round(v) for v in ours]}")
    print(f"ratio ours/rosbags: {ratio:.2f}  (target >= {TARGET}: "
          f"{'met' if ratio >= TARGET else 'NOT met'})")  # fmt: skip
    return finish(args, [row("EpisodeBag writes/s, VGA images (vs rosbags' own writer)",
                             max(ours), max(theirs), unit="writes/s", target=TARGET,
                             op=">=")])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
