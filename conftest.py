"""Test isolation for the whole repository: own ROS domain, discovery on this host only."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import os
import time

import pytest

# One domain per pytest process, so parallel runs on one machine never see each other.
os.environ['ROS_DOMAIN_ID'] = str(10 + os.getpid() % 90)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def wait_for(condition: Callable[[], bool], timeout_s: float, spin: Callable[[], None],
             what: str) -> None:
    """Spin until condition() holds; fail the test naming what did not happen."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        spin()


@pytest.fixture
def ros_context() -> Iterator[object]:
    """Yield a fresh rclpy context for one test, shut down after it."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def waiter() -> Callable[[Callable[[], bool], float, Callable[[], None], str], None]:
    """Return the wait_for helper (test modules are imported in isolation)."""
    return wait_for
