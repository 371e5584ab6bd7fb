"""`ros2 daemon start|stop|status`: a process that keeps the graph, so that verbs answer at once.

A fresh process discovers the participants already running only as they re-announce
themselves (Fast DDS: every 3 s), so a verb that starts its own node either waits that long or
prints a partial graph. The daemon is one long-lived hidden node per graph (ROS_DOMAIN_ID,
discovery range, static peers, RMW): the list and info verbs ask it for the graph, the
parameter verbs have it make the service calls (its clients are matched already). It answers
graph questions only once it has been up for COMPLETE_AFTER_S, one announcement period and the
endpoint exchange, so what it lists is the whole graph. It listens on a Unix socket in a folder
only its user can open (loopback only, authenticated with a key file), is started by the first
verb that needs it, and exits after IDLE_TIMEOUT_S without a request or on `ros2 daemon stop`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
import contextlib
import errno
import fcntl
import hashlib
import os
from pathlib import Path
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, TypeVar

from .errors import Ros2CliError

_Answer = TypeVar('_Answer')

#: Fast DDS re-announces a participant every 3 s (leaseDuration_announcementperiod); a new
#: observer has heard every running participant after one period, their endpoints shortly
#: after (0.5 s: EDP on loopback takes tens of milliseconds).
COMPLETE_AFTER_S = 3.5
#: A graph answer waits until the graph has not changed for QUIET_S (at most QUIET_MAX_S).
QUIET_S = 0.1
QUIET_MAX_S = 1.0
#: The daemon exits after this long without a request (as stock ros2cli's daemon).
IDLE_TIMEOUT_S = 2 * 60 * 60
#: How long a verb waits for a daemon it started to listen.
START_TIMEOUT_S = 15.0
#: Service clients the daemon keeps matched (one per service type and name).
_CLIENT_CACHE_SIZE = 64


def graph_key() -> str:
    """Return a short key of the environment that decides which graph a node joins."""
    fields = [os.environ.get(name, '') for name in (
        'ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY',
        'RMW_IMPLEMENTATION', 'FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_DISCOVERY_SERVER')]
    return hashlib.sha256('\0'.join(fields).encode()).hexdigest()[:16]


def daemon_dir() -> Path:
    """Return this user's folder for the daemons' sockets, keys and logs (mode 0700)."""
    base = os.environ.get('XDG_RUNTIME_DIR') or tempfile.gettempdir()
    folder = Path(base) / f'sbj_ros2cli-{os.getuid()}'
    folder.mkdir(mode=0o700, exist_ok=True)
    if folder.stat().st_uid != os.getuid() or folder.stat().st_mode & 0o077:
        raise Ros2CliError(f'{folder} must belong to you and be private (chmod 700 {folder})')
    return folder


def _paths() -> tuple[Path, Path, Path, Path]:
    folder = daemon_dir()
    key = graph_key()
    return (folder / f'daemon-{key}.sock', folder / f'daemon-{key}.key',
            folder / f'daemon-{key}.lock', folder / f'daemon-{key}.log')


# ---- the verbs' side


class DaemonClient:
    """A connection to the running daemon of this graph."""

    def __init__(self, connection: Any) -> None:
        self._connection = connection

    def request(self, kind: str, *args: Any) -> Any:
        """Send one request; return its value, or raise Ros2CliError with the daemon's reason."""
        try:
            self._connection.send((kind, *args))
            status, value = self._connection.recv()
        except (EOFError, OSError) as err:
            raise Ros2CliError(f'the ros2 daemon went away ({err}); try again') from err
        if status != 'ok':
            raise Ros2CliError(str(value))
        return value

    def close(self) -> None:
        """Close the connection (the daemon runs on)."""
        with contextlib.suppress(OSError):
            self._connection.close()


def connect() -> DaemonClient | None:
    """Return a client of the running daemon, or None if none listens."""
    from multiprocessing.connection import Client

    sock, key_file, _lock, _log = _paths()
    try:
        key = key_file.read_bytes()
        return DaemonClient(Client(str(sock), family='AF_UNIX', authkey=key))
    except (FileNotFoundError, ConnectionRefusedError, ConnectionResetError, EOFError):
        return None
    except OSError as err:
        if err.errno in (errno.ENOENT, errno.ECONNREFUSED, errno.ENOTSOCK):
            return None
        raise
    except Exception:  # multiprocessing's AuthenticationError: a key from another daemon
        return None


def spawn() -> subprocess.Popen[bytes]:
    """Start a daemon for this graph in its own session; it outlives this process."""
    _sock, _key, _lock, log = _paths()
    with log.open('ab') as out:
        return subprocess.Popen([sys.executable, '-m', 'sbj_ros2cli.daemon'],
                                stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True, close_fds=True, env=dict(os.environ))


def connect_or_start(timeout_s: float = START_TIMEOUT_S) -> DaemonClient:
    """Return a client of this graph's daemon, starting one if none runs."""
    client = connect()
    if client is not None:
        return client
    process = spawn()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        client = connect()
        if client is not None:
            return client
        code = process.poll()
        if code not in (None, 0):
            log = _paths()[3]
            raise Ros2CliError(f'the ros2 daemon could not start (exit {code}); see {log}')
        time.sleep(0.05)
    raise Ros2CliError(f'the ros2 daemon did not start within {timeout_s:g} s; see '
                       f'{_paths()[3]}')


# ---- the daemon's side


class GraphDaemon:
    """The daemon's node, its executor thread and the request handlers."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        self.context = Context()
        rclpy.init(args=[], context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        domain = os.environ.get('ROS_DOMAIN_ID', '0')
        self.node = Node(f'_ros2cli_daemon_{domain}_{graph_key()[:8]}', context=self.context,
                         start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.started = time.monotonic()
        self.last_request = self.started
        self.stopping = threading.Event()
        self._clients: dict[tuple[str, str], Any] = {}
        self._clients_lock = threading.Lock()
        self._spinner = threading.Thread(target=self._spin, name='executor', daemon=True)
        self._spinner.start()

    def _spin(self) -> None:
        while not self.stopping.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.1)

    def age_s(self) -> float:
        """Return how long the daemon has been discovering [s]."""
        return time.monotonic() - self.started

    def handle(self, request: tuple[Any, ...]) -> Any:
        """Answer one request; raise Ros2CliError (sent back as the reason) if it fails."""
        self.last_request = time.monotonic()
        kind, *args = request
        handlers: dict[str, Callable[..., Any]] = {
            'status': self._status, 'graph': self._graph, 'topic_info': self._topic_info,
            'node_info': self._node_info, 'call': self._call, 'stop': self._stop}
        handler = handlers.get(kind)
        if handler is None:
            raise Ros2CliError(f'unknown daemon request {kind!r}')
        return handler(*args)

    def _status(self) -> dict[str, Any]:
        return {'pid': os.getpid(), 'age_s': self.age_s(),
                'complete': self.age_s() >= COMPLETE_AFTER_S,
                'node': self.node.get_fully_qualified_name()}

    def _settled(self, snapshot: Callable[[], _Answer],
                 whole: Callable[[_Answer], bool] = lambda _answer: True) -> _Answer:
        """Return snapshot() once the graph is complete and the answer holds still.

        whole(answer) False (an endpoint whose node is not known yet) waits on as a change
        does, at most QUIET_MAX_S.
        """
        wait = COMPLETE_AFTER_S - self.age_s()
        if wait > 0:
            time.sleep(wait)
        # A node that started a moment ago is matched with its endpoints over some tens of
        # milliseconds: the answer waits until it holds still for QUIET_S.
        answer = snapshot()
        deadline = time.monotonic() + QUIET_MAX_S
        while time.monotonic() < deadline:
            time.sleep(QUIET_S)
            again = snapshot()
            if again == answer and whole(again):
                break
            answer = again
        return answer

    def _graph(self) -> dict[str, Any]:
        return self._settled(self._snapshot)

    def _topic_info(self, topic: str) -> dict[str, Any] | None:
        """Answer `ros2 topic info`: the topic's types and endpoints as plain data."""
        from .graph import UNKNOWN_NODE_NAME, collect_topic_info

        def snapshot() -> dict[str, Any] | None:
            info = collect_topic_info(self.node, topic)
            return None if info is None else info.to_plain()

        def whole(plain: dict[str, Any] | None) -> bool:
            # Fast DDS reports an endpoint before the node that owns it (for some ms).
            return plain is None or all(
                e['node_name'] != UNKNOWN_NODE_NAME
                for e in plain['publishers'] + plain['subscriptions'])

        return self._settled(snapshot, whole)

    def _node_info(self, name: str) -> dict[str, Any] | None:
        """Answer `ros2 node info`: the node's endpoint names and types as plain data."""
        from .graph import collect_node_info

        def snapshot() -> dict[str, Any] | None:
            info = collect_node_info(self.node, name)
            return None if info is None else info.to_plain()

        return self._settled(snapshot)

    def _snapshot(self) -> dict[str, Any]:
        node = self.node
        return {'own': node.get_fully_qualified_name(),
                'nodes': sorted(node.get_node_names_and_namespaces()),
                'topics': sorted(node.get_topic_names_and_types()),
                'services': sorted(node.get_service_names_and_types())}

    def _client(self, srv_type_name: str, service: str) -> Any:
        from .msgyaml import import_type

        with self._clients_lock:
            key = (srv_type_name, service)
            client = self._clients.get(key)
            if client is None:
                if len(self._clients) >= _CLIENT_CACHE_SIZE:
                    old_key = next(iter(self._clients))
                    self.node.destroy_client(self._clients.pop(old_key))
                client = self.node.create_client(import_type(srv_type_name, kind='srv'),
                                                 service)
                self._clients[key] = client
            return client

    def _call(self, srv_type_name: str, service: str, request_bytes: bytes,
              ready_timeout_s: float, timeout_s: float | None,
              resend_after_s: float | None) -> bytes:
        """Call a service for a verb; return the serialised response."""
        from rclpy.serialization import deserialize_message, serialize_message

        client = self._client(srv_type_name, service)
        srv_type = client.srv_type
        if not _wait(client.service_is_ready, ready_timeout_s):
            raise Ros2CliError('Wait for service timed out')
        request = deserialize_message(request_bytes, srv_type.Request)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _future, done=done: done.set())
            wait = resend_after_s
            if deadline is not None:
                left = max(0.0, deadline - time.monotonic())
                wait = left if wait is None else min(wait, left)
            if done.wait(wait):
                break
            client.remove_pending_request(future)
            if resend_after_s is None or (deadline is not None and time.monotonic() >= deadline):
                raise Ros2CliError(f"Timed out waiting for the response of '{service}'")
        if future.exception() is not None:
            raise Ros2CliError(
                f"Exception while calling service of node '{service}': {future.exception()}")
        return bytes(serialize_message(future.result()))

    def _stop(self) -> str:
        self.stopping.set()
        return 'stopping'

    def close(self) -> None:
        """Stop spinning and leave the graph."""
        import rclpy

        self.stopping.set()
        self._spinner.join(timeout=2.0)
        with contextlib.suppress(Exception):
            self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _wait(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def _serve_connection(daemon: GraphDaemon, connection: Any) -> None:
    with contextlib.closing(connection):
        while not daemon.stopping.is_set():
            try:
                request = connection.recv()
            except (EOFError, OSError):
                return
            try:
                reply: tuple[str, Any] = ('ok', daemon.handle(request))
            except Ros2CliError as err:
                reply = ('error', str(err))
            except Exception as err:  # a bad request must not end the daemon
                reply = ('error', f'{type(err).__name__}: {err}')
            try:
                connection.send(reply)
            except OSError:
                return


def serve() -> int:
    """Run the daemon of this graph until `ros2 daemon stop`, a signal or the idle timeout."""
    from multiprocessing.connection import Listener

    sock, key_file, lock_file, _log = _paths()
    lock = lock_file.open('a')
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return 0  # another daemon of this graph runs (or is starting): it serves
    with contextlib.suppress(FileNotFoundError):
        sock.unlink()  # left by a daemon that was killed
    key = secrets.token_bytes(32)
    fd = os.open(key_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, 'wb') as out:
        out.write(key)
    daemon = GraphDaemon()
    listener = Listener(str(sock), family='AF_UNIX', authkey=key)

    def on_signal(_signum: int, _frame: object) -> None:
        daemon.stopping.set()

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, on_signal)

    def accept() -> None:
        while not daemon.stopping.is_set():
            try:
                connection = listener.accept()
            except OSError:
                if daemon.stopping.is_set():
                    return
                continue
            except Exception:  # a client with the wrong key: refused, the daemon goes on
                continue
            threading.Thread(target=_serve_connection, args=(daemon, connection),
                             daemon=True).start()

    threading.Thread(target=accept, name='accept', daemon=True).start()
    try:
        while not daemon.stopping.wait(1.0):
            if time.monotonic() - daemon.last_request > IDLE_TIMEOUT_S:
                break
    finally:
        with contextlib.suppress(OSError):
            listener.close()  # removes the socket file
        daemon.close()
        lock.close()
    return 0


# ---- ros2 daemon


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 daemon`."""
    parser = subparsers.add_parser('daemon', help='Various daemon related sub-commands')
    parser.set_defaults(parser=parser)
    verbs = parser.add_subparsers(title='Commands', metavar='')
    verbs.add_parser('start', help='Start the daemon if it isn\'t running').set_defaults(
        main=start_main)
    verbs.add_parser('stop', help='Stop the daemon if it is running').set_defaults(
        main=stop_main)
    verbs.add_parser('status', help='Output the status of the daemon').set_defaults(
        main=status_main)


def start_main(args: argparse.Namespace) -> int | str:
    """Start the daemon of this graph unless it runs."""
    client = connect()
    if client is not None:
        client.close()
        print('The daemon is already running')
        return 0
    connect_or_start().close()
    print('The daemon has been started')
    return 0


def stop_main(args: argparse.Namespace) -> int | str:
    """Stop the daemon of this graph if it runs, and wait until it has."""
    client = connect()
    if client is None:
        print('The daemon is not running')
        return 0
    try:
        client.request('stop')
    finally:
        client.close()
    deadline = time.monotonic() + 5.0
    lock_file = _paths()[2]
    while time.monotonic() < deadline:
        with lock_file.open('a') as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                time.sleep(0.05)
                continue
            fcntl.flock(lock, fcntl.LOCK_UN)
            break
    print('The daemon has been stopped')
    return 0


def status_main(args: argparse.Namespace) -> int | str:
    """Say whether the daemon of this graph runs."""
    client = connect()
    if client is None:
        print('The daemon is not running')
        return 0
    client.close()
    print('The daemon is running')
    return 0


if __name__ == '__main__':
    sys.exit(serve())
