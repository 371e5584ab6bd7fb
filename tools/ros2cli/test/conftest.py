"""Fixtures of the ros2 command's tests: the command itself and nodes in their own context."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import os
from pathlib import Path
import shutil
import subprocess
import sys
import threading

import pytest

# The pure modules are tested from the source tree, installed or not.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _ros2_is_ours() -> bool:
    path = shutil.which('ros2')
    if path is None:
        return False
    try:
        return 'sbj_ros2cli' in Path(path).read_text(errors='ignore')[:4000]
    except OSError:
        return False


@pytest.fixture(scope='session')
def ros2_command() -> str:
    """Return the `ros2` on PATH when it is this package's (skip on a full ROS install)."""
    if not _ros2_is_ours():
        pytest.skip('ros2 on PATH is not sbj_ros2cli (a system ros2cli is used there)')
    path = shutil.which('ros2')
    assert path is not None
    return path


@pytest.fixture(scope='session')
def ros2(ros2_command: str) -> Callable[..., subprocess.CompletedProcess[str]]:
    """Return a function running `ros2 ARGS...` to completion."""
    def run(*args: str, timeout: float = 30.0,
            env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
        return subprocess.run([ros2_command, *args], capture_output=True, text=True,
                              timeout=timeout, check=False, env=env or dict(os.environ))
    return run


class SpinningNode:
    """A node of its own context, spun by a thread until stopped."""

    def __init__(self, name: str, namespace: str = '/') -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass

    def start(self) -> SpinningNode:
        self._thread.start()
        return self

    def stop(self) -> None:
        import rclpy

        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5)
        self.node.destroy_node()


@pytest.fixture(scope='module')
def spinning_node() -> Iterator[type[SpinningNode]]:
    """Give tests the SpinningNode class (conftest modules are not importable)."""
    yield SpinningNode


@pytest.fixture(scope='session')
def wait_listed(ros2: Callable[..., subprocess.CompletedProcess[str]]
                ) -> Callable[[list[str], str], None]:
    """Return wait(argv, name): run `ros2 ARGV` until its output lists name (at most 20 s).

    A node that started a moment ago is discovered within one announcement period (3 s), by
    the daemon as by any participant: a test waits for that, as a user would, before it
    looks at the node's details.
    """
    import time

    def wait(argv: list[str], name: str) -> None:
        deadline = time.monotonic() + 20.0
        while name not in ros2(*argv).stdout.split():
            assert time.monotonic() < deadline, f'`ros2 {" ".join(argv)}` never listed {name}'

    return wait
