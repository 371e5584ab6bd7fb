"""The one Jazzy-correct main() idiom of every SBJ node."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
import contextlib
import faulthandler
import functools
import gc
import os
import signal
import sys
import threading
from typing import Any, TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sbj_model import ModelError

NAMESPACE = '/sbj'


class StartupError(Exception):
    """A node cannot start with the parameters it was given; the message says why."""


InitT = TypeVar('InitT', bound=Callable[..., None])


def released_on_failure(init: InitT) -> InitT:
    """Decorate a node's __init__: if it raises, the node's entities are destroyed first.

    Else a node that failed half-way (a bad parameter) keeps its publishers on the graph for
    as long as its object lives, its role claim among them (sbj_ros.claims), and the next
    node of that role in the process would refuse to run.
    """

    @functools.wraps(init)
    def wrapper(self: Node, *args: Any, **kwargs: Any) -> None:
        try:
            init(self, *args, **kwargs)
        except BaseException:
            with contextlib.suppress(Exception):  # Node.__init__ itself may have failed
                Node.destroy_node(self)
            raise

    return wrapper  # type: ignore[return-value]


#: Set by SIGINT; the spin loop looks at it at least every STOP_POLL_S.
_STOP = threading.Event()
STOP_POLL_S = 0.1


def _stop_requested(_signum: int, _frame: object) -> None:
    """Ask the spin loop to end (rclpy's own handler shuts the context down too)."""
    _STOP.set()


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node, spin it until SIGINT/SIGTERM or an external shutdown, clean up.

    A node that cannot start (bad parameter file, bad value) prints why and exits 1; a node
    that stops itself for a failure (it sets `exit_code` and shuts its context down) exits
    with that code.
    """
    # rclpy's SIGINT handler shuts the context down and then calls the handler it found:
    # Python's default would raise KeyboardInterrupt wherever the main thread is, even inside
    # a destructor ("Exception ignored in Future.__del__"). The shutdown is the whole stop.
    signal.signal(signal.SIGINT, _stop_requested)
    # A node that does not stop can be asked where it hangs: `kill -USR1 <pid>` prints every
    # thread's stack to stderr (the tests do so before they kill a node that hung).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    rclpy.init(args=None if args is None else list(args))
    node: Node | None = None
    executor: SingleThreadedExecutor | None = None
    try:
        # The executor first: a SIGINT right after start-up must not land inside its
        # constructor (rclpy then prints an AttributeError from Executor.__del__).
        executor = SingleThreadedExecutor()
        try:
            node = make_node()
        except (StartupError, ModelError, ValueError, OSError) as err:
            if not rclpy.ok():
                return 0  # stopped while starting: whatever failed, failed for that
            print(f'[ERROR] cannot start: {err}', file=sys.stderr)
            return 1
        except Exception:
            if not rclpy.ok():
                return 0
            raise
        executor.add_node(node)
        # What start-up allocated lives as long as the node: out of the collector's sight,
        # a full collection on the critical path walks only what the callbacks make.
        gc.collect()
        gc.freeze()
        # Not executor.spin(): the stop must not depend on rclpy's shutdown waking the wait.
        while rclpy.ok() and not _STOP.is_set():
            executor.spin_once(timeout_sec=STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy can fail to take a message whose context a SIGINT has just shut down: that is
        # a normal stop. Anything else is not.
        if rclpy.ok():
            raise
    finally:
        code = int(getattr(node, 'exit_code', 0))
        with teardown_watchdog(code):
            # As rclpy.spin does: the node leaves the executor, the executor is not shut down
            # (shutting it down after a SIGINT has shut the context down crashed 1 stop in 25).
            if executor is not None and node is not None:
                executor.remove_node(node)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return int(getattr(node, 'exit_code', 0))


#: How long the teardown of rclpy may take before the process exits without it [s].
TEARDOWN_TIMEOUT_S = 10.0


@contextlib.contextmanager
def teardown_watchdog(code: int, timeout_s: float = TEARDOWN_TIMEOUT_S) -> Iterator[None]:
    """Exit the process with `code` if the block (rclpy's teardown) hangs for timeout_s.

    Seen about once in 100 stops: destroy_node() never returned from destroying the node's
    type-description service (the thread stacks, printed by the tests' SIGUSR1, showed no
    other Python thread). The node's work has ended by then, and the graph entries go with
    the process, so the stop goes on without the teardown and says so.
    """
    done = threading.Event()

    def watch() -> None:
        if not done.wait(timeout_s):
            print(f'[WARN] the stop hung for {timeout_s:g} s inside rclpy\'s teardown; exiting '
                  'without it', file=sys.stderr, flush=True)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
            os._exit(code)

    watcher = threading.Thread(target=watch, name='teardown watchdog', daemon=True)
    watcher.start()
    try:
        yield
    finally:
        done.set()
