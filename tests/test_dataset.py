"""The dataset reader on fake recorder sessions (tests/bagmaker.py), in both storages."""

import json
import re
import shutil

import numpy as np
import pytest
from bagmaker import SIGMA_A, SIGMA_B, BagWriter, EpisodeSpec, image_msg, make_session

from dart_trainer.dataset import DatasetError, iter_episodes, list_episodes, load_session

STORAGES = ["mcap", "sqlite3"]


def frames(truth, take):
    """The truth's arrays at the frames `take` (indices into the episode's stamp order)."""
    return (
        truth.images[take],
        truth.labels[take],
        truth.executed[take],
        truth.sigma[take],
        truth.stamps[take],
    )


def assert_samples(data, expected):
    columns = zip(*expected, strict=True)
    images, labels, executed, sigma, stamps = (np.concatenate(c) for c in columns)
    np.testing.assert_array_equal(data.images, images)
    np.testing.assert_array_equal(data.labels, labels)
    np.testing.assert_array_equal(data.executed, executed)
    np.testing.assert_array_equal(data.sigma, sigma)
    np.testing.assert_array_equal(data.stamps, stamps)


@pytest.mark.parametrize("storage", STORAGES)
def test_samples_line_up_by_stamp_and_the_terminal_observation_is_no_error(tmp_path, storage):
    specs = [EpisodeSpec(steps=8), EpisodeSpec(steps=6, robot=True), EpisodeSpec(steps=5)]
    truth = make_session(tmp_path / "s", specs, storage=storage)
    data = load_session(tmp_path / "s")

    assert len(data) == 19 and data.images.dtype == np.uint8 and data.images.shape[1:] == (4, 6, 3)
    assert_samples(data, [frames(t, slice(0, t.spec.steps)) for t in truth.episodes])
    np.testing.assert_array_equal(data.episode, np.repeat([0, 1, 2], [8, 6, 5]))
    assert data.stamps.dtype == np.int64
    np.testing.assert_array_equal(data.sigma, np.broadcast_to(SIGMA_A, (19, 3, 3)))
    report = data.report
    assert [e.episode for e in report.episodes] == [0, 1, 2] and report.skipped == ()
    assert report.total["images"] == 22  # discarded/ is not read
    assert report.total["terminal"] == 3 and report.total["samples"] == 19
    assert all(e.unmatched == 0 for e in report.episodes), report.summary()


@pytest.mark.parametrize("storage", STORAGES)
def test_a_session_recorded_in_a_namespace_reads_the_same_samples(tmp_path, storage):
    """Recorded under `-r __ns:=/robot2`, every topic is /robot2/...: the same arrays come out."""
    specs = [EpisodeSpec(steps=5), EpisodeSpec(steps=3, robot=True)]
    plain = load_session(make_session(tmp_path / "a", specs, storage=storage).path)
    moved = make_session(tmp_path / "b", specs, storage=storage, namespace="/robot2")
    data = load_session(moved.path)
    assert len(data) == len(plain) == 8
    for name in ("images", "labels", "executed", "sigma", "stamps", "episode"):
        np.testing.assert_array_equal(getattr(data, name), getattr(plain, name))
    assert data.report.total == plain.report.total


def test_a_bag_with_topics_of_two_namespaces_is_refused(tmp_path):
    make_session(tmp_path / "s", [EpisodeSpec(steps=2)])
    bag = tmp_path / "s" / "episode_0000"
    shutil.rmtree(bag)
    with BagWriter(bag, "mcap") as out:  # two graphs' cameras in one bag
        for k, namespace in enumerate(("/robot1", "/robot2")):
            out.write(f"{namespace}/hsr/head_camera/image_raw", 10 + k,
                      image_msg(10 + k, np.zeros((4, 6, 3), np.uint8)))  # fmt: skip
    with pytest.raises(DatasetError, match=r"episode_0000: .*several namespaces "
                       r"\['/robot1', '/robot2'\]"):  # fmt: skip
        load_session(tmp_path / "s")


@pytest.mark.parametrize("storage", STORAGES)
def test_label_offset_pairs_image_i_with_the_label_of_frame_i_plus_k(tmp_path, storage):
    specs = [EpisodeSpec(steps=9), EpisodeSpec(steps=4)]
    truth = make_session(tmp_path / "s", specs, storage=storage)
    k = 3
    data = load_session(tmp_path / "s", label_offset=k)

    expected = []
    for t in truth.episodes:
        n = t.spec.steps - k  # frame steps is the terminal one, without a label
        images, _, _, _, stamps = frames(t, slice(0, n))
        _, labels, executed, sigma, _ = frames(t, slice(k, k + n))
        expected.append((images, labels, executed, sigma, stamps))
    assert_samples(data, expected)
    for e in data.report.episodes:
        assert (e.offset_tail, e.offset_head, e.terminal, e.unmatched) == (k, k, 1, 0)
        assert e.samples + e.offset_tail + e.terminal == e.images

    # One episode at a time gives the same arrays.
    episodes = list(iter_episodes(tmp_path / "s", label_offset=k))
    np.testing.assert_array_equal(np.concatenate([e.labels for e in episodes]), data.labels)
    np.testing.assert_array_equal(np.concatenate([e.images for e in episodes]), data.images)
    assert [e.report for e in episodes] == list(data.report.episodes)

    # An offset longer than an episode leaves it without samples, all of it tail.
    short = load_session(tmp_path / "s", label_offset=6)
    assert [e.samples for e in short.report.episodes] == [3, 0]
    assert short.report.episodes[1].offset_tail == 5 and len(short) == 3


@pytest.mark.parametrize("storage", STORAGES)
def test_unmatched_samples_are_counted_not_silently_dropped(tmp_path, storage):
    spec = EpisodeSpec(
        steps=10,
        drop_labels=(2,),
        drop_executed=(3, 5),
        orphan_labels=2,
        orphan_executed=1,
        resend=(4, 10),  # a resent image is no error, the terminal one stays terminal
    )
    truth = make_session(tmp_path / "s", [spec, EpisodeSpec(steps=3, done=False)], storage=storage)
    data = load_session(tmp_path / "s")

    first, second = data.report.episodes
    assert first.images == 11 and first.samples == 7
    assert (first.images_without_label, first.images_without_executed) == (1, 2)
    assert (first.labels_without_image, first.executed_without_image) == (2, 1)
    assert first.terminal == 1 and first.duplicates == 2 and first.unmatched == 6
    # Not done: its last observation was answered, there is no terminal one.
    assert (second.images, second.samples, second.terminal, second.unmatched) == (3, 3, 0, 0)
    total = data.report.total
    assert total["samples"] == 10 == len(data) and total["images_without_executed"] == 2
    kept = [i for i in range(10) if i not in (2, 3, 5)]
    t0, t1 = truth.episodes
    assert_samples(data, [frames(t0, kept), frames(t1, slice(0, 3))])
    assert "episode_0000: {'images_without_label': 1" in data.report.summary()


@pytest.mark.parametrize("storage", STORAGES)
def test_a_terminal_observation_answered_only_by_the_policy_is_no_error(tmp_path, storage):
    # Evaluation: the policy answers the done observation, the supervisor may not.
    truth = make_session(tmp_path / "s", [EpisodeSpec(steps=4, terminal_executed=True)],
                         storage=storage)  # fmt: skip
    (report,) = load_session(tmp_path / "s").report.episodes
    assert (report.samples, report.terminal, report.unmatched) == (4, 1, 0)
    assert report.executed_without_image == 0 and len(truth.episodes[0].stamps) == 5


@pytest.mark.parametrize("storage", STORAGES)
def test_pairs_holding_nan_are_counted_and_never_kept(tmp_path, storage):
    truth = make_session(tmp_path / "s", [EpisodeSpec(steps=6, nan_labels=(1, 4))], storage=storage)
    data = load_session(tmp_path / "s")
    (report,) = data.report.episodes
    assert (report.samples, report.nonfinite, report.unmatched) == (4, 2, 2)
    assert np.isfinite(data.labels).all() and np.isfinite(data.executed).all()
    assert_samples(data, [frames(truth.episodes[0], [0, 2, 3, 5])])
    assert "'nonfinite': 2" in data.report.summary()


@pytest.mark.parametrize("storage", STORAGES)
def test_sigma_in_force_is_the_latest_at_or_before_the_command(tmp_path, storage):
    specs = [
        EpisodeSpec(steps=8, sigma_changes={4: SIGMA_B}),
        EpisodeSpec(steps=3, sigma_first_after=True),  # logged 1 us after the first image
    ]
    make_session(tmp_path / "s", specs, storage=storage)
    data = load_session(tmp_path / "s")
    expected = [SIGMA_A] * 4 + [SIGMA_B] * 4 + [SIGMA_A] * 3
    np.testing.assert_array_equal(data.sigma, expected)

    # With an offset, the Sigma of the command's frame (i + k), the one it was drawn with.
    shifted = load_session(tmp_path / "s", label_offset=1)
    np.testing.assert_array_equal(shifted.sigma, [SIGMA_A] * 3 + [SIGMA_B] * 4 + [SIGMA_A] * 2)


def test_incomplete_episodes_are_skipped_and_reported(tmp_path):
    statuses = ["complete", "incomplete", "repaired", "recording"]
    truth = make_session(tmp_path / "s", [EpisodeSpec(steps=4, status=s) for s in statuses])
    data = load_session(tmp_path / "s")
    assert [e.episode for e in data.report.episodes] == [0, 2]
    assert [(e.episode, e.status) for e in data.report.skipped] == [
        (1, "incomplete"),
        (3, "recording"),  # still open: the recorder goes on while a trainer reads
    ]
    assert "skipped " + str(tmp_path / "s" / "episode_0001") in data.report.summary()
    np.testing.assert_array_equal(data.episode, np.repeat([0, 1], 4))
    assert_samples(data, [frames(truth.episodes[i], slice(0, 4)) for i in (0, 2)])
    load, skipped = list_episodes(tmp_path / "s")
    assert [e.dir for e in load] == ["episode_0000", "episode_0002"] and len(skipped) == 2


def test_several_sessions_concatenate_with_a_running_episode_index(tmp_path):
    a = make_session(tmp_path / "a", [EpisodeSpec(steps=3), EpisodeSpec(steps=2)], seed=1)
    b = make_session(tmp_path / "b", [EpisodeSpec(steps=4)], storage="sqlite3", seed=2)
    data = load_session([tmp_path / "a", str(tmp_path / "b")])
    np.testing.assert_array_equal(data.episode, [0, 0, 0, 1, 1, 2, 2, 2, 2])
    assert [(e.session, e.episode) for e in data.report.episodes] == [
        (str(tmp_path / "a"), 0),
        (str(tmp_path / "a"), 1),
        (str(tmp_path / "b"), 0),
    ]
    episodes = [*a.episodes, *b.episodes]
    assert_samples(data, [frames(t, slice(0, t.spec.steps)) for t in episodes])


def test_a_session_without_manifest_reads_its_bags_in_name_order(tmp_path):
    make_session(tmp_path / "s", [EpisodeSpec(steps=3), EpisodeSpec(steps=2)])
    (tmp_path / "s" / "manifest.json").unlink()
    data = load_session(tmp_path / "s")
    assert [(e.dir, e.samples) for e in data.report.episodes] == [
        ("episode_0000", 3),
        ("episode_0001", 2),
    ]


def test_errors_name_the_path_and_what_is_wrong(tmp_path):
    with pytest.raises(DatasetError, match=re.escape(f"{tmp_path / 'nope'}: no such")):
        load_session(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="empty: no episodes"):
        load_session(tmp_path / "empty")

    make_session(tmp_path / "s", [EpisodeSpec(steps=3), EpisodeSpec(steps=3)])
    manifest = tmp_path / "s" / "manifest.json"
    with pytest.raises(DatasetError, match="label_offset must be a non-negative integer; got -1"):
        load_session(tmp_path / "s", label_offset=-1)

    content = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({**content, "episodes": []}))
    with pytest.raises(DatasetError, match=r"s: no episodes \(manifest\.json lists none\)"):
        load_session(tmp_path / "s")
    content["episodes"][0]["status"] = "incomplete"
    content["episodes"][1]["status"] = "recording"
    manifest.write_text(json.dumps(content))
    with pytest.raises(DatasetError, match=r"to load \(2 skipped, status incomplete, recording"):
        load_session(tmp_path / "s")
    manifest.write_text("{not json")
    with pytest.raises(DatasetError, match=r"manifest\.json: unreadable manifest"):
        load_session(tmp_path / "s")

    for storage in STORAGES:
        s = tmp_path / f"broken_{storage}"
        make_session(s, [EpisodeSpec(steps=3)], storage=storage)
        bag = s / "episode_0000"
        store = next(p for p in bag.iterdir() if p.name != "metadata.yaml")
        store.write_bytes(store.read_bytes()[:200])
        with pytest.raises(DatasetError, match=re.escape(f"{bag}: cannot read bag")):
            load_session(s)
    shutil.rmtree(bag)
    with pytest.raises(DatasetError, match=re.escape(f"{bag}: no such bag directory")):
        load_session(s)


def test_images_of_different_sizes_or_encodings_are_refused(tmp_path):
    make_session(tmp_path / "sizes", [EpisodeSpec(steps=2), EpisodeSpec(steps=2, height=5)])
    with pytest.raises(DatasetError, match=r"episode_0001: images are 5x6; .*episode_0000 has 4x6"):
        load_session(tmp_path / "sizes")
    make_session(tmp_path / "enc", [EpisodeSpec(steps=2, encoding="bgr8")])
    with pytest.raises(DatasetError, match="has encoding 'bgr8'; expected 'rgb8'"):
        load_session(tmp_path / "enc")

    mixed = tmp_path / "mixed"
    make_session(mixed, [EpisodeSpec(steps=2)])
    shutil.rmtree(mixed / "episode_0000")
    with BagWriter(mixed / "episode_0000", "mcap") as out:
        for i, shape in enumerate([(4, 6, 3), (4, 6, 3), (3, 6, 3)]):
            out.write("/hsr/head_camera/image_raw", i, image_msg(i, np.zeros(shape, np.uint8)))
    with pytest.raises(DatasetError, match="episode_0000: images of different sizes: 3x6, 4x6"):
        load_session(mixed)


def joint_state_msg(ns: int, names_positions: dict):
    from bagmaker import TYPESTORE, _header

    return TYPESTORE.types["sensor_msgs/msg/JointState"](
        header=_header(ns, "base_footprint"), name=list(names_positions),
        position=np.array(list(names_positions.values()), dtype=float),
        velocity=np.empty(0), effort=np.empty(0),
    )  # fmt: skip


def write_posed_episode(bag, poses, *, skip_pose=()):
    """An episode whose frame i has an image, label, command and (unless i in skip_pose) a
    JointState of the same stamp with `poses[i]` among other joints, names shuffled."""
    from bagmaker import EXECUTED, IMAGE, LABEL, SIGMA, sigma_msg, twist_msg

    rng = np.random.default_rng(3)
    stamps = 10**9 * 50 + 100_000_000 * np.arange(len(poses), dtype=np.int64) + 7
    labels = rng.uniform(-0.2, 0.2, (len(poses), 3))
    with BagWriter(bag, "mcap") as out:
        out.write(SIGMA, int(stamps[0]) - 1, sigma_msg(SIGMA_A))
        for i, ns in enumerate(stamps.tolist()):
            out.write(IMAGE, ns, image_msg(ns, rng.integers(0, 256, (4, 6, 3), np.uint8)))
            if i not in skip_pose:
                x, y, theta = poses[i]
                joints = {"arm_lift_joint": 0.23, "base_theta": theta, "base_x": x,
                          "head_tilt_joint": -0.4, "base_y": y}  # fmt: skip
                out.write("/hsr/joint_states", ns + 500, joint_state_msg(ns, joints))
            out.write(LABEL, ns + 2000, twist_msg(ns, labels[i]))
            out.write(EXECUTED, ns + 3000, twist_msg(ns, labels[i]))
    return stamps, labels


def test_poses_come_from_the_joint_states_of_each_images_stamp(tmp_path):
    poses = np.array([[0.01 * i, -0.02 * i, 0.003 * i] for i in range(6)])
    (tmp_path / "s").mkdir()
    write_posed_episode(tmp_path / "s" / "episode_0000", poses, skip_pose=(4,))
    data = load_session(tmp_path / "s", label_offset=1)  # the pose stays the image's own
    assert len(data) == 5 and data.poses.shape == (5, 3)
    expected = poses[:5].copy()
    expected[4] = np.nan  # frame 4 had no joint state
    np.testing.assert_array_equal(data.poses, expected)
    report = data.report
    assert report.total["samples_without_pose"] == 1
    assert report.episodes[0].unmatched == 0  # a missing pose is no pairing error
    assert "1 of 5 samples have no base pose (no hsr/joint_states" in report.summary()
    episode = next(iter_episodes(tmp_path / "s"))
    np.testing.assert_array_equal(episode.poses[:4], poses[:4])


def test_a_bag_without_joint_states_gives_nan_poses_and_says_so(tmp_path):
    make_session(tmp_path / "s", [EpisodeSpec(steps=4), EpisodeSpec(steps=3)])
    data = load_session(tmp_path / "s")
    assert data.poses.shape == (7, 3) and np.all(np.isnan(data.poses))
    assert data.report.total["samples_without_pose"] == 7
    assert "7 of 7 samples have no base pose" in data.report.summary()
