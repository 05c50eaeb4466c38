"""Recorded episodes as a LeRobot dataset (codebase v3.0), written with pyarrow and PyAV.

LeRobot itself does not co-install with the project's pins, so this writes its published
layout, checked against LeRobot 0.4.4's own reader (tests/test_export.py loads it with
`LeRobotDataset(repo_id, root=OUT)` in a separate venv):

    meta/info.json                              fps, features (dtype, shape, names), totals
    meta/stats.json                             per-feature stats over all frames
    meta/tasks.parquet                          task strings (the pandas index) -> task_index
    meta/episodes/chunk-000/file-000.parquet    one row per episode: length, tasks, where its
                                                rows and its video lie, its stats/*
    data/chunk-000/file-000.parquet             one row per frame
    videos/observation.images.head/chunk-000/file-000.mp4

One episode per bag. Per frame: `observation.images.head` (video), `observation.state`
[base_x, base_y, base_theta] (from hsr/joint_states), `action` = the clean label [vx, vy,
wz], `action.executed` (what the robot ran: label + noise), `sigma` (the 3x3 Sigma in force,
row-major), and LeRobot's timestamp (frame_index / fps, which is where the frame lies in the
video), frame_index, episode_index, index, task_index. Episodes share a data file and a video
file until LeRobot's size limits (100 MB, 200 MB), then the next file_index begins (the next
chunk after 1000 files). Each episode row also names its bag (`dart/source`) and success.
"""

import json
import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dart_trainer.export import stats as feature_stats
from dart_trainer.export.episodes import ACTION_NAMES, SIGMA_NAMES, STATE_NAMES
from dart_trainer.export.video import VideoWriter, video_info

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
IMAGE_KEY = "observation.images.head"
VECTORS = {  # feature -> (ExportEpisode attribute, names)
    "observation.state": ("state", STATE_NAMES),
    "action": ("action", ACTION_NAMES),
    "action.executed": ("executed", ACTION_NAMES),
    "sigma": ("sigma", SIGMA_NAMES),
}
SCALARS = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64",
           "index": "int64", "task_index": "int64"}  # fmt: skip
DEFAULT_TASK = "grasp the target object in clutter"


def features(height: int, width: int) -> dict:
    out = {IMAGE_KEY: {"dtype": "video", "shape": [height, width, 3],
                       "names": ["height", "width", "channels"]}}  # fmt: skip
    for key, (_, names) in VECTORS.items():
        out[key] = {"dtype": "float32", "shape": [len(names)], "names": list(names)}
    for key, dtype in SCALARS.items():
        out[key] = {"dtype": dtype, "shape": [1], "names": None}
    return out


def _next_file(chunk: int, file: int) -> tuple[int, int]:
    return (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)


class _Files:
    """The current data or video file, moving to the next index past the size limit."""

    def __init__(self, root: Path, limit_mb: float):
        self.root, self.limit, self.chunk, self.file, self.bytes = root, limit_mb * 2**20, 0, 0, 0

    def advance_if_full(self, adding: int) -> bool:
        if self.bytes and self.bytes + adding > self.limit:
            self.chunk, self.file = _next_file(self.chunk, self.file)
            self.bytes = 0
            return True
        return False


def write_lerobot(episodes, out: Path, *, fps: int, task: str = DEFAULT_TASK,
                  vcodec: str = "libsvtav1", robot_type: str = "toyota_hsr") -> dict:  # fmt: skip
    """Write the episodes (an iterable of ExportEpisode) under `out`; returns info.json.
    LeRobot takes any repo_id for a dataset loaded from its root."""
    out = Path(out)
    rows, episode_rows, video, writer = 0, [], None, None
    data, videos = _Files(out, DATA_FILE_MB), _Files(out, VIDEO_FILE_MB)
    all_stats: dict[str, list] = {}
    shape = None
    try:
        for index, ep in enumerate(episodes):
            n, shape = len(ep), ep.images.shape[1:3]
            table = _frames_table(ep, index, rows, fps)
            if data.advance_if_full(table.nbytes) or writer is None:
                if writer is not None:
                    writer.close()
                path = out / DATA_PATH.format(chunk_index=data.chunk, file_index=data.file)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path, table.schema, compression="snappy")
            writer.write_table(table)
            data.bytes += table.nbytes
            # the encoder holds a few frames back, so the bytes so far lag a little: fine at 200 MB
            per_frame = videos.bytes / max(video.frames, 1) if video is not None else 0
            if video is not None and videos.advance_if_full(math.ceil(per_frame * n)):
                video.close()
                video = None
            if video is None:
                path = out / VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=videos.chunk,
                                               file_index=videos.file)  # fmt: skip
                video = VideoWriter(path, fps=fps, width=shape[1], height=shape[0], codec=vcodec)
            start = video.frames
            video.write(ep.images)
            videos.bytes = max(video.bytes, 1)
            ep_stats = _episode_stats(ep, table)
            for key, value in ep_stats.items():
                all_stats.setdefault(key, []).append(value)
            episode_rows.append({
                "episode_index": index, "tasks": [task], "length": n,
                "data/chunk_index": data.chunk, "data/file_index": data.file,
                "dataset_from_index": rows, "dataset_to_index": rows + n,
                f"videos/{IMAGE_KEY}/chunk_index": videos.chunk,
                f"videos/{IMAGE_KEY}/file_index": videos.file,
                f"videos/{IMAGE_KEY}/from_timestamp": start / fps,
                f"videos/{IMAGE_KEY}/to_timestamp": (start + n) / fps,
                "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                "dart/source": ep.source, "dart/success": bool(ep.success),
                **{f"stats/{f}/{k}": np.asarray(v).tolist()
                   for f, s in ep_stats.items() for k, v in s.items()},
            })  # fmt: skip
            rows += n
    finally:  # closed on an error too: the caller removes the partial export
        if writer is not None:
            writer.close()
        if video is not None:
            video.close()
    if not episode_rows:
        raise ValueError("no episodes to export")
    _write_parquet(out / EPISODES_PATH, pa.Table.from_pylist(episode_rows))
    _write_tasks(out, [task])
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": len(episode_rows),
        "total_frames": rows,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB,
        "fps": fps,
        "splits": {"train": f"0:{len(episode_rows)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features(*shape),
    }
    first = out / VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=0, file_index=0)
    info["features"][IMAGE_KEY]["info"] = video_info(first)
    _write_json(out / "meta/info.json", info)
    _write_json(out / "meta/stats.json", feature_stats.to_json(_aggregate(all_stats)))
    return info


def _frames_table(ep, episode_index: int, first_row: int, fps: int) -> pa.Table:
    n = len(ep)
    frame = np.arange(n, dtype=np.int64)
    columns = {}
    for key, (attr, names) in VECTORS.items():
        values = np.ascontiguousarray(getattr(ep, attr), dtype=np.float32).reshape(-1)
        columns[key] = pa.FixedSizeListArray.from_arrays(pa.array(values), len(names))
    columns["timestamp"] = pa.array((frame / fps).astype(np.float32))
    columns["frame_index"] = pa.array(frame)
    columns["episode_index"] = pa.array(np.full(n, episode_index, dtype=np.int64))
    columns["index"] = pa.array(first_row + frame)
    columns["task_index"] = pa.array(np.zeros(n, dtype=np.int64))
    return pa.table(columns)


def _episode_stats(ep, table: pa.Table) -> dict:
    out = {IMAGE_KEY: feature_stats.image_stats(ep.images)}
    for key in (*VECTORS, *SCALARS):
        column = table.column(key).combine_chunks()
        values = column.flatten() if key in VECTORS else column
        out[key] = feature_stats.vector_stats(
            values.to_numpy(zero_copy_only=False).reshape(len(table), -1)
        )
    return out


def _aggregate(per_episode: dict[str, list[dict]]) -> dict:
    """Dataset stats from episode stats: count-weighted mean and pooled variance, min of mins,
    max of maxes, count-weighted quantiles (as LeRobot's aggregate_stats)."""
    out = {}
    for key, stats in per_episode.items():
        counts = np.array([s["count"][0] for s in stats], dtype=np.float64)
        weights = counts / counts.sum()

        def wsum(values, w=weights):
            return np.tensordot(w, np.stack(values), axes=1)

        mean = wsum([s["mean"] for s in stats])
        var = wsum([s["std"] ** 2 + (s["mean"] - mean) ** 2 for s in stats])
        agg = {
            "min": np.min(np.stack([s["min"] for s in stats]), axis=0),
            "max": np.max(np.stack([s["max"] for s in stats]), axis=0),
            "mean": mean,
            "std": np.sqrt(var),
            "count": np.array([int(counts.sum())]),
        }
        for q in feature_stats.QUANTILES:
            agg[q] = wsum([s[q] for s in stats])
        out[key] = agg
    return out


def _write_parquet(path: Path, table: pa.Table) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _write_tasks(out: Path, tasks: list[str]) -> None:
    """meta/tasks.parquet as pandas writes DataFrame({"task_index": ...}, index=tasks)."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                      "__index_level_0__": pa.array(tasks, pa.string())})  # fmt: skip
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }  # fmt: skip
    table = table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
    _write_parquet(out / "meta/tasks.parquet", table)


def _write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=4) + "\n")
    os.replace(tmp, path)
