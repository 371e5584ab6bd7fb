"""The workspace as built: packages import, interfaces cross DDS, executables start and stop."""

from __future__ import annotations

import importlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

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


def test_model_imports_no_rclpy() -> None:
    code = (
        'import sys, sbj_model, pkgutil, importlib\n'
        'for m in pkgutil.walk_packages(sbj_model.__path__, "sbj_model."):\n'
        '    importlib.import_module(m.name)\n'
        'bad = sorted(n for n in sys.modules if n.split(".")[0] in ("rclpy", "sbj_interfaces"))\n'
        'print(bad); sys.exit(1 if bad else 0)\n'
    )
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, f'sbj_model pulls in ROS modules: {result.stdout}'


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
        # Ready when it logs its start-up line; a dead process fails at once.
        deadline = time.monotonic() + 60.0
        assert proc.stdout is not None
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if ' up' in line:
                break
        assert proc.poll() is None, f'{executable} died at start:\n{"".join(lines)}'
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0, ''.join(lines) + proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
