"""One DART round from recorded sessions: fit the policy, estimate and scale Sigma.

Paper, Sec. 4.1 and 5.2: the policy is fit on the clean labels of all but a held-out ~20% of
the episodes (by episode); Sigma_hat comes from the policy's errors on the held-out ones,
1/T per trajectory, mean over trajectories; then it is scaled to the anticipated error alpha,
either absolute (`Sigma_alpha = alpha / (T tr Sigma_hat) Sigma_hat`) or relative, the paper's
"alpha = 3": a multiple of `T tr Sigma_hat_1`, the first round's estimate.

Early stopping: on `val_sessions`, demonstrations kept apart for it (never trained on, never
used for Sigma), so that the policy trains on every fitted episode; without them, on a
`val_fraction` of the fitted episodes (TrainConfig), as before.

    ros2 run dart_trainer train --sessions data/demo --out runs/round1 --alpha 3
    ros2 run dart_trainer train --sessions data/demo --val-sessions data/val --out runs/r1
"""

import argparse
import json
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from dart_trainer.checkpoint import save_checkpoint
from dart_trainer.dart_math import estimate_sigma, relative_alpha, scale_sigma
from dart_trainer.dataset import DatasetError, load_session
from dart_trainer.policy_net import PolicyConfig
from dart_trainer.training import TrainConfig, _policy_config, fit, predict, split_episodes

__all__ = ["RoundResult", "learner_config", "train_round"]


@dataclass(frozen=True)
class RoundResult:
    checkpoint: str
    trained_on: list  # "session/episode_NNNN" of the episodes the policy was fit on
    validated_on: list  # the episodes early stopping watched (val_sessions, or a split)
    heldout: list  # the episodes Sigma was estimated on
    sigma_hat: list  # 3x3, the estimate
    sigma: list  # 3x3, scaled to alpha: the noise for the next demonstrations
    alpha: float  # absolute alpha used
    horizon: float  # T: mean length of the held-out episodes
    heldout_mse: float  # mean squared error of the policy on the held-out labels
    train_loss: float
    val_loss: float | None
    train_wall_s: float
    skipped: list = field(default_factory=list)  # "path (status)" of episodes not read
    warnings: list = field(default_factory=list)  # read, but not as recorded should be


def learner_config(trunk: str, pose_input: bool, images) -> PolicyConfig | None:
    """The PolicyConfig of a learner choice; None: fit's default (from scratch, no pose).

    trunk "" learns the conv layers from scratch; "default" starts them from the default
    TrunkConfig's pretrained trunk, any other value from the trunk of that cache key
    (dart_trainer.pretrain). A trunk is only loaded here, never built: one not in the cache
    is a ValueError naming `trunk` and the command that builds it (`ros2 run dart_bringup
    pretrain`; the experiment and the screen build the default one themselves). pose_input
    feeds the base pose to the head. `images` (the fitted ones) give the default
    normalisation without a trunk.
    """
    if trunk:
        from dart_trainer.pretrain import TrunkConfig, cached_trunk, load_trunk

        loaded = cached_trunk(TrunkConfig()) if trunk == "default" else load_trunk(trunk)
        return loaded.policy_config(pose_input=pose_input)
    if not pose_input:
        return None
    default = _policy_config(images, np.arange(len(images)), None, None)
    return replace(default, pose_input=True)


def _names(report, indices) -> list[str]:
    return [f"{Path(report.episodes[i].session).name}/{report.episodes[i].dir}" for i in indices]


def train_round(
    sessions,
    out: Path,
    *,
    alpha: float = 3.0,
    relative: bool = True,
    sigma_reference=None,
    heldout_fraction: float = 0.2,
    train_config: TrainConfig | None = None,
    label_offset: int = 0,
    sigma_history=(),
    overwrite: bool = False,
    val_sessions=(),
    trunk: str = "",
    pose_input: bool = False,
    skip_unreadable: bool = False,
) -> RoundResult:
    """Fit on the non-held-out episodes of `sessions`, estimate and scale Sigma on the rest.

    With `relative`, alpha is a multiple of T tr(sigma_reference), the first round's
    Sigma_hat; without a reference this round's estimate is the first. `heldout_fraction` 0
    fits on everything and estimates nothing (the final policy of the protocol). With
    `val_sessions`, the fit stops early on their episodes and trains on every fitted one.
    `trunk` and `pose_input` choose the learner (learner_config). `skip_unreadable` leaves
    out the episodes whose bags cannot be read (load_session), else they are an error.
    """
    config = train_config or TrainConfig(progress=False)
    data = load_session(sessions, label_offset=label_offset, skip_unreadable=skip_unreadable)
    val = (load_session(val_sessions, label_offset=label_offset,
                        skip_unreadable=skip_unreadable) if val_sessions else None)  # fmt: skip
    if val is not None and not len(val):
        raise ValueError(f"val_sessions {[str(v) for v in val_sessions]} hold no (image, label) "
                         f"pair: {val.report.summary()}")  # fmt: skip
    ids = np.unique(data.episode)
    if heldout_fraction > 0:
        fit_ids, heldout_ids = split_episodes(ids, heldout_fraction, config.seed + 1)
        if not heldout_ids or not fit_ids:
            raise ValueError(
                f"heldout_fraction={heldout_fraction} of {len(ids)} episodes leaves no "
                "episode to fit on or none to estimate Sigma on"
            )
    else:
        fit_ids, heldout_ids = list(ids), []
    mask = np.isin(data.episode, fit_ids)
    policy_config = learner_config(trunk, pose_input, data.images[mask])
    if val is None:
        model, report = fit(data.images[mask], data.labels[mask], data.episode[mask], config,
                            policy_config, poses=data.poses[mask])  # fmt: skip
        validated = _names(data.report, report.val_episodes)
    else:
        model, report = fit(
            data.images[mask],
            data.labels[mask],
            data.episode[mask],
            replace(config, val_fraction=0.0),
            policy_config,
            poses=data.poses[mask],
            val=(val.images, val.labels, val.poses),
        )
        validated = _names(val.report, np.unique(val.episode))

    sigma_hat = sigma = None
    horizon = heldout_mse = 0.0
    used_alpha = alpha
    if heldout_ids:
        pairs, errors = [], []
        for k in heldout_ids:
            rows = data.episode == k
            predicted = predict(model, data.images[rows], poses=data.poses[rows])
            pairs.append((predicted, data.labels[rows]))
            errors.append(predicted - data.labels[rows])
        sigma_hat = estimate_sigma(pairs)
        horizon = float(np.mean([len(p) for p, _ in pairs]))
        heldout_mse = float(np.mean(np.concatenate(errors) ** 2))
        if relative:
            reference = sigma_hat if sigma_reference is None else np.asarray(sigma_reference)
            used_alpha = relative_alpha(alpha, reference, horizon)
        sigma = scale_sigma(sigma_hat, used_alpha, horizon)
    history = [*sigma_history, *([sigma] if sigma is not None else [])]
    path = save_checkpoint(
        out,
        model,
        episodes=_names(data.report, fit_ids),
        sigma_history=history,
        report=report,
        overwrite=overwrite,
    )
    result = RoundResult(
        checkpoint=str(path),
        trained_on=_names(data.report, fit_ids),
        validated_on=validated,
        heldout=_names(data.report, heldout_ids),
        sigma_hat=None if sigma_hat is None else sigma_hat.tolist(),
        sigma=None if sigma is None else sigma.tolist(),
        alpha=float(used_alpha),
        horizon=horizon,
        heldout_mse=heldout_mse,
        train_loss=float(report.train_loss[report.best_epoch]),
        val_loss=report.best_val_loss,
        train_wall_s=report.wall_s,
        skipped=[f"{e.path} ({e.status})" for e in data.report.skipped],
        warnings=[
            f"{e.session}/{e.dir}: {e.camera_info_note}"
            for e in data.report.episodes
            if e.camera_info_mismatch
        ],
    )
    (Path(path) / "round.json").write_text(json.dumps(asdict(result), indent=2))
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="train", description="Fit the policy on recorded sessions and estimate Sigma."
    )
    parser.add_argument(
        "--sessions",
        nargs="+",
        type=Path,
        required=True,
        help="session directories (DATA_DIR/SESSION) to train on",
    )
    parser.add_argument("--out", type=Path, required=True, help="checkpoint directory to write")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing checkpoint at --out"
    )
    parser.add_argument(
        "--alpha",
        type=float,
        default=3.0,
        help="anticipated error: a multiple of T tr(Sigma_hat_1) (default), "
        "or absolute with --absolute",
    )
    parser.add_argument(
        "--absolute", action="store_true", help="alpha is absolute (default: relative)"
    )
    parser.add_argument(
        "--sigma-reference",
        type=float,
        nargs=9,
        help="Sigma_hat_1 (9 values row-major) for a relative alpha; default: "
        "this round's estimate",
    )
    parser.add_argument(
        "--heldout-fraction",
        type=float,
        default=0.2,
        help="episodes held out to estimate Sigma; 0: fit on all, no Sigma",
    )
    parser.add_argument(
        "--val-fraction",
        type=float,
        default=0.2,
        help="fitted episodes held out for early stopping; 0: none, keep the last epoch",
    )
    parser.add_argument(
        "--val-sessions",
        nargs="+",
        type=Path,
        default=[],
        help="sessions only to stop early on (never trained on); replaces --val-fraction",
    )
    parser.add_argument(
        "--trunk",
        default="",
        help="start the conv layers from a pretrained trunk: 'default' or a trunk cache key, "
        "built beforehand with ros2 run dart_bringup pretrain; default: none",
    )
    parser.add_argument(
        "--pose-input", action="store_true", help="feed the base pose to the policy's head"
    )
    parser.add_argument(
        "--label-offset",
        type=int,
        default=0,
        help="pair each image with the label k frames later (human delay)",
    )
    parser.add_argument(
        "--skip-unreadable", action="store_true",
        help="train without the episodes whose bags cannot be read (truncated, no metadata), "
        "listing them; default: they are an error")  # fmt: skip
    parser.add_argument("--epochs", type=int, default=30, help="most training epochs")
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--device", default="cpu", help="torch device: cpu, cuda, ...")
    args = parser.parse_args(argv)  # fmt: skip
    try:
        config = TrainConfig(
            epochs=args.epochs, seed=args.seed, device=args.device, val_fraction=args.val_fraction
        )
    except ValueError as err:
        parser.error(str(err))
    reference = None if args.sigma_reference is None else np.reshape(args.sigma_reference, (3, 3))
    try:
        result = train_round(
            args.sessions,
            args.out,
            alpha=args.alpha,
            relative=not args.absolute,
            sigma_reference=reference,
            heldout_fraction=args.heldout_fraction,
            train_config=config,
            label_offset=args.label_offset,
            overwrite=args.overwrite,
            val_sessions=args.val_sessions,
            trunk=args.trunk,
            pose_input=args.pose_input,
            skip_unreadable=args.skip_unreadable,
        )
    except (DatasetError, ValueError, FileExistsError) as err:
        print(f"train: {err}", file=sys.stderr)
        return 2
    for line in result.skipped:
        print(f"train: skipped {line}", file=sys.stderr)
    for line in result.warnings:
        print(f"train: warning: {line}", file=sys.stderr)
    print(f"checkpoint: {result.checkpoint}")
    print(f"fit on {len(result.trained_on)} episodes; Sigma estimated on {result.heldout}")
    if result.sigma is not None:
        print(f"held-out MSE {result.heldout_mse:.3g}, T = {result.horizon:.1f}")
        print(f"Sigma_hat = {np.round(result.sigma_hat, 7).tolist()}")
        if args.absolute:
            scale = f"absolute alpha {args.alpha:g}"
        else:
            scale = (f"relative alpha {args.alpha:g}: {args.alpha:g} x T tr(Sigma_hat_1) = "
                     f"absolute alpha {result.alpha:.4g}")  # fmt: skip
        print(f"Sigma ({scale}) = {np.round(result.sigma, 7).tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
