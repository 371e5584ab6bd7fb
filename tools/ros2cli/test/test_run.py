"""ros2 run: ament lookup, argument passing, exit codes, signals (no ROS graph needed)."""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap

import pytest
from sbj_ros2cli import ament
from sbj_ros2cli.errors import MultipleExecutablesError, PackageNotFoundError
from sbj_ros2cli.run import command_line

SCRIPT = textwrap.dedent(f"""\
    #!{sys.executable}
    import json, os, signal, sys, time
    args = sys.argv[1:]
    print(json.dumps({{'argv': args, 'foo': os.environ.get('FOO')}}), flush=True)
    if args[:1] == ['exit']:
        sys.exit(int(args[1]))
    if args[:1] == ['wait']:
        if args[1:] == ['term']:
            signal.signal(signal.SIGTERM, lambda s, f: (print('got', s, flush=True), sys.exit(0)))
        print('ready', flush=True)
        while True:
            time.sleep(0.05)
    """)


@pytest.fixture
def prefix(tmp_path: Path) -> Path:
    """Make an install prefix with package 'fakepkg' and executables 'echo_args' and 'twice'."""
    index = tmp_path / 'share/ament_index/resource_index/packages'
    index.mkdir(parents=True)
    (index / 'fakepkg').touch()
    lib = tmp_path / 'lib/fakepkg'
    (lib / 'sub').mkdir(parents=True)
    (lib / '.hidden').mkdir()
    for path in (lib / 'echo_args', lib / 'twice', lib / 'sub/twice', lib / '.hidden/echo_args'):
        path.write_text(SCRIPT)
        path.chmod(0o755)
    (lib / 'not_executable').write_text(SCRIPT)
    return tmp_path


def run_ros2(prefix: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, 'AMENT_PREFIX_PATH': str(prefix)}
    return subprocess.run(['ros2', *args], capture_output=True, text=True, env=env, timeout=30,
                          check=False)


def test_lookup_without_graph(prefix: Path) -> None:
    search = [prefix]
    assert ament.package_prefix('fakepkg', search) == prefix
    assert [p.name for p in ament.executables('fakepkg', search)] == ['echo_args', 'twice',
                                                                      'twice']
    assert ament.executable('fakepkg', 'echo_args', search) == prefix / 'lib/fakepkg/echo_args'
    assert ament.executable('fakepkg', 'not_executable', search) is None
    with pytest.raises(MultipleExecutablesError) as err:
        ament.executable('fakepkg', 'twice', search)
    assert str(err.value) == (f'Multiple executables found:\n- {prefix}/lib/fakepkg/twice\n'
                              f'- {prefix}/lib/fakepkg/sub/twice')
    with pytest.raises(PackageNotFoundError, match="Package 'nope' not found"):
        ament.package_prefix('nope', search)


def test_prefixes_follow_ament_prefix_path(tmp_path: Path) -> None:
    found = ament.prefixes({'AMENT_PREFIX_PATH': f'{tmp_path}/a:{tmp_path}/b'})
    assert found[:2] == [tmp_path / 'a', tmp_path / 'b']


def test_command_line_puts_split_prefix_first() -> None:
    assert command_line(Path('/x/exe'), ['--ros-args', '-p', 'a:=1'], "gdb -ex run --args") == [
        'gdb', '-ex', 'run', '--args', '/x/exe', '--ros-args', '-p', 'a:=1']
    assert command_line(Path('/x/exe'), [], None) == ['/x/exe']


def test_arguments_pass_through_untouched(prefix: Path, ros2_command: str) -> None:
    result = run_ros2(prefix, 'run', 'fakepkg', 'echo_args', '--ros-args', '-p', 'x:=1.5', '-r',
                  '__node:=other')
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)['argv'] == ['--ros-args', '-p', 'x:=1.5', '-r',
                                                 '__node:=other']


def test_prefix_command_goes_in_front(prefix: Path, ros2_command: str) -> None:
    result = run_ros2(prefix, 'run', '--prefix', 'env FOO=bar', 'fakepkg', 'echo_args', 'a b')
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == {'argv': ['a b'], 'foo': 'bar'}


def test_exit_code_of_the_child(prefix: Path, ros2_command: str) -> None:
    result = run_ros2(prefix, 'run', 'fakepkg', 'echo_args', 'exit', '3')
    assert result.returncode == 3
    assert result.stdout.splitlines()[-1] == '[ros2run]: Process exited with failure 3'


@pytest.mark.parametrize(('args', 'message'), [
    (['nope', 'echo_args'], "Package 'nope' not found"),
    (['fakepkg', 'missing'], 'No executable found'),
    (['fakepkg', 'twice'], 'Multiple executables found:'),
])
def test_lookup_errors(prefix: Path, args: list[str], message: str, ros2_command: str) -> None:
    result = run_ros2(prefix, 'run', *args)
    assert result.returncode == 1
    assert result.stderr.splitlines()[0] == message


def _start_waiting(prefix: Path, *mode: str) -> subprocess.Popen[str]:
    env = {**os.environ, 'AMENT_PREFIX_PATH': str(prefix)}
    process = subprocess.Popen(['ros2', 'run', 'fakepkg', 'echo_args', 'wait', *mode],
                               stdout=subprocess.PIPE, text=True, env=env)
    assert process.stdout is not None
    for line in process.stdout:
        if line.strip() == 'ready':
            break
    return process


def test_sigterm_is_forwarded_and_the_exit_code_returned(prefix: Path,
                                                          ros2_command: str) -> None:
    process = _start_waiting(prefix, 'term')
    process.send_signal(signal.SIGTERM)
    out, _ = process.communicate(timeout=10)
    assert 'got 15' in out
    assert process.returncode == 0


def test_sigint_is_forwarded_and_reported(prefix: Path, ros2_command: str) -> None:
    process = _start_waiting(prefix)
    process.send_signal(signal.SIGINT)
    out, _ = process.communicate(timeout=10)
    assert out.splitlines()[-1] == '[ros2run]: Interrupt'
    # The child died of SIGINT (-2); like ros2cli the command returns that code: 256 - 2.
    assert process.returncode == 254
