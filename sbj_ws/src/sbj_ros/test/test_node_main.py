"""run_node's helpers: a hung teardown ends the process, a failed constructor leaves nothing."""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import pytest


def test_a_hung_teardown_exits_with_the_nodes_code_and_says_so() -> None:
    code = ('import time\n'
            'from sbj_ros.node_main import teardown_watchdog\n'
            'with teardown_watchdog(7, timeout_s=0.3):\n'
            '    time.sleep(30)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 7
    assert "[WARN] the stop hung for 0.3 s inside rclpy's teardown" in result.stderr
    assert 'File "<string>", line 4' in result.stderr  # the stacks, for the report


def test_a_quick_teardown_is_left_alone() -> None:
    code = ('from sbj_ros.node_main import teardown_watchdog\n'
            'with teardown_watchdog(7, timeout_s=5.0):\n'
            '    pass\n'
            'print("after")\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert (result.returncode, result.stdout) == (0, 'after\n'), result.stderr


@pytest.mark.ros
def test_a_constructor_that_fails_destroys_what_it_made(ros_context: Any) -> None:
    from rclpy.node import Node
    from sbj_ros.node_main import StartupError, released_on_failure
    from std_msgs.msg import String

    made: list[Node] = []

    class Failing(Node):
        @released_on_failure
        def __init__(self) -> None:
            super().__init__('failing', context=ros_context)
            made.append(self)
            self.create_publisher(String, 'claims_like', 1)
            raise StartupError('bad parameter')

    observer = Node('observer', context=ros_context)
    try:
        with pytest.raises(StartupError):
            Failing()
        assert not list(made[0].publishers)  # its publisher went with it
        assert observer.count_publishers('/claims_like') == 0
    finally:
        observer.destroy_node()
