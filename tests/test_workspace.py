"""The workspace as built: packages import, interfaces cross DDS, executables start and stop."""

from __future__ import annotations

import importlib
import os
from pathlib import Path
import signal
import subprocess

from graph_harness import start_executable, until_up
import pytest

PYTHON_PACKAGES = ['sbj_model', 'sbj_ros', 'sbj_planner', 'sbj_sim', 'sbj_driver', 'sbj_bringup',
                   'sbj_analysis']
EXECUTABLES = [
    ('sbj_sim', 'sim_node'),
    ('sbj_driver', 'driver_node'),  # against its drive emulator: there is no CAN bus here
    ('sbj_planner', 'deviation_node'),
    ('sbj_planner', 'table_server'),
    ('sbj_planner', 'commander_node'),
]


def install_prefix(package: str) -> Path:
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(package))


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_package_imports(package: str) -> None:
    module = importlib.import_module(package)
    assert module.__doc__


# "No rclpy in sbj_model", with the rest of docs/architecture.md's import table, is checked by
# tests/test_import_rules.py (each import, and what a pure package pulls in at run time).


@pytest.mark.ros
@pytest.mark.parametrize(('package', 'executable'), EXECUTABLES)
def test_executable_starts_and_stops_on_sigint(package: str, executable: str) -> None:
    path = install_prefix(package) / 'lib' / package / executable
    assert os.access(path, os.X_OK), f'{path} is not an executable file'
    argv = [str(path)]
    if executable == 'driver_node':
        argv += ['--ros-args', '-p', 'emulate:=true']
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = until_up(proc)
        assert proc.poll() is None, f'{executable} died at start:\n{"".join(lines)}'
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0, ''.join(lines) + proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _communicate_or_dump(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """Return the rest of a stopping node's output; if it hangs, its thread stacks, then kill.

    SIGUSR1 makes every node print all its threads' stacks (faulthandler, sbj_ros.node_main).
    """
    try:
        return proc.communicate(timeout=timeout_s)[0]
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGUSR1)
        try:
            rest = proc.communicate(timeout=5.0)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            rest = proc.communicate()[0]
        else:
            return f'{rest}\n(exited {timeout_s:g} s after SIGINT, after the stack dump)'
        return f'{rest}\n(hung {timeout_s:g} s after SIGINT: the stacks above, then killed)'


@pytest.mark.ros
@pytest.mark.parametrize(('package', 'executable', 'param', 'message'), [
    ('sbj_sim', 'sim_node', 'start_amplitude_deg:=40.0',
     'parameter start_amplitude_deg: the value given is outside its range [0, 35]'),
    ('sbj_sim', 'sim_node', 'physics_rate_hz:=abc',
     'parameter physics_rate_hz: the value given is not an integer'),
    ('sbj_planner', 'table_server', 'build_jobs:=0',
     'parameter build_jobs: the value given is outside its range [1, 16]'),
    ('sbj_planner', 'table_server', 'amplitudes_deg:=[]',
     'parameter amplitudes_deg was given no value (an empty list?)'),
    ('sbj_planner', 'commander_node', 'amplitudes_deg:=[]',
     'parameter amplitudes_deg was given no value (an empty list?)'),
    ('sbj_planner', 'commander_node', 'amplitude_deg:=20',
     'parameter amplitude_deg: the value given is not a float (write 20.0, not 20)'),
])
def test_a_bad_start_parameter_is_refused_with_a_sentence(package: str, executable: str,
                                                          param: str, message: str) -> None:
    proc = start_executable(package, executable, param)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 1, output
    assert f'[ERROR] cannot start: {message}' in output
    assert 'Traceback' not in output


GRAPH = [
    ('sbj_sim', 'sim_node', ()),
    # Beside the simulator, in a namespace of its own: two plants on one graph refuse to run
    # together (sbj_ros.claims), as two rigs on one graph would be namespaced.
    ('sbj_driver', 'driver_node', ('emulate:=true', '__ns:=/second_rig')),
    ('sbj_planner', 'deviation_node', ()),
    ('sbj_planner', 'table_server', ('amplitudes_deg:=[20.0]', 'build_missing:=false')),
    ('sbj_planner', 'commander_node', ('amplitudes_deg:=[20.0]',)),
]


@pytest.mark.ros
@pytest.mark.slow
def test_every_node_stops_cleanly_on_sigint_20_times() -> None:
    """Start every executable, SIGINT each once it is up; 20 rounds: exit 0, no ERROR/FATAL."""
    failures = []
    for round_ in range(20):
        procs = {name: start_executable(package, name, *params) for package, name, params in GRAPH}
        outputs = {name: until_up(proc) for name, proc in procs.items()}
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for name, proc in procs.items():
            rest = _communicate_or_dump(proc, 30.0)
            text = ''.join(outputs[name]) + rest
            bad = [line for line in text.splitlines() if '[ERROR]' in line or '[FATAL]' in line
                   or 'Traceback' in line]
            if proc.returncode != 0 or bad:
                failures.append(f'round {round_}, {name}: exit {proc.returncode}\n{text}')
    assert not failures, '\n'.join(failures)
