"""Checkpoints: round trip, metadata, and each way a load can fail."""

import json

import numpy as np
import pytest
import torch

from dart_trainer.checkpoint import (
    FORMAT_VERSION,
    META_FILE,
    MODEL_FILE,
    CheckpointError,
    code_versions,
    load_checkpoint,
    save_checkpoint,
)
from dart_trainer.policy_net import PolicyConfig, PolicyNet
from dart_trainer.training import TrainConfig, fit, predict

CONFIG = PolicyConfig(
    image_size=(24, 32),
    input_size=(12, 16),
    channels=(4, 8),
    hidden=16,
    action_limits=(0.2, 0.1, 0.3),
    mean=(0.4, 0.5, 0.6),
    std=(0.2, 0.25, 0.3),
)
SIGMAS = [np.zeros((3, 3)), np.diag([4e-4, 2e-4, 9e-4]) + 1e-4 * (1 - np.eye(3))]
EPISODES = ["s1/episode_0000", "s1/episode_0001", 7]


@pytest.fixture(scope="module")
def trained():
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, size=(40, 24, 32, 3), dtype=np.uint8)
    labels = rng.uniform(-0.1, 0.1, size=(40, 3))
    ids = np.repeat(np.arange(4), 10)
    model, report = fit(images, labels, ids, TrainConfig(epochs=2, progress=False), CONFIG)
    return images, model, report


@pytest.fixture
def saved(tmp_path, trained):
    _, model, report = trained
    return save_checkpoint(
        tmp_path / "ckpt", model, episodes=EPISODES, sigma_history=SIGMAS, report=report
    )


def test_round_trip_gives_identical_predictions_and_metadata(saved, trained):
    images, model, report = trained
    checkpoint = load_checkpoint(saved, expect_image_size=(24, 32))
    assert sorted(p.name for p in saved.iterdir()) == [META_FILE, MODEL_FILE]
    assert checkpoint.config == CONFIG and not checkpoint.model.training
    np.testing.assert_array_equal(predict(checkpoint.model, images), predict(model, images))
    assert checkpoint.episodes == EPISODES
    for got, want in zip(checkpoint.sigma_history, SIGMAS, strict=True):
        np.testing.assert_array_equal(got, want)
    assert checkpoint.train_report == json.loads(json.dumps(report.to_dict()))
    assert checkpoint.train_report["best_epoch"] == report.best_epoch
    assert checkpoint.versions == code_versions()
    assert set(code_versions()) == {"dart_trainer", "torch"}
    assert code_versions()["torch"] == torch.__version__


def test_meta_json_holds_what_a_reader_needs_without_torch(saved):
    meta = json.loads((saved / META_FILE).read_text())
    assert meta["format_version"] == FORMAT_VERSION
    assert meta["policy"]["image_size"] == [24, 32] and meta["policy"]["input_size"] == [12, 16]
    assert meta["policy"]["mean"] == [0.4, 0.5, 0.6] and meta["policy"]["std"] == [0.2, 0.25, 0.3]
    assert meta["policy"]["action_limits"] == [0.2, 0.1, 0.3]
    assert meta["sigma_history"][1] == SIGMAS[1].tolist()
    assert meta["train_report"]["val_episodes"] and meta["train_report"]["train_episodes"]


def test_saving_refuses_to_overwrite_unless_asked(saved, trained):
    model = PolicyNet(CONFIG)
    with pytest.raises(CheckpointError, match="exists; pass overwrite=True"):
        save_checkpoint(saved, model, episodes=[])
    save_checkpoint(saved, model, episodes=[1], overwrite=True)
    reloaded = load_checkpoint(saved)
    assert reloaded.episodes == [1] and reloaded.sigma_history == []
    assert reloaded.train_report is None
    assert [p.name for p in saved.parent.iterdir()] == [saved.name]  # no staging left behind
    for key, value in model.state_dict().items():
        assert torch.equal(value, reloaded.model.state_dict()[key])


def test_saving_refuses_bad_sigma_and_episodes(tmp_path):
    model = PolicyNet(CONFIG)
    with pytest.raises(CheckpointError, match=r"sigma_history\[1\]: Sigma must be symmetric"):
        save_checkpoint(
            tmp_path / "a",
            model,
            episodes=[],
            sigma_history=[SIGMAS[0], np.eye(3) + np.eye(3, k=1)],
        )
    with pytest.raises(CheckpointError, match="episodes must be strings or integers"):
        save_checkpoint(tmp_path / "b", model, episodes=[1.5])
    assert list(tmp_path.iterdir()) == []


def test_a_missing_file_is_named(saved, tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint directory at"):
        load_checkpoint(tmp_path / "nowhere")
    (saved / MODEL_FILE).unlink()
    with pytest.raises(CheckpointError, match=f"missing {MODEL_FILE}"):
        load_checkpoint(saved)
    (saved / META_FILE).unlink()
    with pytest.raises(CheckpointError, match=f"missing {META_FILE}"):
        load_checkpoint(saved)


def test_a_wrong_image_size_says_expected_and_found(saved):
    with pytest.raises(CheckpointError, match=r"expected 128x128 \(H x W\).*trained on 24x32"):
        load_checkpoint(saved, expect_image_size=(128, 128))


def edit_meta(path, change):
    meta = json.loads((path / META_FILE).read_text())
    change(meta)
    (path / META_FILE).write_text(json.dumps(meta))


def test_a_format_version_mismatch_is_refused(saved):
    edit_meta(saved, lambda meta: meta.update(format_version=FORMAT_VERSION + 1))
    with pytest.raises(
        CheckpointError, match=r"format version 2 is not supported .* reads format version 1"
    ):
        load_checkpoint(saved)


def test_a_state_dict_shape_mismatch_names_the_tensor(saved):
    edit_meta(saved, lambda meta: meta["policy"].update(hidden=32))
    with pytest.raises(
        CheckpointError,
        match=r"shape mismatch for 'head.1.weight': .* expects \(32, 96\), found \(16, 96\)",
    ):
        load_checkpoint(saved)
    edit_meta(saved, lambda meta: meta["policy"].update(hidden=16, channels=[4, 8, 8]))
    with pytest.raises(
        CheckpointError, match=r"missing \['features.4.bias', 'features.4.weight'\]"
    ):
        load_checkpoint(saved)


def test_damaged_metadata_and_weights_are_refused(saved):
    edit_meta(saved, lambda meta: meta.update(extra=1))
    with pytest.raises(CheckpointError, match=r"unknown keys \['extra'\]"):
        load_checkpoint(saved)
    edit_meta(saved, lambda meta: (meta.pop("extra"), meta["policy"].update(std=[0, 1, 1])))
    with pytest.raises(CheckpointError, match="bad policy: std must be 3 positive"):
        load_checkpoint(saved)
    (saved / META_FILE).write_text("{")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_checkpoint(saved)
    (saved / META_FILE).write_text(json.dumps({"format_version": FORMAT_VERSION}))
    with pytest.raises(CheckpointError, match=r"missing keys \['policy', 'episodes'"):
        load_checkpoint(saved)


class NotWeights:
    """A pickled object: what a file that is not a checkpoint may hold."""


def test_unreadable_weights_are_refused_without_unsafe_advice(saved):
    (saved / MODEL_FILE).write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match=f"{MODEL_FILE}: not a checkpoint's weights"):
        load_checkpoint(saved)
    torch.save({"x": NotWeights()}, saved / MODEL_FILE)
    with pytest.raises(CheckpointError) as refused:
        load_checkpoint(saved)
    text = str(refused.value)
    assert "holds a pickled Python object (test_checkpoint.NotWeights" in text, text
    # torch's own text advises loading with weights_only=False or allowing the file's globals:
    # both run code from the file, so neither reaches the user
    assert "weights_only=False" not in text and "safe_globals" not in text


def test_a_checkpoint_written_before_trunk_and_pose_input_loads_as_before(saved, trained):
    images, model, _ = trained
    meta = json.loads((saved / META_FILE).read_text())
    assert meta["policy"]["trunk"] is None and meta["policy"]["pose_input"] is False
    del meta["policy"]["trunk"], meta["policy"]["pose_input"]
    (saved / META_FILE).write_text(json.dumps(meta))
    checkpoint = load_checkpoint(saved)
    assert checkpoint.config == CONFIG
    np.testing.assert_array_equal(predict(checkpoint.model, images), predict(model, images))


def test_a_pose_input_policy_round_trips_with_its_trunk_key(tmp_path):
    from dataclasses import replace

    config = replace(CONFIG, pose_input=True, trunk="0123456789abcdef")
    model = PolicyNet(config)
    path = save_checkpoint(tmp_path / "posed", model, episodes=[0])
    checkpoint = load_checkpoint(path)
    assert checkpoint.config == config
    images = np.random.default_rng(1).integers(0, 256, (5, 24, 32, 3), dtype=np.uint8)
    poses = np.random.default_rng(2).uniform(-0.3, 0.3, (5, 3))
    np.testing.assert_array_equal(
        predict(checkpoint.model, images, poses=poses), predict(model, images, poses=poses)
    )
    with pytest.raises(ValueError, match="poses: the policy takes the base pose"):
        predict(checkpoint.model, images)
    meta = json.loads((path / META_FILE).read_text())
    meta["policy"]["trunk"] = "not a key!"
    (path / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"bad policy: trunk must be None or a pretrained"):
        load_checkpoint(path)


def test_the_policy_node_answers_a_pose_policy_with_the_joint_state_of_the_images_stamp(
    tmp_path, ros_context, monkeypatch
):
    from dataclasses import replace

    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image, JointState

    from dart_trainer import policy

    model = PolicyNet(replace(CONFIG, pose_input=True))
    path = save_checkpoint(tmp_path / "posed", model, episodes=[0])
    node = policy.Policy(context=ros_context, parameter_overrides=[
        Parameter("checkpoint", value=str(path)), Parameter("pose_wait", value=0.2)])  # fmt: skip
    sent = []
    monkeypatch.setattr(node, "pub", type("Pub", (), {"publish": staticmethod(sent.append)}))
    rng = np.random.default_rng(4)

    def image(sec):
        msg = Image(height=24, width=32, encoding="rgb8", step=96)
        msg.header.stamp.sec = sec
        msg.data = rng.integers(0, 256, 24 * 32 * 3, dtype=np.uint8).tobytes()
        return msg

    def joints(sec, pose, names=("arm_lift_joint", "base_x", "base_y", "base_theta")):
        msg = JointState(name=list(names), position=[0.23, *pose][-len(names) :])
        msg.header.stamp.sec = sec
        return msg

    try:
        assert node.joints_sub is not None  # subscribed because the policy takes the pose
        first = image(1)
        node.image_callback(first)  # the sim publishes the image first: it waits
        node.joints_callback(joints(2, [0.5, 0.5, 0.5]))  # another stamp's: no answer
        assert sent == []
        node.joints_callback(joints(1, [0.1, -0.2, 0.05]))
        assert len(sent) == 1 and sent[0].header.stamp.sec == 1
        expected = predict(model, np.frombuffer(first.data, np.uint8).reshape(1, 24, 32, 3),
                           poses=[[0.1, -0.2, 0.05]])[0]  # fmt: skip
        got = [sent[0].twist.linear.x, sent[0].twist.linear.y, sent[0].twist.angular.z]
        np.testing.assert_allclose(got, expected, rtol=1e-6)
        node.image_callback(image(2))  # its joint state came first
        assert len(sent) == 2 and sent[1].header.stamp.sec == 2
        node.joints_callback(joints(3, [0.1], names=("arm_lift_joint", "base_x")))  # no base
        node.image_callback(image(3))  # waits, then is given up: no answer, no crash
        monkeypatch.setattr(policy.time, "monotonic", lambda: 1e12)
        node.expire_callback()
        assert len(sent) == 2 and not node.pairer.items
    finally:
        node.destroy_node()
