"""Training samples per second of `fit` versus a bare torch loop, measured in the same run.

Both train the same PolicyNet (same initial weights) with the same AdamW and batch size on
synthetic 128x128 images downsampled to 64x64. The bare loop gets the training images already
preloaded onto the device and does nothing but shuffled gather + step; `fit` is timed whole:
its own preloading, the split, validation once per epoch and early-stopping bookkeeping
(patience off so both run every epoch).

The target's baseline is fit's job written by hand, timed whole as fit is: from the same
uint8 images, convert the training and held-out episodes' images with fit's own `preload`,
run the bare loop, and compute the held-out loss after every epoch, as fit must for its early
stopping. What it measures is fit's own overhead: its checks, split, bookkeeping and
best-weights copies. Reported beside, without a target: the bare loop alone (the issue's
first baseline; it skips the conversion and the validation that fit cannot), and the job by
hand with the input converted in plain torch (float, area-average, normalise, 256 images at
a time). Runs alternate so all see the same machine load; the best of each is compared.
Target: fit / by hand >= 0.9; exit 1 when missed. `--json PATH` writes the rows for
benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/trainer_throughput.py [--device cuda]
"""

import argparse
import time
from dataclasses import replace

import numpy as np
import torch
import torch.nn.functional as F
from bench_result import add_json_argument, finish, row

from dart_trainer.policy_net import PolicyConfig, PolicyNet
from dart_trainer.training import TrainConfig, fit, preload, split_episodes

TARGET = 0.9  # issue 12


def synthetic(n: int, size: int, episodes: int, seed: int = 0):
    """Images with a coloured square whose position and colour give the label."""
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 40, size=(n, size, size, 3), dtype=np.uint8)
    blob = size // 8
    rows, cols = rng.integers(0, size - blob, size=(2, n))
    green = rng.integers(0, 256, size=n)
    for i in range(n):
        images[i, rows[i] : rows[i] + blob, cols[i] : cols[i] + blob] = (230, green[i], 40)
    span = size - blob
    labels = 0.18 * np.stack([2 * cols / span - 1, 2 * rows / span - 1, 2 * green / 255 - 1], 1)
    ids = np.repeat(np.arange(episodes), -(-n // episodes))[:n]
    return images, labels, ids


def plain_input(images: np.ndarray, policy_config, device, index) -> torch.Tensor:
    """uint8 images[index] (N, H, W, 3) -> the net's normalised float input, in plain torch
    (256 at a time: float, area-average, normalise)."""
    images = images[index]
    (H, _), (h, _) = policy_config.image_size, policy_config.input_size
    mean = torch.tensor(policy_config.mean, device=device).view(1, 3, 1, 1)
    std = torch.tensor(policy_config.std, device=device).view(1, 3, 1, 1)
    parts = []
    for i in range(0, len(images), 256):
        x = torch.from_numpy(images[i : i + 256]).to(device).permute(0, 3, 1, 2).float() / 255
        parts.append((F.avg_pool2d(x, H // h) - mean) / std)
    # Stored channels-last, as fit's preload stores it (the net runs fastest on it): the
    # comparison is of the work done, not of the memory layout.
    return torch.cat(parts).contiguous(memory_format=torch.channels_last)


def hand_job(images, labels, train, held_out, policy_config, config: TrainConfig,
             convert=None) -> float:  # fmt: skip
    """Training samples per second of fit's job written by hand, timed whole as fit is: from
    the same uint8 images, convert the training and held-out episodes' images (`convert`:
    fit's own preload by default, or plain_input), then train, computing the held-out loss
    after every epoch (what early stopping needs)."""
    device = torch.device(config.device)
    convert = convert or preload
    start = time.perf_counter()
    x = convert(images, policy_config, device, train)
    y = torch.from_numpy(labels[train].astype(np.float32)).to(device)
    val = (convert(images, policy_config, device, held_out),
           torch.from_numpy(labels[held_out].astype(np.float32)).to(device))  # fmt: skip
    loop(x, y, policy_config, config, val)
    return len(x) * config.epochs / (time.perf_counter() - start)


def bare_loop(x, y, policy_config, config: TrainConfig) -> float:
    """Samples per second of the plainest loop over preloaded tensors."""
    start = time.perf_counter()
    loop(x, y, policy_config, config)
    return len(x) * config.epochs / (time.perf_counter() - start)


def loop(x, y, policy_config, config: TrainConfig, val=None) -> None:
    """config.epochs of shuffled batches and steps on x, y; with `val` (x, y), the loss on
    them after every epoch too, in eval mode."""
    device = torch.device(config.device)
    torch.manual_seed(config.seed)
    model = PolicyNet(policy_config).to(device).train()
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    for _ in range(config.epochs):
        order = torch.randperm(len(x), device=device)
        for i in range(0, len(x), config.batch_size):
            batch = order[i : i + config.batch_size]
            optimizer.zero_grad(set_to_none=True)
            loss = F.mse_loss(model(x[batch]), y[batch])
            loss.backward()
            optimizer.step()
        if val is not None:
            model.eval()
            with torch.inference_mode():
                total = sum(F.mse_loss(model(val[0][i : i + config.eval_batch_size]),
                                       val[1][i : i + config.eval_batch_size], reduction="sum")
                            for i in range(0, len(val[0]), config.eval_batch_size))  # fmt: skip
            float(total)  # fit reads each epoch's validation loss
            model.train()
    loss.item()  # waits for the device to finish


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--images", type=int, default=4000)
    parser.add_argument("--size", type=int, default=128, help="image height and width")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5, help="alternating runs of each")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=0, help="torch threads; 0: default")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    images, labels, ids = synthetic(args.images, args.size, args.episodes)
    policy_config = PolicyConfig(image_size=(args.size, args.size))
    config = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        patience=None,
        progress=False,
        device=args.device,
    )
    # The bare loop trains on the same training episodes, preloaded once outside the timing.
    train_episodes, val_episodes = split_episodes(ids, config.val_fraction, config.seed)
    train = np.flatnonzero(np.isin(ids, train_episodes))
    held_out = np.flatnonzero(np.isin(ids, val_episodes))
    x = preload(images, policy_config, args.device, train)
    y = torch.from_numpy(labels[train].astype(np.float32)).to(args.device)

    warm = replace(config, epochs=1)
    bare_loop(x[:512], y[:512], policy_config, warm)
    hand_job(images[:640], labels[:640], train[train < 640], held_out[held_out < 640],
             policy_config, warm)  # fmt: skip
    fit(images[:640], labels[:640], ids[:640], warm, policy_config)

    bare, hand, plain, fitted, steps = [], [], [], [], []
    job = (images, labels, train, held_out, policy_config, config)
    for _ in range(args.repeats):
        bare.append(bare_loop(x, y, policy_config, config))
        hand.append(hand_job(*job))
        plain.append(hand_job(*job, convert=plain_input))
        _, report = fit(images, labels, ids, config, policy_config)
        fitted.append(report.samples_per_s)
        # The same fit without its preload and validation: its training steps alone.
        train_s = report.wall_s - report.preload_s - report.val_s
        steps.append(report.n_train_samples * report.epochs_run / train_s)
    ratio = max(fitted) / max(hand)
    print(
        f"device {args.device}, torch threads {torch.get_num_threads()}, {args.images} images "
        f"{args.size}x{args.size} -> {policy_config.input_size[0]}x{policy_config.input_size[1]}, "
        f"{len(train)} training samples x {args.epochs} epochs, batch {args.batch_size}, "
        f"{len(held_out)} validation samples"
    )
    for name, runs in (("bare loop", bare), ("by hand", hand), ("by hand, plain input", plain),
                       ("fit", fitted)):  # fmt: skip
        print(f"{name:>20} samples/s: best {max(runs):8.1f}  runs {[round(v) for v in runs]}")
    print(
        f"(fit includes its preload {report.preload_s:.2f} s and validation of "
        f"{report.n_val_samples} samples per epoch, {report.val_s:.2f} s in all, of "
        f"{report.wall_s:.2f} s)"
    )
    print(f"fit's steps samples/s: best {max(steps):8.1f}  runs {[round(v) for v in steps]}  "
          f"(without preload and validation: {max(steps) / max(bare):.3f} of bare)")  # fmt: skip
    print(f"ratio fit/bare without validation: {max(fitted) / max(bare):.3f} (no target)")
    ok = ratio >= TARGET
    print(f"ratio fit/by hand with plain torch input: {max(fitted) / max(plain):.3f} (no target)")
    print(f"ratio fit/by hand: {ratio:.3f}  (target >= {TARGET}: "
          f"{'met' if ok else 'NOT met'})")  # fmt: skip
    unit = "samples/s"
    return finish(args, [
        row(f"fit() training samples/s, {args.device} (vs fit's job by hand: preload, the bare "
            "loop, validation every epoch)", max(fitted), max(hand), unit=unit, target=TARGET,
            op=">="),
        row(f"fit() training samples/s, {args.device} (vs a bare torch loop, no validation)",
            max(fitted), max(bare), unit=unit),
        row(f"fit() training samples/s, {args.device} (vs fit's job by hand, input converted in "
            "plain torch)", max(fitted), max(plain), unit=unit),
        row(f"fit() training steps alone, {args.device} (vs bare torch loop)", max(steps),
            max(bare), unit=unit),
    ])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
