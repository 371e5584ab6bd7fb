"""ros2 daemon: its verbs, and the list verbs printing the whole graph, never a part of it."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import subprocess
from typing import Any

import pytest

Ros2 = Callable[..., subprocess.CompletedProcess[str]]

pytestmark = pytest.mark.ros

NAMES = [f'/sbj/part_{k}' for k in range(4)]


@pytest.fixture(scope='module')
def four_nodes(spinning_node: Any, wait_listed: Any) -> Iterator[list[Any]]:
    """Run four nodes, each its own participant, with a parameter and a service each."""
    from std_srvs.srv import Trigger

    def poke(_request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = True
        return response

    holders = []
    for name in NAMES:
        holder = spinning_node(name.rsplit('/', 1)[1], namespace='/sbj')
        holder.node.declare_parameter('gain', 1.5)
        holder.node.create_service(Trigger, f'{name}/poke', poke)
        holders.append(holder.start())
    for name in NAMES:  # running, discovered: what the lists must always show from now on
        wait_listed(['node', 'list'], name)
    yield holders
    for holder in holders:
        holder.stop()


def test_start_status_stop(ros2: Ros2) -> None:
    ros2('daemon', 'stop')
    assert ros2('daemon', 'status').stdout == 'The daemon is not running\n'
    assert ros2('daemon', 'stop').stdout == 'The daemon is not running\n'
    assert ros2('daemon', 'start').stdout == 'The daemon has been started\n'
    assert ros2('daemon', 'status').stdout == 'The daemon is running\n'
    assert ros2('daemon', 'start').stdout == 'The daemon is already running\n'
    result = ros2('daemon', 'stop')
    assert (result.returncode, result.stdout) == (0, 'The daemon has been stopped\n')
    assert ros2('daemon', 'status').stdout == 'The daemon is not running\n'


def test_a_verb_starts_the_daemon_and_later_verbs_reuse_it(four_nodes: Any, ros2: Ros2) -> None:
    from sbj_ros2cli import daemon

    ros2('daemon', 'stop')
    assert ros2('node', 'list').returncode == 0
    client = daemon.connect()
    assert client is not None, 'the first verb left no daemon'
    try:
        first = client.request('status')
    finally:
        client.close()
    assert first['complete'] and first['age_s'] >= daemon.COMPLETE_AFTER_S
    assert ros2('topic', 'list').returncode == 0
    client = daemon.connect()
    assert client is not None
    try:
        assert client.request('status')['pid'] == first['pid']
    finally:
        client.close()
    # The daemon's node is hidden: listed with -a only, as stock.
    listed = ros2('node', 'list').stdout.split()
    assert not any('_ros2cli_daemon' in n for n in listed)
    assert any('_ros2cli_daemon' in n for n in ros2('node', 'list', '-a').stdout.split())


@pytest.mark.slow
def test_the_list_verbs_print_the_whole_graph_every_time(four_nodes: Any, ros2: Ros2) -> None:
    # Every run from a fresh daemon (the worst case: nothing discovered yet), then with
    # --no-daemon: every node and every service, each time.
    services = {f'{name}/poke' for name in NAMES}
    runs = []
    for _ in range(4):
        ros2('daemon', 'stop')
        nodes = ros2('node', 'list').stdout.split()
        listed = set(ros2('service', 'list').stdout.split())
        runs.append(('daemon', set(NAMES) - set(nodes), services - listed))
    for _ in range(3):
        nodes = ros2('node', 'list', '--no-daemon').stdout.split()
        listed = set(ros2('service', 'list', '--no-daemon').stdout.split())
        runs.append(('no daemon', set(NAMES) - set(nodes), services - listed))
    missing = [run for run in runs if run[1] or run[2]]
    assert not missing, f'runs that missed nodes or services: {missing}'


def test_param_verbs_through_the_daemon_and_without(four_nodes: Any, ros2: Ros2) -> None:
    from rclpy.parameter import Parameter

    for extra in ((), ('--no-daemon',)):
        result = ros2('param', 'set', NAMES[0], 'gain', '2.5', *extra)
        assert (result.returncode, result.stdout) == (0, 'Set parameter successful\n'), result
        result = ros2('param', 'get', NAMES[0], 'gain', *extra)
        assert (result.returncode, result.stdout) == (0, 'Double value is: 2.5\n'), result
        assert four_nodes[0].node.get_parameter('gain').value == 2.5
        four_nodes[0].node.set_parameters([Parameter('gain', value=1.5)])
        result = ros2('param', 'get', '/sbj/nobody', 'gain', *extra)
        assert (result.returncode, result.stderr.strip()) == (1, 'Node not found'), result
