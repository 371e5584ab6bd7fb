"""A small process supervisor: start child processes, forward signals, stop them in order."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import IO


@dataclass
class Child:
    """One supervised process and where its output goes."""

    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen[bytes] | None = None
    log_file: IO[bytes] | None = field(default=None, repr=False)

    @property
    def alive(self) -> bool:
        """Say whether the process is running."""
        return self.process is not None and self.process.poll() is None

    @property
    def returncode(self) -> int | None:
        """Return the exit code once the process has ended."""
        return None if self.process is None else self.process.poll()

    def log_tail(self, lines: int = 20) -> str:
        """Return the last lines of the child's log."""
        try:
            text = self.log_path.read_text(errors='replace')
        except OSError:
            return ''
        return '\n'.join(text.splitlines()[-lines:])


class Supervisor:
    """Start children in order and stop them in reverse order, SIGINT first."""

    def __init__(self, log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.log_dir = log_dir
        self.env = dict(os.environ if env is None else env)
        self.children: list[Child] = []

    def start(self, name: str, argv: Sequence[str]) -> Child:
        """Start one child with its output in log_dir/<name>.log."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        child = Child(name=name, argv=list(argv), log_path=self.log_dir / f'{name}.log')
        child.log_file = child.log_path.open('wb')
        # Own process group: a terminal's Ctrl-C reaches the supervisor only, which then stops
        # the children in order instead of all at once.
        child.process = subprocess.Popen(
            child.argv, stdout=child.log_file, stderr=subprocess.STDOUT, env=self.env,
            start_new_session=True)
        self.children.append(child)
        return child

    def dead(self) -> list[Child]:
        """Return the children that ended on their own."""
        return [c for c in self.children if c.process is not None and not c.alive]

    def stop(self, child: Child, timeout_s: float = 10.0) -> int:
        """Stop one child: SIGINT, then SIGTERM, then SIGKILL; return its exit code."""
        proc = child.process
        if proc is None:
            return 0
        for sig, wait_s in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0),
                            (signal.SIGKILL, 3.0)):
            if proc.poll() is not None:
                break
            try:
                proc.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                continue
        code = proc.wait()
        if child.log_file is not None:
            child.log_file.close()
            child.log_file = None
        return code

    def stop_all(self, timeout_s: float = 10.0) -> dict[str, int]:
        """Stop every child in reverse start order; return the exit codes by name."""
        codes: dict[str, int] = {}
        for child in reversed(self.children):
            codes[child.name] = self.stop(child, timeout_s)
        return codes

    def wait_until(self, timeout_s: float, predicate: Callable[[], bool]) -> bool:
        """Poll predicate() until true or the time is up, failing early if a child died."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            if self.dead():
                return False
            time.sleep(0.05)
        return bool(predicate())
