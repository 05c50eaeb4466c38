"""`ros2 run dart_trainer export --format lerobot|robomimic SESSION... OUT`.

Reads the sessions' episodes (dart_trainer.export.episodes: one episode per bag, the frames
the trainer would see) and writes OUT: a LeRobot dataset directory (export.lerobot) or one
robomimic HDF5 file (export.robomimic). The export is written beside OUT under a temporary
name and moved into place only when whole, so an error or Ctrl-C never leaves half a dataset
at OUT. An OUT that exists and is not empty is refused unless --force (which replaces it).
Bad input exits 2 with one line naming the field and what was expected.
"""

import argparse
import itertools
import os
import shutil
import sys
from pathlib import Path

from dart_trainer.export.episodes import ExportError, read_episodes, recorded_fps
from dart_trainer.export.lerobot import DEFAULT_TASK, write_lerobot
from dart_trainer.export.robomimic import write_robomimic
from dart_trainer.export.video import CODECS

FORMATS = ("lerobot", "robomimic")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="export",
        usage="export [-h] --format {lerobot,robomimic} [options] SESSION [SESSION ...] OUT",
        description="Write recorded sessions as a LeRobot dataset (v3.0: parquet + AV1 mp4) "
        "or a robomimic HDF5 file: one episode per bag, action = the clean label, "
        "plus action.executed and sigma per frame.",
    )
    p.add_argument("--format", required=True, choices=FORMATS, help="output format")
    p.add_argument("paths", nargs="+", metavar="SESSION... OUT", type=Path,
                   help="session directories (DATA_DIR/SESSION), then the output: a directory "
                   "for lerobot, a .hdf5 file for robomimic")  # fmt: skip
    p.add_argument("--fps", type=int, help="frame rate (default: the recorded image rate)")
    p.add_argument("--task", default=DEFAULT_TASK, help=f"task text (default {DEFAULT_TASK!r})")
    p.add_argument("--vcodec", default="libsvtav1", choices=CODECS,
                   help="LeRobot video codec (default libsvtav1, LeRobot's)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an existing, non-empty OUT")
    return p


def _check_out(out: Path, force: bool) -> None:
    if (out.is_dir() and any(out.iterdir())) or (out.is_file() and out.stat().st_size):
        if not force:
            raise ExportError(f"OUT {out}: exists and is not empty; expected a new or empty "
                              "path, or --force to replace it")  # fmt: skip
    elif out.exists() and not (out.is_dir() or out.is_file()):
        raise ExportError(f"OUT {out}: not a directory or a file")


def _with_fps(episodes, fps):
    """(fps, the same episodes): the rate measured on the first episodes with two frames."""
    if fps is not None:
        if fps < 1:
            raise ExportError(f"--fps {fps}: expected a positive integer")
        return fps, episodes
    seen = []
    for ep in episodes:
        seen.append(ep)
        if len(ep) > 1:
            break
    return recorded_fps([ep.stamps for ep in seen]), itertools.chain(seen, episodes)


def export(fmt: str, sessions, out: Path, *, fps=None, task=DEFAULT_TASK, force=False,
           vcodec="libsvtav1") -> dict:  # fmt: skip
    """Export; returns the writer's summary (info.json for lerobot)."""
    if fmt not in FORMATS:
        raise ExportError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if not task.strip():
        raise ExportError("--task: expected a non-empty text")
    out = Path(out)
    _check_out(out, force)
    fps, episodes = _with_fps(read_episodes([Path(s) for s in sessions]), fps)
    tmp = out.with_name(f".{out.name}.partial-{os.getpid()}")
    _remove(tmp)
    try:
        if fmt == "lerobot":
            result = write_lerobot(episodes, tmp, fps=fps, task=task, vcodec=vcodec)
        else:
            result = write_robomimic(episodes, tmp, fps=fps, task=task)
        _remove(out)
        os.replace(tmp, out)
    except ValueError as err:
        raise ExportError(str(err)) from err
    except OSError as err:  # a full disk, a read-only directory
        raise ExportError(f"OUT {out}: cannot write: {err}") from err
    finally:
        _remove(tmp)
    return result


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def main(argv=None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if len(args.paths) < 2:
        p.error("SESSION... OUT: expected at least one session directory and then OUT")
    *sessions, out = args.paths
    try:
        result = export(args.format, sessions, out, fps=args.fps, task=args.task,
                        force=args.force, vcodec=args.vcodec)  # fmt: skip
    except ExportError as err:
        print(f"export: {err}", file=sys.stderr)
        return 2
    if args.format == "lerobot":
        print(f"export: {out}: LeRobot {result['codebase_version']} dataset, "
              f"{result['total_episodes']} episodes, {result['total_frames']} frames at "
              f"{result['fps']} fps")  # fmt: skip
    else:
        print(f"export: {out}: robomimic HDF5, {result['demos']} demos, {result['total']} "
              f"frames at {result['fps']} fps")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
