"""The injector's parameter handling, in-process: every change goes through one validator."""

import re

import numpy as np
import pytest
from rclpy.parameter import Parameter

from dart_teleop.injector import Injector

SIGMA = [4e-4, 1e-4, 0.0, 1e-4, 2e-4, 0.0, 0.0, 0.0, 9e-4]


@pytest.fixture
def injector(ros_context):
    node = Injector(
        context=ros_context,
        parameter_overrides=[
            Parameter("mode", value="gaussian"),
            Parameter("sigma", value=SIGMA),
            Parameter("seed", value=5),
        ],
    )
    yield node
    node.destroy_node()


def set_one(node, name, value, kind=None):
    param = Parameter(name, kind, value) if kind else Parameter(name, value=value)
    return node.set_parameters([param])[0]


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("sigma", [float("nan"), *SIGMA[1:]], r"Sigma must be finite"),
        ("sigma", [1e-4, 0.0, 0.0, 1e-4], r"sigma must have 9 values .*got 4"),
        ("sigma", [1e-4, 5e-5, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4], r"Sigma must be symmetric"),
        ("sigma", [1e-4, 0.0, 0.0, 0.0, -1e-4, 0.0, 0.0, 0.0, 1e-4], r"positive semi-definite"),
        ("mode", "gauss", r"mode must be one of \[.*'gaussian'.*got 'gauss'"),
        ("beta", 1.5, r"beta"),
        ("epsilon", -0.5, r"epsilon"),
        ("max_linear", 0.0, r"max_linear"),
    ],
)
def test_bad_parameter_is_refused_with_its_reason_and_nothing_changes(
    injector, name, value, reason
):
    before = injector.model
    result = set_one(injector, name, value)
    assert not result.successful
    assert re.search(reason, result.reason), result.reason
    assert injector.model is before
    np.testing.assert_array_equal(injector.get_parameter("sigma").value, SIGMA)


def test_good_changes_are_applied(injector):
    new = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4]
    assert set_one(injector, "sigma", new).successful
    np.testing.assert_array_equal(injector.model.config.sigma, np.reshape(new, (3, 3)))
    assert set_one(injector, "mode", "isotropic").successful
    assert injector.model.config.mode == "isotropic"
    assert set_one(injector, "max_angular", 0.5).successful
    np.testing.assert_array_equal(injector.model.config.limits, [0.2, 0.2, 0.5])


def test_setting_the_seed_reseeds(injector):
    label = np.array([0.05, 0.0, -0.05])
    assert set_one(injector, "seed", 9).successful
    first = [injector.model(label, injector.rng) for _ in range(3)]
    assert set_one(injector, "seed", 9).successful
    again = [injector.model(label, injector.rng) for _ in range(3)]
    np.testing.assert_array_equal(first, again)


def test_dagger_mode_subscribes_to_the_robot_only_while_needed(injector):
    def robot_subscribed():
        return any(s.topic_name.endswith("dart/robot/cmd_vel") for s in injector.subscriptions)

    assert not robot_subscribed()
    assert set_one(injector, "mode", "dagger").successful
    assert robot_subscribed()
    assert set_one(injector, "mode", "none").successful
    assert not robot_subscribed()


def test_bad_start_up_parameters_refuse_to_start(ros_context):
    with pytest.raises(ValueError, match="Sigma must be symmetric"):
        Injector(
            context=ros_context,
            parameter_overrides=[Parameter("sigma", value=[1e-4, 1.0] + [0.0] * 7)],
        )
