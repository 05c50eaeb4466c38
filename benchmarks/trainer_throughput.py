"""Training samples per second of `fit` versus a bare torch loop, measured in the same run.

Both train the same PolicyNet (same initial weights) with the same AdamW and batch size on
synthetic 128x128 images downsampled to 64x64. The bare loop gets the training images already
preloaded onto the device and does nothing but shuffled gather + step; `fit` is timed whole:
its own preloading, the split, validation once per epoch and early-stopping bookkeeping
(patience off so both run every epoch). Runs alternate (bare, fit, bare, fit, ...) so both see
the same machine load; the best of each is compared. Target: fit / bare >= 0.9; exit 1 when
missed. `--json PATH` writes the rows for benchmarks/run_all.py (bench_result.py).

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


def bare_loop(x, y, policy_config, config: TrainConfig) -> float:
    """Samples per second of the plainest loop over preloaded tensors."""
    device = torch.device(config.device)
    torch.manual_seed(config.seed)
    model = PolicyNet(policy_config).to(device).train()
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    start = time.perf_counter()
    for _ in range(config.epochs):
        order = torch.randperm(len(x), device=device)
        for i in range(0, len(x), config.batch_size):
            batch = order[i : i + config.batch_size]
            optimizer.zero_grad(set_to_none=True)
            loss = F.mse_loss(model(x[batch]), y[batch])
            loss.backward()
            optimizer.step()
    loss.item()  # waits for the device to finish
    return len(x) * config.epochs / (time.perf_counter() - start)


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
    train_episodes, _ = split_episodes(ids, config.val_fraction, config.seed)
    train = np.flatnonzero(np.isin(ids, train_episodes))
    x = preload(images, policy_config, args.device, train)
    y = torch.from_numpy(labels[train].astype(np.float32)).to(args.device)

    warm = replace(config, epochs=1)
    bare_loop(x[:512], y[:512], policy_config, warm)
    fit(images[:640], labels[:640], ids[:640], warm, policy_config)

    bare, fitted, steps = [], [], []
    for _ in range(args.repeats):
        bare.append(bare_loop(x, y, policy_config, config))
        _, report = fit(images, labels, ids, config, policy_config)
        fitted.append(report.samples_per_s)
        # The same fit without its preload and validation: its training steps alone.
        train_s = report.wall_s - report.preload_s - report.val_s
        steps.append(report.n_train_samples * report.epochs_run / train_s)
    ratio = max(fitted) / max(bare)
    print(
        f"device {args.device}, torch threads {torch.get_num_threads()}, {args.images} images "
        f"{args.size}x{args.size} -> {policy_config.input_size[0]}x{policy_config.input_size[1]}, "
        f"{len(train)} training samples x {args.epochs} epochs, batch {args.batch_size}"
    )
    print(f"bare loop  samples/s: best {max(bare):8.1f}  runs {[round(v) for v in bare]}")
    print(f"fit        samples/s: best {max(fitted):8.1f}  runs {[round(v) for v in fitted]}")
    print(
        f"(fit includes its preload {report.preload_s:.2f} s and validation of "
        f"{report.n_val_samples} samples per epoch, {report.val_s:.2f} s in all, of "
        f"{report.wall_s:.2f} s)"
    )
    print(f"fit's steps samples/s: best {max(steps):8.1f}  runs {[round(v) for v in steps]}  "
          f"(without preload and validation: {max(steps) / max(bare):.3f} of bare)")  # fmt: skip
    ok = ratio >= TARGET
    print(f"ratio fit/bare: {ratio:.3f}  (target >= {TARGET}: {'met' if ok else 'NOT met'})")
    figure = f"fit() training samples/s, {args.device} (vs bare torch loop)"
    steps_figure = f"fit() training steps alone, {args.device} (vs bare torch loop)"
    return finish(args, [row(figure, max(fitted), max(bare), unit="samples/s", target=TARGET,
                             op=">="),
                         row(steps_figure, max(steps), max(bare), unit="samples/s")])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
