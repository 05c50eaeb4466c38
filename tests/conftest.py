"""Shared fixtures: a ROS domain of the test's own, and an rclpy context on it."""

import pytest

from dart_bringup.launch import free_domain
from dart_bringup.shm import clean_zombie_segments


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


def pytest_sessionfinish(session, exitstatus):
    """The tests kill nodes on purpose, some outside the launcher: remove the shared memory
    they left (dart_bringup.shm), which would otherwise stay in RAM until reboot."""
    clean_zombie_segments()
