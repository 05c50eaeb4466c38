"""What the pretrained trunk (dart_trainer.pretrain, built by dart_bringup.pretrain when it is
not cached yet) and the pose input buy the learner, in one process on seed 0's layouts of the
HSR protocol (no ROS; a few minutes of one CPU core).

1. Goal-bay reading: the policy net (PolicyNet, fit) regresses vy = +-0.1 by the goal's bay;
   its sign on the first image of 200 unseen layouts (eval starts 900000..900199) is the
   read-out. Trained (a) on the first images of the protocol's 40 layouts (initial + more
   starts), 200 epochs, no validation; (b) on every frame of the 40 clean expert
   demonstrations from those layouts, early-stopped on the 5 val-phase demonstrations.
2. Behaviour cloning with 40 clean demonstrations: the validation loss on the 5 val-phase
   demonstrations (early stopping, `fit(val=...)`), the MSE to the expert on 20 further
   demonstrations (eval starts), and closed-loop successes from the protocol's 20 eval starts,
   with and without the trunk and the pose input.

    python docs/results/trunk/measure.py > docs/results/trunk/measure.txt
"""

import time

import numpy as np
import torch

from dart_bringup.config import start_seeds
from dart_bringup.pretrain import build_trunk
from dart_trainer.policy_net import PolicyConfig, channel_stats
from dart_trainer.pretrain import TrunkConfig, cached_trunk
from dart_trainer.training import TrainConfig, fit, predict
from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert

SEED, HORIZON = 0, 120  # the paper profile's


def first_images(env, seeds):
    """(first images, bay 1 left / 0 right) of the layouts of `seeds`."""
    images, bays = [], []
    for seed in seeds:
        observation = env.reset(seed)
        images.append(observation.image.copy())
        bays.append(int(observation.object_poses[0, 1] >= 0))
    return np.stack(images), np.array(bays)


def collect_posed(env, expert, seeds):
    """Clean expert demonstrations as screen.collect records them, plus each frame's base
    pose and goal bay: (images, labels, episode index, poses, bays, successes)."""
    images, labels, episodes, poses, bays, successes = [], [], [], [], [], 0
    for k, seed in enumerate(seeds):
        observation = env.reset(seed)
        while True:
            label = expert.act(observation.base_pose, observation.object_poses)
            images.append(observation.image.copy())
            labels.append(label)
            episodes.append(k)
            poses.append(observation.base_pose.copy())
            bays.append(int(observation.object_poses[0, 1] >= 0))
            observation, info = env.step(label)
            if info["done"]:
                successes += info["success"]
                break
    return (np.stack(images), np.array(labels), np.array(episodes), np.array(poses),
            np.array(bays), successes)  # fmt: skip


def closed_loop(env, model, seeds, posed: bool) -> int:
    successes = 0
    for seed in seeds:
        observation = env.reset(seed)
        while True:
            poses = observation.base_pose[None] if posed else None
            observation, info = env.step(predict(model, observation.image[None], poses=poses)[0])
            if info["done"]:
                successes += info["success"]
                break
    return successes


def bay_labels(bays):
    return np.column_stack([np.zeros(len(bays)), 0.1 * (2 * bays - 1), np.zeros(len(bays))])


def main():
    torch.set_num_threads(1)
    start = time.perf_counter()
    trunk = cached_trunk(TrunkConfig(), build=build_trunk)  # the default: built once, cached
    m = trunk.metrics
    print(f"trunk {trunk.key}: {trunk.config.images} renders, held-out goal-bay accuracy "
          f"{m['bay_accuracy']:.3f}, offset error {m['offset_error_m']:.3f} m, occupancy "
          f"{m['occupancy_accuracy']:.3f} (majority {m['occupancy_base_rate']:.3f}); built in "
          f"{m['render_s'] + m['train_s']:.0f} s ({m['renders_per_s']:.0f} renders/s)")  # fmt: skip
    train_seeds = start_seeds(SEED, "initial", 10) + start_seeds(SEED, "more", 30)
    val_seeds, eval_seeds = start_seeds(SEED, "val", 5), start_seeds(SEED, "eval", 20)
    test_seeds = start_seeds(SEED, "eval", 200)
    with HsrClutterEnv(horizon=HORIZON) as env:
        expert = Expert(limits=env.action_limits)
        test_images, test_bays = first_images(env, test_seeds)
        first, first_bays = first_images(env, train_seeds)
        demo = collect_posed(env, expert, train_seeds)
        val = collect_posed(env, expert, val_seeds)
        test = collect_posed(env, expert, eval_seeds[:20])
        print(
            f"data: {len(demo[0])} frames of 40 demonstrations ({demo[5]}/40 successes), "
            f"{len(val[0])} val frames, {len(test[0])} test frames; {len(test_images)} test "
            f"layouts ({test_bays.mean():.2f} left); {time.perf_counter() - start:.0f} s"
        )
        mean, std = channel_stats(demo[0][::4])
        scratch = PolicyConfig(mean=mean, std=std)  # fit's default: the data's statistics

        print("\n1. goal bay from the first image (accuracy on 200 unseen layouts)")
        for name, config in (("scratch", scratch), ("trunk", trunk.policy_config())):
            for frozen in (False, True) if name == "trunk" else (False,):
                tc = TrainConfig(epochs=200, val_fraction=0, patience=None, seed=SEED,
                                 progress=False, freeze_trunk=frozen)  # fmt: skip
                model, _ = fit(first, bay_labels(first_bays), np.arange(40), tc, config)
                acc_a = np.mean((predict(model, test_images)[:, 1] > 0) == test_bays)
                tc = TrainConfig(epochs=30, seed=SEED, progress=False, freeze_trunk=frozen)
                model, _ = fit(demo[0], bay_labels(demo[4]), demo[2], tc, config,
                               val=(val[0], bay_labels(val[4]), None))  # fmt: skip
                acc_b = np.mean((predict(model, test_images)[:, 1] > 0) == test_bays)
                label = name + (" (frozen)" if frozen else "")
                print(f"  {label:16s} (a) 40 first images: {acc_a:.3f}   (b) all frames of 40 "
                      f"demos: {acc_b:.3f}", flush=True)  # fmt: skip

        print("\n2. BC with 40 clean demonstrations (val: 5 val-phase demos; test: 20 more "
              "demos; success: 20 eval starts)")  # fmt: skip
        variants = (
            ("scratch", scratch, False),
            ("scratch + pose", PolicyConfig(mean=mean, std=std, pose_input=True), False),
            ("trunk", trunk.policy_config(), False),
            ("trunk + pose", trunk.policy_config(pose_input=True), False),
            ("trunk + pose, frozen", trunk.policy_config(pose_input=True), True),
        )
        for name, config, frozen in variants:
            t = time.perf_counter()
            tc = TrainConfig(epochs=30, seed=SEED, progress=False, freeze_trunk=frozen)
            model, report = fit(demo[0], demo[1], demo[2], tc, config, poses=demo[3],
                                val=(val[0], val[1], val[3]))  # fmt: skip
            test_mse = np.mean((predict(model, test[0], poses=test[3]) - test[1]) ** 2)
            wins = closed_loop(env, model, eval_seeds, config.pose_input)
            print(f"  {name:22s} val loss {report.best_val_loss:.5f} (epoch "
                  f"{report.best_epoch + 1}/{report.epochs_run}), test MSE {test_mse:.5f}, "
                  f"success {wins}/20  [{time.perf_counter() - t:.0f} s]", flush=True)  # fmt: skip
    print(f"\ntotal {time.perf_counter() - start:.0f} s on {torch.get_num_threads()} thread")


if __name__ == "__main__":
    main()
