"""The pretrained trunk, on both sides of the import layering: dart_trainer.pretrain (config,
training from given render arrays, the cache that only loads, loading into the policy and
fitting from it) and dart_bringup.pretrain (privileged targets, renders of the simulator, the
build on a cache miss, ensure_trunk for the experiment and the screen, the CLI)."""

import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch

from dart_bringup import pretrain as building
from dart_bringup.config import load_profile
from dart_bringup.experiment import Experiment
from dart_bringup.pretrain import build_trunk, ensure_trunk, targets
from dart_bringup.screen import main as screen_main
from dart_trainer import pretrain
from dart_trainer.offline import learner_config
from dart_trainer.policy_net import PolicyNet
from dart_trainer.pretrain import Renders, TrunkConfig, cached_trunk, train_trunk
from dart_trainer.training import TrainConfig, fit, predict
from hsr_sim import model as world

TINY = TrunkConfig(images=12, val_images=8, poses_per_layout=4, epochs=2, batch_size=4)
PARKED = np.array([0.0, 0.0, 0.05, 1.0, 0.0, 0.0, 0.0])  # on the floor: off the shelf


def layout(**xy) -> np.ndarray:
    """Object poses (N, 7), goal first, every object parked off the shelf but those named."""
    poses = np.tile(PARKED, (len(world.OBJECT_NAMES), 1))
    for name, (x, y) in xy.items():
        spec = world.OBJECTS[world.OBJECT_NAMES.index(name)]
        poses[world.OBJECT_NAMES.index(name), :3] = (x, y, world.SHELF_Z + spec.half_extents[2])
    return poses


def cell_centre(row, col, grid=(2, 6)):
    depth, width = world.SHELF_DEPTH / grid[0], world.SHELF_WIDTH / grid[1]
    return world.SHELF_X0 + (row + 0.5) * depth, -world.SHELF_WIDTH / 2 + (col + 0.5) * width


def test_the_bay_label_is_the_side_of_the_divider_the_goal_stands_on():
    assert targets([0, 0, 0], layout(mustard_bottle=(1.0, 0.30)))[0] == 1  # y > 0: left
    assert targets([0, 0, 0], layout(mustard_bottle=(1.0, -0.30)))[0] == 0
    # The robot's pose does not change which bay the goal is in.
    assert targets([0.3, -0.6, 0.25], layout(mustard_bottle=(1.0, 0.26)))[0] == 1


def test_the_offset_is_goal_minus_fingertips_in_the_base_frame():
    tip_x, tip_y = world.GRIPPER_OFFSET
    # Facing the shelf from the origin: the goal 0.2 m beyond the fingertips, 0.1 m left.
    _, offset, _ = targets([0, 0, 0], layout(mustard_bottle=(tip_x + 0.2, tip_y + 0.1)))
    np.testing.assert_allclose(offset, [0.2, 0.1], atol=1e-12)
    # Turned by +90 degrees: the world's +x lies on the base's right (-y).
    base = [0.1, -0.2, np.pi / 2]
    fingertips = np.array([0.1 - tip_y, -0.2 + tip_x])
    _, offset, _ = targets(base, layout(mustard_bottle=tuple(fingertips + np.array([0.3, 0.05]))))
    np.testing.assert_allclose(offset, [0.05, -0.3], atol=1e-12)


def test_occupancy_marks_exactly_the_cells_objects_stand_in():
    poses = layout(mustard_bottle=cell_centre(1, 4), master_chef_can=cell_centre(0, 0))
    _, _, cells = targets([0, 0, 0], poses)
    expected = np.zeros(12)
    expected[[1 * 6 + 4, 0]] = 1
    np.testing.assert_array_equal(cells, expected)
    # A box straddling two cells' border occupies both; a bigger grid has more cells.
    x, y = cell_centre(0, 2)
    _, _, cells = targets([0, 0, 0], layout(sugar_box=(x, y + 0.1)))
    assert np.flatnonzero(cells).tolist() == [2, 3]
    assert targets([0, 0, 0], poses, grid=(3, 4))[2].shape == (12,)


def test_renders_share_a_layout_per_group_and_draw_base_poses_in_the_ranges():
    out = building.render(TINY, 8, 0)
    assert out.images.shape == (8, 128, 128, 3) and out.images.dtype == np.uint8
    low, high = np.array(pretrain.BASE_RANGES).T
    assert np.all((out.base >= low) & (out.base <= high))
    assert out.bay[0] == out.bay[3] and np.array_equal(out.occupancy[4], out.occupancy[7])
    # Another base pose, another image of the same layout.
    assert not np.array_equal(out.images[0], out.images[1])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    cache = tmp_path_factory.mktemp("trunk")
    return cached_trunk(TINY, build=build_trunk, cache=cache), cache


def test_a_tiny_build_is_deterministic(tiny):
    again = build_trunk(TINY)
    trunk, _ = tiny
    assert again.key == trunk.key and set(again.state) == set(trunk.state)
    for name, tensor in trunk.state.items():
        assert torch.equal(tensor, again.state[name]), name
    assert again.mean == trunk.mean and again.metrics["train_loss"] == trunk.metrics["train_loss"]
    for name in ("bay_accuracy", "offset_error_m", "occupancy_accuracy"):
        assert again.metrics[name] == trunk.metrics[name]


def test_the_cache_is_hit_the_second_time_without_rendering(tiny, monkeypatch):
    trunk, cache = tiny
    assert (cache / TINY.key / "trunk.pt").is_file() and trunk.path == cache / TINY.key

    def no_render(*args, **kwargs):
        raise AssertionError("rendered although the trunk is cached")

    monkeypatch.setattr(building, "render", no_render)
    again = cached_trunk(TINY, build=build_trunk, cache=cache)
    monkeypatch.setenv(pretrain.ENV_VAR, str(cache))  # the cache dir by environment
    state = pretrain.pretrained_trunk(TINY)  # no build needed: it is cached
    for name, tensor in trunk.state.items():
        assert torch.equal(again.state[name], tensor) and torch.equal(state[name], tensor)
    assert again.metrics == trunk.metrics
    other = TrunkConfig(images=12, val_images=8, epochs=2, seed=1)
    with pytest.raises(AssertionError, match="rendered"):  # another config: another key
        cached_trunk(other, build=build_trunk, cache=cache)


def test_without_a_build_a_missing_trunk_is_refused_with_the_command_that_builds_it(tmp_path):
    other = TrunkConfig(images=12, val_images=8, epochs=2, seed=1)
    with pytest.raises(ValueError, match=rf"trunk '{other.key}': not built yet") as err:
        cached_trunk(other, cache=tmp_path)
    assert "`ros2 run dart_bringup pretrain --images 12 --val-images 8 --seed 1 --epochs 2`" in (
        str(err.value)
    )
    assert "--epochs 2` (no flag sets batch_size: call" in pretrain.build_command(TINY)
    assert pretrain.build_command(TrunkConfig()) == "`ros2 run dart_bringup pretrain`"
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_the_default_key_is_the_one_the_existing_cache_entry_was_built_under():
    assert TrunkConfig().key == "9ebce6118fb32a47"


def synthetic(config: TrunkConfig, n: int, seed: int) -> Renders:
    """Renders without a simulator: a bright square left (bay 1) or right (bay 0) of centre,
    offset and occupancy drawn at random."""
    rng = np.random.default_rng(seed)
    bay = rng.integers(0, 2, n).astype(np.float32)
    images = rng.integers(0, 60, (n, *config.image_size, 3), dtype=np.uint8)
    for i, left in enumerate(bay):
        images[i, 40:90, 8:56] = 255 if left else 0
        images[i, 40:90, 72:120] = 0 if left else 255
    return Renders(images=images, bay=bay,
                   offset=rng.uniform(-0.3, 0.3, (n, 2)).astype(np.float32),
                   occupancy=rng.integers(0, 2, (n, config.cells)).astype(np.float32),
                   base=np.zeros((n, 3)))  # fmt: skip


def test_the_trainer_trains_a_trunk_from_given_arrays_and_checks_their_shapes():
    config = TrunkConfig(images=32, val_images=16, epochs=4, batch_size=16)
    train, held_out = synthetic(config, 32, 0), synthetic(config, 16, 1)
    trunk = train_trunk(config, train, held_out)
    assert trunk.key == config.key and set(trunk.state) == set(PolicyNet(
        trunk.policy_config()).features.state_dict())  # fmt: skip
    assert trunk.metrics["bay_accuracy"] >= 0.9 and trunk.metrics["renders"] == 16
    assert trunk.metrics["train_loss"][-1] < trunk.metrics["train_loss"][0]
    with pytest.raises(ValueError, match=r"train.occupancy must have shape \(32, 12\)"):
        train_trunk(config, replace(train, occupancy=train.occupancy[:, :6]), held_out)
    with pytest.raises(ValueError, match=r"held_out.images must have shape \(16, 128, 128, 3\)"):
        train_trunk(config, train, synthetic(config, 15, 1))


def test_the_key_covers_the_config_and_the_version(monkeypatch):
    assert TINY.key == TrunkConfig(**TINY.to_dict()).key and len(TINY.key) == 16
    assert TINY.key != TrunkConfig(**{**TINY.to_dict(), "images": 13}).key
    before = TINY.key
    monkeypatch.setattr(pretrain, "VERSION", pretrain.VERSION + 1)
    assert TINY.key != before


def test_the_cache_dir_is_the_argument_else_the_env_var_else_the_default(tmp_path, monkeypatch):
    monkeypatch.delenv(pretrain.ENV_VAR, raising=False)
    assert pretrain.cache_dir() == pretrain.DEFAULT_CACHE.expanduser()
    monkeypatch.setenv(pretrain.ENV_VAR, str(tmp_path / "env"))
    assert pretrain.cache_dir() == tmp_path / "env"
    assert pretrain.cache_dir(tmp_path / "arg") == tmp_path / "arg"


def test_the_trunk_loads_into_policy_net_and_refuses_another_input_convention(tiny):
    trunk, _ = tiny
    config = trunk.policy_config(pose_input=True)
    assert config.trunk == trunk.key and config.mean == trunk.mean
    model = trunk.load_into(PolicyNet(config))
    for name, tensor in model.features.state_dict().items():
        assert torch.equal(tensor, trunk.state[name]), name
    images = np.zeros((2, 128, 128, 3), np.uint8)
    assert predict(model, images, poses=np.zeros((2, 3))).shape == (2, 3)
    with pytest.raises(ValueError, match=r"policy config mean .* differs from trunk"):
        trunk.load_into(PolicyNet(trunk.policy_config().__class__()))


def test_fit_starts_from_the_cached_trunk_and_a_frozen_trunk_stays_as_built(tiny, monkeypatch):
    trunk, cache = tiny
    monkeypatch.setenv(pretrain.ENV_VAR, str(cache))
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (24, 128, 128, 3), dtype=np.uint8)
    labels, poses = rng.uniform(-0.1, 0.1, (24, 3)), rng.uniform(-0.2, 0.2, (24, 3))
    config = TrainConfig(epochs=2, progress=False, freeze_trunk=True)
    model, _ = fit(images, labels, np.repeat(np.arange(4), 6), config,
                   trunk.policy_config(pose_input=True), poses=poses)  # fmt: skip
    for name, tensor in model.features.state_dict().items():
        assert torch.equal(tensor, trunk.state[name]), name
    assert all(p.requires_grad for p in model.parameters())  # given back trainable
    unfrozen, _ = fit(images, labels, np.repeat(np.arange(4), 6), TrainConfig(epochs=1,
                      progress=False), trunk.policy_config(), poses=poses)  # fmt: skip
    assert not torch.equal(unfrozen.features[0].weight, trunk.state["0.weight"])
    monkeypatch.setenv(pretrain.ENV_VAR, str(cache / "elsewhere"))
    with pytest.raises(ValueError, match=f"trunk '{trunk.key}': not in the trunk cache"):
        fit(images, labels, np.repeat(np.arange(4), 6), config, trunk.policy_config())


def with_the_default_key(tiny, cache):
    """A cache holding the tiny trunk's entry under the default config's key."""
    shutil.copytree(tiny[1] / TINY.key, cache / TrunkConfig().key)
    return cache


def test_the_learner_only_loads_the_default_trunk_and_names_the_command_when_missing(
    tiny, tmp_path, monkeypatch
):
    monkeypatch.setenv(pretrain.ENV_VAR, str(tmp_path))
    with pytest.raises(ValueError, match=r"trunk '9ebce6118fb32a47': not built yet.*`ros2 run "
                       r"dart_bringup pretrain`"):  # fmt: skip
        learner_config("default", False, None)
    with_the_default_key(tiny, tmp_path)
    config = learner_config("default", True, None)
    assert config.trunk == TrunkConfig().key and config.pose_input
    with pytest.raises(ValueError, match=f"trunk '{TINY.key}': not in the trunk cache"):
        learner_config(TINY.key, False, None)


def test_ensure_trunk_resolves_a_profile_value_building_the_missing_default_once(
    tiny, tmp_path, monkeypatch, capsys
):
    trunk, cache = tiny
    assert ensure_trunk("") == ""
    assert ensure_trunk(TINY.key, cache=cache) == TINY.key
    with pytest.raises(ValueError, match=f"trunk '{'0' * 16}': not in the trunk cache"):
        ensure_trunk("0" * 16, cache=cache)
    builds = []

    def build(config, progress=False):  # the tiny trunk stands in for a 3-minute build
        builds.append(config)
        return replace(trunk, key=config.key, path=None)

    monkeypatch.setattr(building, "build_trunk", build)
    assert ensure_trunk("default", cache=tmp_path) == TrunkConfig().key
    assert builds == [TrunkConfig()] and "is not built yet: building it once" in (
        capsys.readouterr().out
    )
    assert ensure_trunk("default", cache=tmp_path) == TrunkConfig().key and len(builds) == 1
    loaded = pretrain.load_trunk(TrunkConfig().key, tmp_path)
    assert all(torch.equal(loaded.state[k], v) for k, v in trunk.state.items())


def test_the_experiment_and_the_screen_resolve_the_trunk_once_before_any_episode(
    tiny, tmp_path, monkeypatch, capsys
):
    monkeypatch.setenv(pretrain.ENV_VAR, str(with_the_default_key(tiny, tmp_path / "cache")))
    profile = load_profile("debug")
    assert Experiment(profile, tmp_path / "run", log=None).trunk == ""
    default = profile.override({"trunk": "default"})
    assert Experiment(default, tmp_path / "run", log=None).trunk == TrunkConfig().key
    with pytest.raises(ValueError, match=f"trunk '{'0' * 16}': not in the trunk cache"):
        Experiment(profile.override({"trunk": "0" * 16}), tmp_path / "run", log=None)
    with pytest.raises(SystemExit):
        screen_main(["--profile", "debug", "--trunk", "0" * 16, "--out", str(tmp_path / "s")])
    assert f"trunk '{'0' * 16}': not in the trunk cache" in capsys.readouterr().err
    assert not (tmp_path / "run").exists() and not (tmp_path / "s").exists()


def test_the_cli_builds_then_reads_the_cache_and_prints_the_held_out_accuracies(
    tiny, capsys, tmp_path
):
    args = ["--images", "8", "--val-images", "4", "--epochs", "1", "--cache", str(tmp_path)]
    assert building.main(args) == 0
    first = capsys.readouterr().out
    assert "built in" in first and "goal-bay accuracy" in first and "offset error" in first
    assert "occupancy accuracy" in first and "renders:" in first
    assert building.main(args) == 0
    assert "cached in" in capsys.readouterr().out
    assert pretrain.is_cached(TrunkConfig(images=8, val_images=4, epochs=1).key, tmp_path)
    with pytest.raises(SystemExit):
        building.main(["--images", "0", "--cache", str(tmp_path)])
    assert "images must be a positive integer; got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        building.main(["--threads", "0", "--cache", str(tmp_path)])
    assert "--threads must be a positive integer; got 0" in capsys.readouterr().err
