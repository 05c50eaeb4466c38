"""Recorded episodes as one HDF5 file in robomimic's dataset layout (docs/datasets/overview.md).

    data                      attrs: total (frames), env_args (JSON: env_name, env_type,
                              env_kwargs)
      demo_N                  one per bag, in export order; attrs: num_samples, dart_source,
                              dart_success
        actions     (n, 3)    the clean label [vx, vy, wz]: what a policy learns
        rewards     (n,)      1 on the last frame of a successful episode, else 0
        dones       (n,)      1 on the last frame
        states      (n, 3)    the base pose (robomimic wants the sim state here; ours is not
                              a MuJoCo state vector, so it holds the observation state)
        obs/head_image (n, H, W, 3) uint8, obs/base_pose (n, 3)
        next_obs/...          the next frame's obs (the last frame repeats itself)
        actions_executed (n, 3), sigma (n, 9): DART's extra columns (robomimic ignores them)
    mask/train                every demo name (a filter key)

env_type 2 is robomimic's GYM type; robomimic cannot build this environment, the dataset is for
its offline readers (SequenceDataset). Images are gzip-compressed, chunked per frame.
"""

import json
from pathlib import Path

import h5py
import numpy as np

ENV_TYPE_GYM = 2
IMAGE_KEY = "head_image"
STATE_KEY = "base_pose"


def write_robomimic(episodes, out: Path, *, fps: int, task: str) -> dict:
    """Write the episodes (ExportEpisode) to the HDF5 file `out`; returns a summary."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    total, demos = 0, []
    with h5py.File(out, "w") as f:
        data = f.create_group("data")
        for index, ep in enumerate(episodes):
            name = f"demo_{index}"
            demo = data.create_group(name)
            n = len(ep)
            demo.attrs["num_samples"] = n
            demo.attrs["dart_source"] = ep.source
            demo.attrs["dart_success"] = bool(ep.success)
            demo.create_dataset("actions", data=ep.action.astype(np.float64))
            demo.create_dataset("actions_executed", data=ep.executed.astype(np.float64))
            demo.create_dataset("sigma", data=ep.sigma.astype(np.float64))
            demo.create_dataset("states", data=ep.state.astype(np.float64))
            rewards, dones = np.zeros(n), np.zeros(n, dtype=np.int64)
            dones[-1] = 1
            rewards[-1] = float(ep.success)
            demo.create_dataset("rewards", data=rewards)
            demo.create_dataset("dones", data=dones)
            following = np.minimum(np.arange(n) + 1, n - 1)
            for group, pick in (("obs", slice(None)), ("next_obs", following)):
                obs = demo.create_group(group)
                obs.create_dataset(IMAGE_KEY, data=ep.images[pick], compression="gzip",
                                   chunks=(1, *ep.images.shape[1:]))  # fmt: skip
                obs.create_dataset(STATE_KEY, data=ep.state[pick].astype(np.float64))
            total += n
            demos.append(name)
        if not demos:
            raise ValueError("no episodes to export")
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps({
            "env_name": "dart_teleop/hsr_grasp", "env_type": ENV_TYPE_GYM,
            "env_kwargs": {"fps": fps, "task": task, "action": ["vx", "vy", "wz"]},
        })  # fmt: skip
        f.create_group("mask").create_dataset("train", data=np.array(demos, dtype="S"))
    return {"total": total, "demos": len(demos), "fps": fps}
