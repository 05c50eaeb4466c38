"""`ros2 bag info | play`: rosbag2's bag table through the rosbags library, and the replay node.

    ros2 bag info DIR               the table rosbag2 (Jazzy) prints, mcap or sqlite3 alike
    ros2 bag play DIR [--rate R]    exec `ros2 run dart_teleop replay --ros-args -p bag:=DIR ...`

`info` prints what rosbag2's `format_bag_meta_data` does: the files, their total size (B, KiB,
MiB with one decimal), the storage id, ROS distro (the writer's: `rosbags` for the project's
recorder), duration, start and end in local time with nanoseconds, the message count and one
`Topic: ... | Type: ... | Count: ... | Serialization Format: ...` line per topic, in the bag's
order (services: none, the project records none). A bag still open (no metadata.yaml: a
recorder killed mid-episode) is refused with the `recorder --repair` advice.

`play` is the project's replay node (docs/interface.md, 'Replay'): the same pacing, QoS and
namespace rules; `--topics`, `--delay` and `--clock` map to its `topics`, `start_delay` and
`clock` parameters.
"""

import argparse
import json
import os
import time
from pathlib import Path

from . import CliError

INDENT = " " * len("Topic information: ")
STORAGE_OF = {".mcap": "mcap", ".db3": "sqlite3"}


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ros2 bag",
        description="Various rosbag related sub-commands (dart_teleop's stand-in for rosbag2)",
    )
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)
    info = verbs.add_parser("info", help="Print information about a bag to the screen")
    info.add_argument("bag_path", help="Bag to open (a directory, or one .mcap/.db3 file)")
    play = verbs.add_parser("play", help="Play back ROS data from a bag (dart_teleop replay)")
    play.add_argument("bag_path", help="Bag to open: an episode directory")
    play.add_argument(
        "-r",
        "--rate",
        type=float,
        default=1.0,
        help="rate at which to play back messages, in [0.01, 100] (default: 1.0)",
    )
    play.add_argument("--topics", nargs="+", help="topics to replay (default: all)")
    play.add_argument("-d", "--delay", type=float, help="s to wait at least before playing")
    play.add_argument(
        "--clock", action="store_true", help="publish /clock at each message's log time"
    )
    return parser


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    return info(args) if args.verb == "info" else play(args)


def file_size(size: int) -> str:
    """rosbag2's format_file_size: `512 B`, `20.6 KiB`, `3.1 MiB`."""
    units, index = ("B", "KiB", "MiB", "GiB", "TiB"), 0
    value = float(size)
    while value >= 1024 and index < 4:
        value /= 1024
        index += 1
    return f"{value:.{0 if index == 0 else 1}f} {units[index]}"


def time_point(ns: int) -> str:
    """rosbag2's format_time_point: `Jan  1 1970 00:16:40.000000007 (1000.000000007)`."""
    sec, nsec = divmod(ns, 10**9)
    date = time.strftime("%b %e %Y %H:%M:%S", time.localtime(sec))
    return f"{date}.{nsec:09d} ({sec}.{nsec:09d})"


def info(args) -> int:
    from rosbags.rosbag2 import Reader, ReaderError

    path = Path(args.bag_path)
    if not path.exists():
        raise CliError(f"bag_path: {path} does not exist (expected a bag directory)")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        episodes = sorted(p.name for p in path.glob("episode_*") if p.is_dir())
        if episodes or (path / "manifest.json").exists():
            raise CliError(
                f"{path} is a session directory, not a bag: give one of its "
                f"episodes, e.g. {path / (episodes or ['episode_0000'])[0]}"
            )
        raise CliError(
            f"{path} has no metadata.yaml: a bag left open (its recorder was killed)? "
            "Salvage it with `ros2 run dart_teleop recorder --repair SESSION_DIR`"
        )
    try:
        with Reader(path) as reader:
            files = [path / f["path"] for f in reader.storage.files] if path.is_dir() else [path]
            counts = {}
            for connection in reader.connections:
                key = (connection.topic, connection.msgtype, connection.ext.serialization_format)
                counts[key] = counts.get(key, 0) + connection.msgcount
            count = reader.message_count
            start = reader.start_time if count else 0
            duration = reader.duration - 1 if count else 0  # rosbags' end is exclusive
            distro = reader.ros_distro or ""
    except (ReaderError, KeyError, ValueError) as error:
        raise CliError(f"cannot read the bag {path}: {error}") from None
    storage = STORAGE_OF.get(files[0].suffix, files[0].suffix.lstrip(".")) if files else ""
    size = sum(f.stat().st_size for f in files if f.exists())
    lines = [
        "",
        "Files:             " + f"\n{INDENT}".join(f.name for f in files),
        f"Bag size:          {file_size(size)}",
        f"Storage id:        {storage}",
        f"ROS Distro:        {distro}",
        f"Duration:          {duration // 10**9}.{duration % 10**9:09d}s",
        f"Start:             {time_point(start)}",
        f"End:               {time_point(start + duration)}",
        f"Messages:          {count}",
        "Topic information: "
        + f"\n{INDENT}".join(
            f"Topic: {topic} | Type: {msgtype} | Count: {n} | Serialization Format: {fmt}"
            for (topic, msgtype, fmt), n in counts.items()
        ),
        "Service:           0",
        "Service information: ",
    ]
    print("\n".join(lines))
    return 0


def play(args) -> int:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix("dart_teleop")
    except PackageNotFoundError:
        raise CliError(
            "ros2 bag play runs dart_teleop's replay, and the package dart_teleop "
            "is not found (source launch_scripts/env.sh)"
        ) from None
    params = {"bag": json.dumps(str(Path(args.bag_path).absolute())), "rate": repr(args.rate)}
    if args.topics:
        params["topics"] = "[" + ", ".join(json.dumps(t) for t in args.topics) + "]"
    if args.delay is not None:
        params["start_delay"] = repr(float(args.delay))
    if args.clock:
        params["clock"] = "true"
    replay = os.path.join(prefix, "lib", "dart_teleop", "replay")
    command = [replay, "--ros-args"]
    for name, value in params.items():
        command += ["-p", f"{name}:={value}"]
    os.execv(replay, command)
