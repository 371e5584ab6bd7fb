"""The one Jazzy-correct main() idiom of every SBJ node."""

from __future__ import annotations

from collections.abc import Callable, Sequence
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sbj_model import ModelError

NAMESPACE = '/sbj'


class StartupError(Exception):
    """A node cannot start with the parameters it was given; the message says why."""


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node, spin it until SIGINT/SIGTERM or an external shutdown, clean up.

    A node that cannot start (bad parameter file, bad value) prints why and exits 1; a node
    that stops itself for a failure (it sets `exit_code` and shuts its context down) exits
    with that code.
    """
    rclpy.init(args=args)
    node: Node | None = None
    executor: SingleThreadedExecutor | None = None
    try:
        # The executor first: a SIGINT right after start-up must not land inside its
        # constructor (rclpy then prints an AttributeError from Executor.__del__).
        executor = SingleThreadedExecutor()
        try:
            node = make_node()
        except (StartupError, ModelError, ValueError, OSError) as err:
            print(f'[ERROR] cannot start: {err}', file=sys.stderr)
            return 1
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy can fail to take a message whose context a SIGINT has just shut down: that is
        # a normal stop. Anything else is not.
        if rclpy.ok():
            raise
    finally:
        # As rclpy.spin does: the node leaves the executor, the executor is not shut down
        # (shutting it down after a SIGINT has shut the context down crashed 1 stop in 25).
        if executor is not None and node is not None:
            executor.remove_node(node)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return int(getattr(node, 'exit_code', 0))
