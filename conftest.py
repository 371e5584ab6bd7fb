"""Test isolation for the whole repository: own ROS domain, discovery on this host only."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
import fcntl
import os
from pathlib import Path
import shutil
import signal
import subprocess
import tempfile
import time
from typing import IO, Any

import pytest

# A shell without job control starts `make test &` with SIGINT ignored, and an ignored signal
# stays ignored across exec: every `ros2` verb the tests start would ignore the SIGINT they
# send (seen: `ros2 topic hz` and `ros2 run` not stopping). A handled signal is reset to the
# default in a child, so the suite restores Python's handler for itself and everything it starts.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _claim_domain() -> tuple[int, IO[str]]:
    """Claim a free ROS domain for this pytest process (held until the process ends)."""
    folder = Path(tempfile.gettempdir()) / 'sbj_ros_domains'
    folder.mkdir(exist_ok=True)
    start = os.getpid() % 90
    for offset in range(90):
        domain = 10 + (start + offset) % 90
        handle = (folder / f'{domain}.lock').open('w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain, handle
    raise RuntimeError(f'all ROS domains 10..99 are claimed by other test runs ({folder})')


# One domain per pytest process, so parallel runs on one machine never see each other; the
# lock is released when the process exits. Subprocesses inherit the variables.
_DOMAIN, _DOMAIN_LOCK = _claim_domain()
os.environ['ROS_DOMAIN_ID'] = str(_DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def wait_for(condition: Callable[[], bool], timeout_s: float, spin: Callable[[], None],
             what: str) -> None:
    """Spin until condition() holds; fail the test naming what did not happen."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        spin()


@pytest.fixture(scope='session', autouse=True)
def _stop_the_ros2_daemon() -> Iterator[None]:
    """Stop this session's `ros2` daemon at the end (the verbs start one for its domain)."""
    yield
    ros2 = shutil.which('ros2')
    if ros2 is not None:
        subprocess.run([ros2, 'daemon', 'stop'], capture_output=True, timeout=60, check=False)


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


@contextlib.contextmanager
def node_with_params(make_node: Callable[..., object], *params: str) -> Iterator[Any]:
    """Build a node in a fresh context whose arguments are `-p name:=value` for each param."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    args = ['--ros-args']
    for param in params:
        args += ['-p', param]
    rclpy.init(context=context, args=args)
    node: Any = None
    try:
        node = make_node(context=context)
        yield node
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.fixture
def node_with() -> Callable[..., contextlib.AbstractContextManager[Any]]:
    """Return the helper that builds a node with `-p` parameters in a context of its own."""
    return node_with_params
