"""One node per role on a graph: a second one of a role refuses to run and names the first."""

from __future__ import annotations

import signal
import subprocess
import time

from graph_harness import start_executable, until_up
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NODES = {
    'sim': ('sbj_sim', 'sim_node', ()),
    'driver': ('sbj_driver', 'driver_node', ('emulate:=true',)),
    'deviation': ('sbj_planner', 'deviation_node', ()),
    'tables': ('sbj_planner', 'table_server', ('amplitudes_deg:=[20.0]', 'build_missing:=false')),
    'commander': ('sbj_planner', 'commander_node', ('amplitudes_deg:=[20.0]',)),
}


def _start(name: str) -> subprocess.Popen[str]:
    package, executable, params = NODES[name]
    return start_executable(package, executable, *params)


def _stop(proc: subprocess.Popen[str]) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        output, _ = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        output, _ = proc.communicate()
    return proc.returncode, output


@pytest.mark.parametrize(('first', 'second', 'role'), [
    ('commander', 'commander', '/sbj/commander'),
    ('tables', 'tables', '/sbj/tables'),
    ('deviation', 'deviation', '/sbj/deviation'),
    ('sim', 'sim', 'a plant (simulator or driver)'),
    ('sim', 'driver', 'a plant (simulator or driver)'),
    ('driver', 'sim', 'a plant (simulator or driver)'),
])
def test_a_second_node_of_a_role_refuses_to_run(first: str, second: str, role: str) -> None:
    older = _start(first)
    newer = None
    try:
        older_output = ''.join(until_up(older))
        assert older.poll() is None, older_output
        newer = _start(second)
        started = time.monotonic()
        try:
            output, _ = newer.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            newer.kill()
            output = newer.communicate()[0]
            pytest.fail(f'the second {second} did not refuse within 30 s:\n{output}')
        refused_after_s = time.monotonic() - started
        assert newer.returncode == 1, output
        line = next((x for x in output.splitlines() if 'refusing to run' in x), None)
        assert line is not None and '[ERROR]' in line, output
        assert f'(pid {older.pid} on ' in line and f'already running as {role}' in line, line
        assert f'kill -INT {older.pid}' in line
        assert 'Traceback' not in output
        if second == 'driver':
            # It never touched the drive: refused before bring-up.
            assert 'cannot start: refusing to run' in output and 'OPERATION ENABLED' not in output
        # The older one runs on and stops cleanly (it warns if it saw the newer's claim
        # before that one left, which the newer's quick exit can win).
        assert older.poll() is None
    finally:
        code, rest = _stop(older)
        if newer is not None and newer.poll() is None:
            _stop(newer)
    older_output += rest
    assert code == 0, older_output
    # (A table server without the table on this machine says so as an ERROR; not ours.)
    errors = [x for x in older_output.splitlines()
              if ('[ERROR]' in x or 'Traceback' in x) and 'no usable table' not in x]
    assert not errors, older_output
    print(f'{second} after {first}: refused after {refused_after_s:.2f} s')
