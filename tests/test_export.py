"""`ros2 run dart_trainer export`: recorded sessions as LeRobot and robomimic datasets.

The sessions are written as the recorder writes them (rosbag2 bags with images, labels,
executed commands, Sigma, episode statuses and joint states; tests/bagmaker.py's writer),
exported through the real console script, and read back by the ecosystem's own reader:
LeRobot 0.4.4's LeRobotDataset and robomimic's SequenceDataset, in the separate venv that
launch_scripts/lerobot_venv.sh makes (LeRobot does not co-install with requirements.lock).
Frame counts, actions, executed commands, Sigma, state and decoded images are compared with
what went into the bags. DART_SKIP_LEROBOT=1 skips only the tests that need that venv (its
first install takes minutes); they are never skipped otherwise.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
from bagmaker import (
    EPISODE,
    EXECUTED,
    IMAGE,
    LABEL,
    SIGMA,
    SIGMA_A,
    TYPESTORE,
    BagWriter,
    _header,
    image_msg,
    sigma_msg,
    status_msg,
    twist_msg,
)

from dart_interface.manifest import EpisodeRecord, Manifest, write_manifest
from dart_trainer.export.video import read_frames

ROOT = Path(__file__).resolve().parents[1]
JOINTS = "/hsr/joint_states"
PERIOD_NS = 100_000_000  # 10 Hz
H, W = 48, 64
TASK = "grasp the red cup"
needs_lerobot = pytest.mark.skipif(
    os.environ.get("DART_SKIP_LEROBOT") == "1", reason="DART_SKIP_LEROBOT=1: no LeRobot venv"
)


def frame_image(k: int) -> np.ndarray:
    """A smooth picture with a bright square whose place says which frame it is."""
    yy, xx = np.mgrid[0:H, 0:W]
    image = np.stack([xx * 3, yy * 4, np.full_like(xx, 60)], axis=-1).astype(np.float64)
    r, c = 4 + (k * 7) % (H - 16), 4 + (k * 11) % (W - 16)
    image[r : r + 12, c : c + 12] = (250, 240, 40)
    return image.clip(0, 255).astype(np.uint8)


def joint_msg(ns: int, pose):
    return TYPESTORE.types["sensor_msgs/msg/JointState"](
        header=_header(ns, "base_footprint"), name=["base_x", "base_y", "base_theta", "arm"],
        position=np.array([*pose, 0.5]), velocity=np.zeros(4), effort=np.zeros(4),
    )  # fmt: skip


def make_session(path: Path, steps=(6, 4), *, images=True, joints=True, seed=0) -> list[dict]:
    """A recorder session; returns per episode what its frames must export to."""
    rng = np.random.default_rng(seed)
    path.mkdir(parents=True)
    truth, records, k = [], [], 20 * seed  # k numbers the pictures: new ones per seed
    for index, n in enumerate(steps):
        bag, start = path / f"episode_{index:04d}", (index + 1) * 1000 * 10**9 + 7
        ep = {"images": [], "labels": [], "executed": [], "poses": [], "success": index == 0}
        with BagWriter(bag, "mcap") as out:
            out.write(SIGMA, start, sigma_msg(SIGMA_A))
            for i in range(n + 1):  # n answered frames, then the terminal observation
                ns, done = start + i * PERIOD_NS, i == n
                pose = (0.1 * i, -0.05 * i + index, 0.01 * i)
                if images:
                    out.write(IMAGE, ns, image_msg(ns, frame_image(k)))
                if joints:
                    out.write(JOINTS, ns, joint_msg(ns, pose))
                out.write(EPISODE, ns, status_msg(
                    {"episode": index, "seed": index, "step": i, "done": done,
                     "success": done and ep["success"], "goal_visible": done,
                     "path_clear": done, "stamp": ns}))  # fmt: skip
                if done:
                    continue
                label = rng.uniform(-0.2, 0.2, 3)
                executed = label + rng.normal(0, 0.02, 3)
                out.write(LABEL, ns + 2000, twist_msg(ns, label))
                out.write(EXECUTED, ns + 3000, twist_msg(ns, executed))
                ep["images"].append(frame_image(k))
                ep["labels"].append(label)
                ep["executed"].append(executed)
                ep["poses"].append(pose)
                k += 1
            k += 1  # the terminal image is no frame
        truth.append({key: np.array(v) if key != "success" else v for key, v in ep.items()})
        records.append(EpisodeRecord(
            episode=index, dir=bag.name, seed=index, steps=n, success=ep["success"],
            mode="gaussian", sigma=SIGMA_A.ravel().tolist(), status="complete"))  # fmt: skip
    write_manifest(path, Manifest(session=path.name, storage="mcap", episodes=records))
    return truth


def run_export(*args, check=True) -> subprocess.CompletedProcess:
    """The installed console script, as `ros2 run dart_trainer export` runs it."""
    proc = subprocess.run(["ros2", "run", "dart_trainer", "export", *map(str, args)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    truth = make_session(root / "s1", steps=(6, 4)) + make_session(root / "s2", (5,), seed=1)
    return root, truth


@pytest.fixture(scope="module")
def lerobot_out(recorded):
    root, _ = recorded
    out = root / "lerobot"
    proc = run_export("--format", "lerobot", "--task", TASK, root / "s1", root / "s2", out)
    assert "3 episodes, 15 frames at 10 fps" in proc.stdout
    return out


def test_lerobot_layout(lerobot_out, recorded):
    _, truth = recorded
    info = json.loads((lerobot_out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 15, 1)
    head = info["features"]["observation.images.head"]
    assert head["dtype"] == "video" and head["shape"] == [H, W, 3]
    assert head["info"]["video.codec"] == "av1" and head["info"]["video.fps"] == 10
    assert info["features"]["observation.state"]["names"] == ["base_x", "base_y", "base_theta"]
    data = pq.read_table(lerobot_out / "data/chunk-000/file-000.parquet").to_pydict()
    labels = np.concatenate([t["labels"] for t in truth])
    np.testing.assert_allclose(data["action"], labels, atol=1e-6)
    executed = np.concatenate([t["executed"] for t in truth])
    np.testing.assert_allclose(data["action.executed"], executed, atol=1e-6)
    np.testing.assert_allclose(data["sigma"], np.tile(SIGMA_A.ravel(), (15, 1)), rtol=1e-6)
    assert data["episode_index"] == [0] * 6 + [1] * 4 + [2] * 5
    assert data["frame_index"][6:10] == [0, 1, 2, 3] and data["index"] == list(range(15))
    episodes = pq.read_table(lerobot_out / "meta/episodes/chunk-000/file-000.parquet")
    episodes = episodes.to_pydict()
    assert episodes["length"] == [6, 4, 5]
    assert episodes["dart/source"] == ["s1/episode_0000", "s1/episode_0001", "s2/episode_0000"]
    assert episodes["videos/observation.images.head/from_timestamp"] == [0.0, 0.6, 1.0]
    stats = json.loads((lerobot_out / "meta/stats.json").read_text())
    np.testing.assert_allclose(stats["action"]["mean"], labels.mean(axis=0), atol=1e-6)
    assert stats["action"]["count"] == [15]
    # the video holds the frames in order (lossy: near, and nearer than any other frame)
    frames = read_frames(lerobot_out / "videos/observation.images.head/chunk-000/file-000.mp4")
    images = np.concatenate([t["images"] for t in truth]).astype(float)
    assert frames.shape == images.shape
    errors = np.abs(frames[:, None].astype(float) - images[None]).mean(axis=(2, 3, 4))
    assert (errors.argmin(axis=1) == np.arange(15)).all()
    assert errors.diagonal().max() < 6, errors.diagonal()


def test_robomimic_layout(recorded):
    root, truth = recorded
    out = root / "demo.hdf5"
    proc = run_export("--format", "robomimic", root / "s1", root / "s2", out)
    assert "3 demos, 15 frames at 10 fps" in proc.stdout
    with h5py.File(out) as f:
        data = f["data"]
        assert data.attrs["total"] == 15
        assert json.loads(data.attrs["env_args"])["env_kwargs"]["fps"] == 10
        assert sorted(data) == ["demo_0", "demo_1", "demo_2"]
        for i, t in enumerate(truth):
            demo = data[f"demo_{i}"]
            assert demo.attrs["num_samples"] == len(t["labels"])
            np.testing.assert_allclose(demo["actions"][:], t["labels"], atol=1e-6)
            np.testing.assert_allclose(demo["actions_executed"][:], t["executed"], atol=1e-6)
            np.testing.assert_array_equal(demo["obs/head_image"][:], t["images"])
            np.testing.assert_allclose(demo["obs/base_pose"][:], t["poses"], atol=1e-6)
            np.testing.assert_array_equal(demo["next_obs/head_image"][0], t["images"][1])
            assert demo["dones"][:].tolist() == [0] * (len(t["labels"]) - 1) + [1]
            assert demo["rewards"][-1] == float(t["success"])
        assert [n.decode() for n in f["mask/train"][:]] == ["demo_0", "demo_1", "demo_2"]


# --- read back with LeRobot and robomimic themselves -------------------------------------

LEROBOT_READER = r"""
import json, sys
import torch
# PyPI's torchvision is a CUDA build; next to the CPU torch its C ops do not load, and its
# import dies registering fakes for two of them: define their schemas (they are never run).
lib = torch.library.Library("torchvision", "DEF")
for op in ("nms", "qnms"):
    lib.define(op + "(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root, picks = sys.argv[1], json.loads(sys.argv[2])
ds = LeRobotDataset("dart_teleop/export", root=root, video_backend="pyav")
items = [ds[i] for i in range(len(ds))]
# a horizon of 2 actions: the next frame's label, padded past the episode's end
ahead = LeRobotDataset("dart_teleop/export", root=root, video_backend="pyav",
                       delta_timestamps={"action": [0.0, 1 / ds.fps]})
ends = [int(e["dataset_to_index"]) - 1 for e in ds.meta.episodes]
print(json.dumps({
    "frames": len(ds), "episodes": ds.num_episodes, "fps": ds.fps,
    "ahead": [ahead[i]["action"].tolist() for i in range(len(ds))],
    "ahead_pad": [ahead[i]["action_is_pad"].tolist() for i in range(len(ds))],
    "ends": ends,
    "tasks": sorted({it["task"] for it in items}),
    "episode_index": [int(it["episode_index"]) for it in items],
    "action": [it["action"].tolist() for it in items],
    "executed": [it["action.executed"].tolist() for it in items],
    "state": [it["observation.state"].tolist() for it in items],
    "sigma": [it["sigma"].tolist() for it in items],
    "images": {i: (items[i]["observation.images.head"] * 255).round().byte()
               .permute(1, 2, 0).tolist() for i in picks},
}))
"""

ROBOMIMIC_READER = r"""
import json, sys
import robomimic.utils.obs_utils as ObsUtils
from robomimic.utils.dataset import SequenceDataset
ObsUtils.initialize_obs_utils_with_obs_specs(
    {"obs": {"rgb": ["head_image"], "low_dim": ["base_pose"]}})
ds = SequenceDataset(sys.argv[1], obs_keys=("head_image", "base_pose"),
                     dataset_keys=("actions", "rewards", "dones"), load_next_obs=True,
                     seq_length=1, hdf5_cache_mode=None, hdf5_normalize_obs=False)
items = [ds[i] for i in range(len(ds))]
print(json.dumps({
    "frames": len(ds), "demos": ds.n_demos,
    "actions": [it["actions"][0].tolist() for it in items],
    "pose": [it["obs"]["base_pose"][0].tolist() for it in items],
    "image_sum": [float(it["obs"]["head_image"][0].sum()) for it in items],
}))
"""


@pytest.fixture(scope="module")
def venv_python():
    """The LeRobot venv's python, created on demand (minutes the first time on a machine)."""
    proc = subprocess.run([str(ROOT / "launch_scripts/lerobot_venv.sh")], capture_output=True,
                          text=True, timeout=1500)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout.strip().splitlines()[-1]


def _read_with(python: str, script: str, *args) -> dict:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1",
           "PYTHONPATH": "", "HF_HOME": str(Path(args[0]).parent / "hf_home")}  # fmt: skip
    proc = subprocess.run([python, "-c", script, *map(str, args)], capture_output=True,
                          text=True, timeout=300, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _lerobot_matches(got: dict, truth: list[dict], picks: list[int]) -> None:
    """What LeRobot read is what went into the bags, episode boundaries included."""
    assert (got["frames"], got["episodes"], got["fps"]) == (15, 3, 10)
    assert got["tasks"] == [TASK]
    assert got["episode_index"] == [0] * 6 + [1] * 4 + [2] * 5
    cat = {key: np.concatenate([t[key] for t in truth]) for key in truth[0] if key != "success"}
    np.testing.assert_allclose(got["action"], cat["labels"], atol=1e-6)
    np.testing.assert_allclose(got["executed"], cat["executed"], atol=1e-6)
    np.testing.assert_allclose(got["state"], cat["poses"], atol=1e-6)
    np.testing.assert_allclose(got["sigma"], np.tile(SIGMA_A.ravel(), (15, 1)), rtol=1e-6)
    lengths = np.cumsum([len(t["labels"]) for t in truth])
    assert got["ends"] == (lengths - 1).tolist()
    for i, (ahead, pad) in enumerate(zip(got["ahead"], got["ahead_pad"], strict=True)):
        assert pad == [False, i in got["ends"]]
        if i not in got["ends"]:
            np.testing.assert_allclose(ahead[1], cat["labels"][i + 1], atol=1e-6)
    for i in picks:
        decoded = np.array(got["images"][str(i)], dtype=float)
        errors = np.abs(decoded[None] - cat["images"].astype(float)).mean(axis=(1, 2, 3))
        assert errors.argmin() == i and errors[i] < 6, errors


@needs_lerobot
def test_lerobot_reads_the_export(lerobot_out, recorded, venv_python):
    _, truth = recorded
    picks = [0, 5, 6, 14]  # the first and last frames of episode 0, episode 1's first, the last
    got = _read_with(venv_python, LEROBOT_READER, lerobot_out, json.dumps(picks))
    _lerobot_matches(got, truth, picks)


@needs_lerobot
def test_lerobot_reads_episodes_split_over_files(recorded, venv_python, monkeypatch, tmp_path):
    """Past LeRobot's file size limits each episode begins a new data and video file."""
    from dart_trainer.export import cli, lerobot

    root, truth = recorded
    monkeypatch.setattr(lerobot, "DATA_FILE_MB", 1e-6)
    monkeypatch.setattr(lerobot, "VIDEO_FILE_MB", 1e-6)
    out = tmp_path / "split"
    cli.export("lerobot", [root / "s1", root / "s2"], out, task=TASK)
    assert sorted(p.name for p in (out / "data/chunk-000").iterdir()) == [
        "file-000.parquet", "file-001.parquet", "file-002.parquet"]  # fmt: skip
    videos = out / "videos/observation.images.head/chunk-000"
    assert len(list(videos.iterdir())) == 3
    got = _read_with(venv_python, LEROBOT_READER, out, json.dumps([5, 6, 14]))
    _lerobot_matches(got, truth, [5, 6, 14])


@needs_lerobot
def test_robomimic_reads_the_export(recorded, venv_python):
    root, truth = recorded
    out = root / "rm.hdf5"
    run_export("--format", "robomimic", root / "s1", root / "s2", out)
    got = _read_with(venv_python, ROBOMIMIC_READER, out)
    assert (got["frames"], got["demos"]) == (15, 3)
    cat = {key: np.concatenate([t[key] for t in truth]) for key in ("labels", "poses", "images")}
    np.testing.assert_allclose(got["actions"], cat["labels"], atol=1e-6)
    np.testing.assert_allclose(got["pose"], cat["poses"], atol=1e-6)
    # SequenceDataset hands out the stored pixels (robomimic scales them in training)
    np.testing.assert_array_equal(got["image_sum"], cat["images"].sum(axis=(1, 2, 3)))


@pytest.mark.graph
@needs_lerobot
def test_a_session_recorded_by_the_graph(tmp_path, venv_python):
    """The real sim, teleop, injector and recorder record 2 episodes; LeRobot reads back what
    the project's own dataset reader reads from those bags."""
    from dart_trainer.dataset import load_session

    proc = subprocess.run(["ros2", "run", "dart_bringup", "collect", "--episodes", "2",
                           "--horizon", "8", "--data-dir", tmp_path, "--session", "s"],
                          capture_output=True, text=True, timeout=180)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = load_session(tmp_path / "s")
    n = len(data)
    assert n >= 2 * 8 and not np.isnan(data.poses).any()
    run_export("--format", "lerobot", tmp_path / "s", tmp_path / "out")
    picks = [0, n - 1]
    got = _read_with(venv_python, LEROBOT_READER, tmp_path / "out", json.dumps(picks))
    assert (got["frames"], got["episodes"], got["fps"]) == (n, 2, 10)
    assert got["episode_index"] == data.episode.tolist()
    np.testing.assert_allclose(got["action"], data.labels, atol=1e-6)
    np.testing.assert_allclose(got["executed"], data.executed, atol=1e-6)
    np.testing.assert_allclose(got["state"], data.poses, atol=1e-6)
    np.testing.assert_allclose(got["sigma"], data.sigma.reshape(n, 9), atol=1e-9)
    for i in picks:
        decoded = np.array(got["images"][str(i)], dtype=float)
        assert np.abs(decoded - data.images[i]).mean() < 4


# --- bad input: exit 2, one line naming the field and what was expected -------------------


def test_no_bags(tmp_path):
    (tmp_path / "empty").mkdir()
    proc = run_export("--format", "lerobot", tmp_path / "empty", tmp_path / "out", check=False)
    assert proc.returncode == 2
    assert "SESSION" in proc.stderr and "no episodes" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_bag_without_images(tmp_path):
    make_session(tmp_path / "s", steps=(3,), images=False)
    proc = run_export("--format", "lerobot", tmp_path / "s", tmp_path / "out", check=False)
    assert proc.returncode == 2
    assert "observation.images.head" in proc.stderr and "expected at least one" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_bag_without_joint_states(tmp_path):
    make_session(tmp_path / "s", steps=(3,), joints=False)
    proc = run_export("--format", "robomimic", tmp_path / "s", tmp_path / "o.hdf5", check=False)
    assert proc.returncode == 2
    assert "observation.state" in proc.stderr and "base_x" in proc.stderr


def test_out_exists(tmp_path):
    make_session(tmp_path / "s", steps=(2,))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("mine")
    proc = run_export("--format", "lerobot", tmp_path / "s", tmp_path / "out", check=False)
    assert proc.returncode == 2
    assert "OUT" in proc.stderr and "--force" in proc.stderr
    assert (tmp_path / "out" / "keep.txt").read_text() == "mine"
    run_export("--format", "lerobot", "--force", tmp_path / "s", tmp_path / "out")
    assert not (tmp_path / "out" / "keep.txt").exists()
    assert json.loads((tmp_path / "out/meta/info.json").read_text())["total_frames"] == 2


def test_unknown_format_and_missing_out(tmp_path):
    proc = run_export("--format", "rlds", tmp_path, tmp_path / "o", check=False)
    assert proc.returncode == 2
    assert "--format" in proc.stderr and "'lerobot', 'robomimic'" in proc.stderr
    proc = run_export("--format", "lerobot", tmp_path, check=False)
    assert proc.returncode == 2 and "SESSION... OUT" in proc.stderr


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v"]))
