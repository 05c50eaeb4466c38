"""The policy CNN and its fitting, on tiny synthetic data whose images encode the action."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from dart_trainer import training
from dart_trainer.dart_math import estimate_sigma
from dart_trainer.policy_net import PolicyConfig, PolicyNet, channel_stats, preprocess
from dart_trainer.training import (
    TrainConfig,
    fit,
    predict,
    preload,
    random_shift,
    split_episodes,
)

SIZE, BLOB = 32, 6
SMALL = PolicyConfig(image_size=(SIZE, SIZE), input_size=(16, 16), channels=(8, 16), hidden=32)
QUICK = TrainConfig(epochs=60, batch_size=32, learning_rate=1e-2, patience=10, progress=False)


def blob_data(episodes=16, frames=20, seed=0, lengths=None):
    """A bright square wandering per episode: its column gives vx, its row vy, its green wz."""
    rng = np.random.default_rng(seed)
    lengths = [frames] * episodes if lengths is None else lengths
    span = SIZE - BLOB
    images, labels, ids = [], [], []
    for episode, length in enumerate(lengths):
        r, c, g = rng.uniform(0, span), rng.uniform(0, span), rng.uniform()
        for _ in range(length):
            r = np.clip(r + rng.normal(0, 2), 0, span)
            c = np.clip(c + rng.normal(0, 2), 0, span)
            g = np.clip(g + rng.normal(0, 0.1), 0, 1)
            ri, ci = round(r), round(c)
            image = np.full((SIZE, SIZE, 3), 20, np.uint8)
            image[ri : ri + BLOB, ci : ci + BLOB] = (230, round(255 * g), 40)
            images.append(image)
            labels.append(
                [0.18 * (2 * ci / span - 1), 0.18 * (2 * ri / span - 1), 0.15 * (2 * g - 1)]
            )
            ids.append(episode)
    return np.stack(images), np.array(labels), np.array(ids)


@pytest.fixture(scope="module")
def data():
    return blob_data()


@pytest.fixture(scope="module")
def fitted(data):
    images, labels, ids = data
    return fit(images, labels, ids, QUICK, policy_config=SMALL)


def test_fit_learns_the_blob_mapping_on_held_out_episodes(data, fitted):
    images, labels, ids = data
    model, report = fitted
    val = np.isin(ids, report.val_episodes)
    mse = np.mean((predict(model, images[val]) - labels[val]) ** 2)
    assert mse < 0.1 * labels[val].var(axis=0).mean()
    # The report's best validation loss is that of the weights returned.
    assert report.best_val_loss == pytest.approx(mse, rel=1e-4)
    assert report.train_loss[-1] < report.train_loss[0]
    assert report.n_train_samples + report.n_val_samples == len(images)
    assert report.samples_per_s > 0 and report.wall_s >= report.preload_s > 0


def test_equal_seeds_give_identical_weights_and_predictions(data):
    images, labels, ids = data
    config = TrainConfig(epochs=3, batch_size=32, progress=False, seed=7)
    torch.manual_seed(123)
    caller_state = torch.get_rng_state()
    a, report_a = fit(images, labels, ids, config, policy_config=SMALL)
    assert torch.equal(torch.get_rng_state(), caller_state)  # the caller's RNG left alone
    b, report_b = fit(images, labels, ids, config, policy_config=SMALL)
    c, _ = fit(images, labels, ids, replace(config, seed=8), policy_config=SMALL)
    for key, value in a.state_dict().items():
        assert torch.equal(value, b.state_dict()[key]), key
    assert not all(torch.equal(v, c.state_dict()[k]) for k, v in a.state_dict().items())
    np.testing.assert_array_equal(predict(a, images), predict(b, images))
    assert report_a.train_loss == report_b.train_loss
    assert report_a.val_loss == report_b.val_loss


def test_early_stopping_restores_the_best_epoch():
    images, labels, ids = blob_data(seed=2)
    # Noisy labels and a large step: the validation loss wanders up after its best epoch.
    labels = np.clip(labels + np.random.default_rng(2).normal(0, 0.05, labels.shape), -0.2, 0.2)
    config = TrainConfig(epochs=200, batch_size=16, learning_rate=1e-2, patience=3, progress=False)
    model, report = fit(images, labels, ids, config, policy_config=SMALL)
    assert report.stopped_early
    assert report.best_epoch == int(np.argmin(report.val_loss)) > 0
    assert report.epochs_run == report.best_epoch + config.patience + 1 < config.epochs
    val = np.isin(ids, report.val_episodes)
    mse = np.mean((predict(model, images[val]) - labels[val]) ** 2)
    assert mse == pytest.approx(report.val_loss[report.best_epoch], rel=1e-4)
    assert mse < min(report.val_loss[report.best_epoch + 1 :])


def test_without_validation_every_epoch_runs_and_the_last_is_kept(data, capsys):
    images, labels, ids = data
    config = TrainConfig(epochs=2, val_fraction=0, progress=True)
    _, report = fit(images, labels, ids, config, policy_config=SMALL)
    assert "fit: 100%" in capsys.readouterr().err  # the epoch bar
    assert report.epochs_run == 2 and report.best_epoch == 1 and not report.stopped_early
    assert report.val_loss == [] and report.best_val_loss is None and report.val_episodes == []


def test_the_split_holds_out_whole_episodes():
    ids = np.repeat([f"s1/episode_{k:04d}" for k in range(12)], 5)
    for seed in range(20):
        train, val = split_episodes(ids, 0.25, seed)
        assert not set(train) & set(val)
        assert sorted(train + val) == sorted(set(ids.tolist()))
        assert len(val) == 3
    assert split_episodes(ids, 0.25, 0) == split_episodes(ids, 0.25, 0)
    assert len(split_episodes(ids[:10], 0.01, 0)[1]) == 1  # at least one held out
    with pytest.raises(ValueError, match="at least 2 episodes"):
        split_episodes(ids[:5], 0.2, 0)


def test_fit_trains_on_no_frame_of_a_held_out_episode(data):
    images, labels, _ = data
    ids = np.repeat(np.array([f"ep{k}" for k in range(8)]), len(images) // 8)
    _, report = fit(images, labels, ids, TrainConfig(epochs=1, progress=False), policy_config=SMALL)
    assert not set(report.train_episodes) & set(report.val_episodes)
    assert len(report.val_episodes) == 2  # round(0.2 * 8)
    assert report.n_val_samples == np.isin(ids, report.val_episodes).sum() == 2 * len(images) // 8
    assert all(isinstance(e, str) for e in report.train_episodes + report.val_episodes)


def test_predictions_respect_the_action_limits(data):
    images = data[0]
    config = replace(SMALL, action_limits=(0.2, 0.1, 0.3))
    torch.manual_seed(0)
    model = PolicyNet(config)
    with torch.no_grad():  # huge weights: the outputs saturate
        for p in model.parameters():
            p.mul_(50)
    actions = predict(model, images, batch_size=7)
    limits = np.array(config.action_limits)
    assert actions.shape == (len(images), 3) and actions.dtype == np.float64
    assert np.all(np.abs(actions) <= limits)
    np.testing.assert_allclose(np.abs(actions).max(axis=0), limits, rtol=1e-3)


def test_predict_reads_read_only_images_as_the_sim_gives_them(data, fitted):
    import warnings

    images = data[0][:5].copy()
    expected = predict(fitted[0], images)
    images.flags.writeable = False  # hsr_sim's observations are read-only
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # torch warns on read-only memory
        np.testing.assert_array_equal(predict(fitted[0], images), expected)


def test_sigma_of_held_out_episodes_is_the_per_trajectory_mean(data):
    lengths = [5, 9, 14, 20, 7, 11, 16, 8, 12, 10]
    images, labels, ids = blob_data(lengths=lengths, seed=3)
    model, report = fit(images, labels, ids, TrainConfig(epochs=3, progress=False), SMALL)
    held_out = [(predict(model, images[ids == k]), labels[ids == k]) for k in report.val_episodes]
    by_hand = np.mean([(p - y).T @ (p - y) / len(y) for p, y in held_out], axis=0)
    assert len(held_out) == 2 and len({len(y) for _, y in held_out}) == 2  # unequal T
    np.testing.assert_allclose(estimate_sigma(held_out), by_hand, rtol=1e-12, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(by_hand) > 0)


@pytest.mark.parametrize("input_size", [(16, 16), (8, 16), (32, 32), (32, 8)])
def test_preprocess_is_an_area_downsample_then_per_channel_normalisation(input_size):
    images = np.random.default_rng(0).integers(0, 256, size=(3, 32, 32, 3), dtype=np.uint8)
    config = replace(SMALL, input_size=input_size, mean=(0.1, 0.5, 0.9), std=(0.2, 0.3, 0.4))
    got = preprocess(images, config).numpy()
    (h, w), (fh, fw) = input_size, (32 // input_size[0], 32 // input_size[1])
    blocks = images.reshape(3, h, fh, w, fw, 3).astype(float).mean(axis=(2, 4)) / 255
    by_hand = ((blocks - config.mean) / np.array(config.std)).transpose(0, 3, 1, 2)
    assert got.shape == (3, 3, h, w) and got.dtype == np.float32
    np.testing.assert_allclose(got, by_hand, rtol=1e-5, atol=1e-5)


def test_preprocess_resizes_by_area_to_any_size_and_checks_its_input():
    images = np.random.default_rng(0).integers(0, 256, size=(3, 32, 32, 3), dtype=np.uint8)
    odd = replace(SMALL, input_size=(12, 20))
    assert preprocess(images, odd).shape == (3, 3, 12, 20)
    same = preprocess(np.full((1, 32, 32, 3), 128, np.uint8), odd)
    np.testing.assert_allclose(same, (128 / 255 - 0.5) / 0.25, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match=r"images are 32x32 .* expects 64x64"):
        preprocess(images, PolicyConfig(image_size=(64, 64)))
    with pytest.raises(ValueError, match="uint8 RGB"):
        preprocess(images.astype(np.float32), odd)


def test_preload_in_chunks_equals_one_preprocess(monkeypatch):
    images = np.random.default_rng(0).integers(0, 256, size=(50, 32, 32, 3), dtype=np.uint8)
    monkeypatch.setattr(training, "PRELOAD_BYTES", 7 * 32 * 32 * 3 * 4)  # 7 images
    index = np.r_[np.arange(3, 20), [40, 2, 33], np.arange(21, 30)]
    np.testing.assert_array_equal(
        preload(images, SMALL, "cpu", index).numpy(), preprocess(images[index], SMALL).numpy()
    )


def test_default_policy_config_comes_from_the_data(data):
    images, labels, ids = data
    model, report = fit(images, labels, ids, TrainConfig(epochs=1, progress=False))
    train = np.isin(ids, report.train_episodes)
    assert model.config.image_size == (SIZE, SIZE) and model.config.input_size == (32, 32)
    np.testing.assert_allclose(model.config.mean, channel_stats(images[train])[0])
    pixels = images[train].reshape(-1, 3) / 255
    np.testing.assert_allclose(channel_stats(images[train]), (pixels.mean(0), pixels.std(0)))


def test_init_warm_starts_without_changing_the_given_model(data, fitted):
    images, labels, ids = data
    init = fitted[0]
    before = {k: v.clone() for k, v in init.state_dict().items()}
    config = TrainConfig(epochs=1, learning_rate=1e-4, progress=False)
    model, report = fit(images, labels, ids, config, init=init)
    assert model is not init and model.config == init.config
    assert all(torch.equal(v, init.state_dict()[k]) for k, v in before.items())
    assert report.train_loss[0] < 0.2 * fitted[1].train_loss[0]  # starts where init was
    with pytest.raises(ValueError, match=r"policy_config differs from init\.config"):
        fit(images, labels, ids, config, policy_config=PolicyConfig(), init=init)


def test_bad_inputs_are_refused_with_the_field_named(data):
    images, labels, ids = data
    with pytest.raises(ValueError, match="outside the action limits"):
        fit(images, labels * 2, ids, QUICK, policy_config=SMALL)
    with pytest.raises(ValueError, match=r"labels \(N, 3\) and episode_ids \(N,\)"):
        fit(images, labels[:-1], ids, QUICK, policy_config=SMALL)
    with pytest.raises(ValueError, match="uint8 array"):
        fit(images.astype(float), labels, ids, QUICK, policy_config=SMALL)
    for field, value in [
        ("batch_size", 0),
        ("epochs", 1.5),
        ("learning_rate", 0),
        ("val_fraction", 1.0),
        ("patience", 0),
        ("device", "warp_drive"),
        ("augment_shift", -1),
        ("augment_shift", True),
    ]:
        with pytest.raises(ValueError, match=field):
            TrainConfig(**{field: value})
    with pytest.raises(ValueError, match=r"unknown TrainConfig keys \['lr'\]"):
        TrainConfig.from_dict({"lr": 1e-3})
    assert TrainConfig.from_dict({"epochs": 3}).epochs == 3
    for field, value in [
        ("image_size", (128,)),
        ("input_size", (0, 64)),
        ("channels", ()),
        ("hidden", -1),
        ("action_limits", (0.2, 0.2, 0.0)),
        ("mean", (0.5, 0.5)),
        ("std", (0.2, float("nan"), 0.2)),
    ]:
        with pytest.raises(ValueError, match=field):
            PolicyConfig(**{field: value})
    with pytest.raises(ValueError, match="must not exceed image_size"):
        PolicyConfig(image_size=(32, 32), input_size=(64, 64))
    with pytest.raises(ValueError, match=r"unknown PolicyConfig keys \['colour'\]"):
        PolicyConfig.from_dict({"colour": 1})
    assert PolicyConfig.from_dict(SMALL.to_dict()) == SMALL


def test_random_shift_moves_each_image_by_its_own_offset_within_the_bound():
    torch.manual_seed(0)
    x = torch.rand(64, 3, 8, 10)
    shifted = random_shift(x, 2)
    assert shifted.shape == x.shape and torch.equal(random_shift(x, 0), x)
    padded = torch.nn.functional.pad(x, (2, 2, 2, 2), mode="replicate")
    offsets = set()
    for b in range(len(x)):
        match = [
            (i, j)
            for i in range(5)
            for j in range(5)
            if torch.equal(padded[b, :, i : i + 8, j : j + 10], shifted[b])
        ]
        assert match, f"image {b} is no window of its padded self"
        offsets.add(match[0])
    assert len(offsets) > 10  # 25 possible: drawn per image, not once per batch


def test_augmented_fit_is_seeded_and_still_learns(data):
    images, labels, ids = data
    config = replace(QUICK, augment_shift=2)
    (a, report), (b, _) = (fit(images, labels, ids, config, policy_config=SMALL) for _ in range(2))
    assert all(torch.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())
    assert report.train_loss[-1] < 0.5 * report.train_loss[0]


# ---- the base pose as an input, an explicit validation set ----

POSED = replace(SMALL, pose_input=True)


def pose_data(n=240, seed=0):
    """One constant image; the label is a function of the base pose alone."""
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-0.1, 0.35, n), rng.uniform(-0.6, 0.4, n),
                             rng.uniform(-0.3, 0.3, n)])  # fmt: skip
    labels = np.column_stack([0.5 * (poses[:, 0] - 0.1), 0.3 * poses[:, 1], 0.5 * poses[:, 2]])
    images = np.full((n, SIZE, SIZE, 3), 90, np.uint8)
    return images, labels, np.repeat(np.arange(n // 20), 20), poses


def test_a_pose_input_policy_learns_what_the_image_cannot_show():
    images, labels, ids, poses = pose_data()
    config = replace(QUICK, epochs=80)
    posed, report = fit(images, labels, ids, config, POSED, poses=poses)
    _, blind_report = fit(images, labels, ids, config, SMALL, poses=poses)  # poses unused
    val = np.isin(ids, report.val_episodes)
    error = np.mean((predict(posed, images[val], poses=poses[val]) - labels[val]) ** 2)
    assert error < 0.1 * labels[val].var(axis=0).mean()
    assert report.best_val_loss == pytest.approx(error, rel=1e-4)
    assert blind_report.best_val_loss > 0.5 * labels[val].var(axis=0).mean()


def test_a_pose_input_policy_refuses_missing_or_nan_poses_naming_the_field():
    images, labels, ids, poses = pose_data(n=40)
    with pytest.raises(ValueError, match=r"poses: the policy takes the base pose"):
        fit(images, labels, ids, QUICK, POSED)
    bad = poses.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"poses: 1 of 40 poses are not finite"):
        fit(images, labels, ids, QUICK, POSED, poses=bad)
    with pytest.raises(ValueError, match=r"poses must be \(N, 3\).*got \(40, 2\)"):
        fit(images, labels, ids, QUICK, POSED, poses=poses[:, :2])
    model = PolicyNet(POSED)
    with pytest.raises(ValueError, match=r"poses: 1 of 40 poses are not finite"):
        predict(model, images, poses=bad)
    with pytest.raises(ValueError, match=r"val poses: the policy takes the base pose"):
        fit(images, labels, ids, QUICK, POSED, poses=poses, val=(images, labels, None))


def test_an_explicit_validation_set_replaces_the_episode_split(data):
    images, labels, ids = data
    held_images, held_labels, _ = blob_data(episodes=4, seed=1)
    config = replace(QUICK, epochs=5, patience=None, val_fraction=0.5)
    model, report = fit(images, labels, ids, config, SMALL, val=(held_images, held_labels, None))
    assert report.train_episodes == np.unique(ids).tolist() and report.val_episodes == []
    assert report.n_train_samples == len(images) and report.n_val_samples == len(held_images)
    error = np.mean((predict(model, held_images) - held_labels) ** 2)
    assert report.val_loss[report.best_epoch] == pytest.approx(error, rel=1e-4)
    with pytest.raises(ValueError, match=r"val must be a tuple \(images, labels, poses"):
        fit(images, labels, ids, config, SMALL, val=(held_images, held_labels))
    with pytest.raises(ValueError, match=r"val images are \(16, 16, 3\); the training"):
        fit(images, labels, ids, config, SMALL, val=(held_images[:, :16, :16], held_labels, None))


def test_predict_keeps_its_positional_batch_size(data, fitted):
    images, _, _ = data
    model, _ = fitted
    np.testing.assert_allclose(
        predict(model, images[:10], 3), predict(model, images[:10]), atol=1e-6
    )


def test_the_policy_node_pairs_each_image_with_the_pose_of_its_stamp():
    from dart_trainer.policy import PosePairer

    pairer = PosePairer(wait=0.5, keep=3)
    assert pairer.add_image((1, 0), "image1", now=0.0) is None  # the image comes first
    assert pairer.add_pose((2, 0), "pose2") is None  # a pose before its image waits too
    assert pairer.add_pose((1, 0), "pose1") == ("image1", "pose1")
    assert pairer.add_image((2, 0), "image2", now=0.1) == ("image2", "pose2")
    assert pairer.add_image((3, 0), "image3", now=0.2) is None
    assert pairer.expire(now=0.6) == [] and pairer.expire(now=0.8) == [(3, 0)]
    assert pairer.add_pose((3, 0), "pose3") is None  # its image was given up on
    for k in range(5):  # bounded: the oldest waiting images go first
        pairer.add_image((10 + k, 0), k, now=1.0)
    assert list(pairer.items) == [(12, 0), (13, 0), (14, 0)]
