"""Shared fixtures: a ROS domain of the test's own, and an rclpy context on it."""

import pytest

from dart_bringup.launch import free_domain


@pytest.fixture
def domain():
    """A ROS_DOMAIN_ID no concurrent test run holds, localhost discovery only."""
    with free_domain() as domain_id:
        yield domain_id


@pytest.fixture
def ros_context(domain):
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    yield context
    context.try_shutdown()
