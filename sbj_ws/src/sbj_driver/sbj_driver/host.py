"""Where the CAN cycle runs: a process of its own (default) or a thread of the ROS process.

`ProcessHost` starts a child process (multiprocessing 'spawn': a fresh interpreter, no DDS
threads inherited) that runs the `DriverRuntime` (bus, cycle, controller and, emulating, the
emulator and its plant). The ROS process and the child talk through two pipes: commands go
down (trajectories, reset, stop), samples, events, status and replies come up, batched by a
sender thread so that a slow reader never blocks the cycle (a full queue drops samples and
counts them). Why a process: the cycle needs the GIL within about a tenth of its period, and
the ROS process has an executor, message (de)serialisation and, emulating, nothing else; the
child has only the cycle, the notifier threads and the emulator. docs/driver.md has the
measurements behind the choice.

`ThreadHost` runs the same `DriverRuntime` in the calling process (the cycle in a thread of
its own): the choice for in-process tests and for a quiet process.

Both give the node the same interface (`DriverHost`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import itertools
import logging
import math
import multiprocessing
from multiprocessing.connection import Connection
import queue
import signal
import threading
import time
from typing import Any, Protocol

from sbj_driver.config import DriverConfig
from sbj_driver.controller import EventSink, FinalReport, JointSample, SampleSink
from sbj_driver.cycle import TimingSummary, set_realtime
from sbj_driver.errors import BringUpError, DriverError, HostError
from sbj_driver.runtime import BallSink, DriverRuntime, DriverStatus, EmulationSettings

__all__ = ['DriverHost', 'ProcessHost', 'ThreadHost', 'make_host']

logger = logging.getLogger(__name__)

_OUTBOX_DEPTH = 2000
_STATUS_PERIOD_S = 1.0


class DriverHost(Protocol):
    """What the ROS node uses, wherever the cycle runs."""

    name: str

    @property
    def alive(self) -> bool:
        """Return whether the CAN side is running."""

    def start(self) -> None:
        """Start the CAN side and bring the drive up (raises BringUpError)."""

    def submit_trajectory(self, start_s: float, t: list[float], z: list[float],
                          v: list[float]) -> str | None:
        """Queue a trajectory; return why it was refused, or None (a later refusal is an event).

        The CAN side counts every refusal it makes in the status's counters, once.
        """

    def reset_fault(self, timeout_s: float = 5.0) -> tuple[bool, str]:
        """Leave FAULT; return (success, message)."""

    def inject_fault(self, kind: str, clear: bool = False) -> tuple[bool, str]:
        """Inject or clear an emulator fault."""

    def set_publish_rate(self, rate_hz: float) -> None:
        """Set the rate of the samples [Hz]."""

    def sample_after(self, time_s: float) -> None:
        """Publish the first sample at or after time_s (a nominal impact) as well."""

    def launch_ball(self, impact_time_s: float, side: int, amplitude_rad: float,
                    flight_time_s: float) -> None:
        """Drop an emulated ball in for a nominal impact (a refusal comes as an event)."""

    def status(self) -> DriverStatus | None:
        """Return the latest diagnostics snapshot (None before the first)."""

    def timing_summary(self) -> TimingSummary | None:
        """Return the timing of every cycle so far (needs keep_all), else None."""

    def stop(self, timeout_s: float | None = None) -> FinalReport:
        """Bring the axis to rest, disable the drive, end the CAN side; return how it ended."""


def make_host(kind: str, config: DriverConfig, emulation: EmulationSettings | None, *,
              on_sample: SampleSink | None = None, on_event: EventSink | None = None,
              on_ball: BallSink | None = None, cycle_priority: int = 0,
              keep_all: bool = False) -> DriverHost:
    """Return the host named 'process' or 'thread'."""
    if kind == 'process':
        return ProcessHost(config, emulation, on_sample=on_sample, on_event=on_event,
                           on_ball=on_ball, cycle_priority=cycle_priority, keep_all=keep_all)
    if kind == 'thread':
        return ThreadHost(config, emulation, on_sample=on_sample, on_event=on_event,
                          on_ball=on_ball, cycle_priority=cycle_priority, keep_all=keep_all)
    raise HostError(f"cycle_host={kind!r} is unknown; choose 'process' or 'thread'")


class ThreadHost:
    """The CAN side in this process; the cycle in a thread of its own."""

    name = 'thread'

    def __init__(self, config: DriverConfig, emulation: EmulationSettings | None = None, *,
                 on_sample: SampleSink | None = None, on_event: EventSink | None = None,
                 on_ball: BallSink | None = None, cycle_priority: int = 0,
                 keep_all: bool = False) -> None:
        self.runtime = DriverRuntime(config, emulation, on_sample=on_sample,
                                     on_event=on_event, on_ball=on_ball, keep_all=keep_all,
                                     cycle_priority=cycle_priority)
        self._started = False
        self._final: FinalReport | None = None
        self._on_event = on_event

    @property
    def alive(self) -> bool:
        """Return whether the cycle runs."""
        cycle = self.runtime.cycle
        return self._started and self._final is None and cycle is not None and cycle.running

    def start(self) -> None:
        """Start the CAN side and bring the drive up."""
        self.runtime.start()
        self._started = True

    def submit_trajectory(self, start_s: float, t: list[float], z: list[float],
                          v: list[float]) -> str | None:
        """Queue a trajectory; return why it was refused, or None."""
        return self.runtime.submit_trajectory(start_s, t, z, v)

    def reset_fault(self, timeout_s: float = 5.0) -> tuple[bool, str]:
        """Leave FAULT; return (success, message)."""
        return self.runtime.reset_fault()

    def inject_fault(self, kind: str, clear: bool = False) -> tuple[bool, str]:
        """Inject or clear an emulator fault."""
        return self.runtime.inject_fault(kind, clear)

    def set_publish_rate(self, rate_hz: float) -> None:
        """Set the rate of the samples [Hz]."""
        self.runtime.set_publish_rate(rate_hz)

    def sample_after(self, time_s: float) -> None:
        """Publish the first sample at or after time_s (a nominal impact) as well."""
        self.runtime.sample_after(time_s)

    def launch_ball(self, impact_time_s: float, side: int, amplitude_rad: float,
                    flight_time_s: float) -> None:
        """Drop an emulated ball in for a nominal impact."""
        ok, message = self.runtime.launch_ball(impact_time_s, side, amplitude_rad,
                                               flight_time_s)
        if not ok and self._on_event is not None:
            self._on_event('warn', message)

    def status(self) -> DriverStatus | None:
        """Return the diagnostics snapshot of the last window."""
        if not self._started or self._final is not None:
            return None
        return self.runtime.status('thread')

    def timing_summary(self) -> TimingSummary | None:
        """Return the timing of every cycle so far (keep_all), else None."""
        cycle = self.runtime.cycle
        if cycle is None or not cycle.stats.keep_all:
            return None
        return cycle.stats.summary_all()

    def stop(self, timeout_s: float | None = None) -> FinalReport:
        """Bring the axis to rest, disable the drive, close the bus."""
        if self._final is None:
            self._final = self.runtime.stop(timeout_s)
        return self._final


class _Outbox:
    """The child's sender: a bounded queue drained by a thread that sends batches up the pipe."""

    def __init__(self, connection: Connection) -> None:
        self._connection = connection
        self._queue: queue.Queue[tuple[Any, ...] | None] = queue.Queue(_OUTBOX_DEPTH)
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, name='sbj-outbox', daemon=True)
        self._thread.start()

    def put(self, message: tuple[Any, ...]) -> None:
        """Queue a message; drop it if the queue is full (the reader is stalled)."""
        try:
            self._queue.put_nowait(message)
        except queue.Full:
            self.dropped += 1

    def close(self, timeout_s: float = 2.0) -> None:
        """Send what is queued, then stop."""
        with contextlib.suppress(queue.Full):
            self._queue.put(None, timeout=timeout_s)
        self._thread.join(timeout_s)

    def _run(self) -> None:
        get = self._queue.get
        while True:
            item = get()
            batch = [item]
            while True:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            done = None in batch
            messages = [m for m in batch if m is not None]
            try:
                if messages:
                    self._connection.send(messages)
            except (OSError, ValueError):
                return  # the parent is gone
            if done:
                return


def _child_main(config: DriverConfig, emulation: EmulationSettings | None,
                commands: Connection, data: Connection, priority: int, ball: bool,
                keep_all: bool) -> None:
    """Run the CAN side in the child process until told to stop or the parent is gone."""
    # Ctrl-C in a terminal reaches the whole process group: the parent decides when to stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    terminate = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: terminate.set())
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked by the parent
    logging.basicConfig(level=logging.WARNING,
                        format='[sbj-can-cycle] %(levelname)s %(name)s: %(message)s')
    outbox = _Outbox(data)
    # Set before any thread starts: the notifier threads, the cycle and the outbox inherit it.
    scheduling = set_realtime(priority)

    def on_sample(s: JointSample) -> None:
        outbox.put(('s', s.stamp_s, s.phi, s.phi_dot, s.z_p, s.z_p_dot))

    runtime = DriverRuntime(config, emulation, on_sample=on_sample,
                            on_event=lambda level, text: outbox.put(('e', level, text)),
                            on_ball=(lambda b: outbox.put(('b', b))) if ball else None,
                            keep_all=keep_all)
    try:
        runtime.start()
    except (DriverError, ValueError, OSError) as err:
        outbox.put(('fatal', str(err)))
        outbox.close()
        return
    # What start-up built (CasADi functions, the plant, the object dictionaries) lives as long
    # as the process: frozen out of the collector's sight, a full collection no longer stops
    # every thread of the cycle for 20 to 35 ms (measured on the emulated run).
    gc.freeze()
    outbox.put(('ready', {'scheduling': scheduling, 'channel': runtime.config.can.channel}))
    next_status = time.monotonic() + _STATUS_PERIOD_S
    final: FinalReport | None = None
    try:
        while final is None:
            if terminate.is_set():
                final = runtime.stop()
                outbox.put(('final', final))
                break
            try:
                message = commands.recv() if commands.poll(0.05) else None
            except (EOFError, OSError):
                final = runtime.stop()  # the ROS process is gone: stop the axis
                break
            if message is not None:
                final = _handle(runtime, message, outbox)
            if time.monotonic() >= next_status:
                next_status += _STATUS_PERIOD_S
                status = runtime.status('process')
                outbox.put(('status', dataclasses.replace(
                    status, totals={**status.totals, 'samples_dropped': outbox.dropped})))
    except BaseException:
        logger.exception('the CAN cycle process failed; stopping the axis')
        if final is None:
            final = runtime.stop()
            outbox.put(('final', final))
    finally:
        outbox.close()


def _handle(runtime: DriverRuntime, message: tuple[Any, ...],
            outbox: _Outbox) -> FinalReport | None:
    """Carry out one command; return the final report if it was 'stop'."""
    kind = message[0]
    if kind == 'trajectory':
        _, start_s, t, z, v = message
        refusal = runtime.submit_trajectory(start_s, t, z, v)
        if refusal is not None:
            outbox.put(('e', 'warn', refusal))
        return None
    if kind == 'publish_rate':
        runtime.set_publish_rate(message[1])
        return None
    if kind == 'sample_after':
        runtime.sample_after(message[1])
        return None
    if kind == 'ball':
        ok, text = runtime.launch_ball(*message[1:])
        if not ok:
            outbox.put(('e', 'warn', text))
        return None
    request = message[1]
    if kind == 'reset_fault':
        outbox.put(('r', request, runtime.reset_fault()))
    elif kind == 'inject':
        outbox.put(('r', request, runtime.inject_fault(message[2], message[3])))
    elif kind == 'timing':
        cycle = runtime.cycle
        keep = cycle is not None and cycle.stats.keep_all
        outbox.put(('r', request, cycle.stats.summary_all() if keep and cycle else None))
    elif kind == 'stop':
        final = runtime.stop(message[2])
        outbox.put(('r', request, final))
        return final
    else:
        outbox.put(('r', request, (False, f'unknown command {kind!r}')))
    return None


class ProcessHost:
    """The CAN side in a child process; this side only forwards commands and results."""

    name = 'process'

    def __init__(self, config: DriverConfig, emulation: EmulationSettings | None = None, *,
                 on_sample: SampleSink | None = None, on_event: EventSink | None = None,
                 on_ball: BallSink | None = None, cycle_priority: int = 0,
                 keep_all: bool = False, start_timeout_s: float = 30.0) -> None:
        self.config = config
        self._keep_all = keep_all
        self.emulation = emulation
        self._on_sample = on_sample
        self._on_event = on_event
        self._on_ball = on_ball
        self._priority = cycle_priority
        self._start_timeout = start_timeout_s
        self._process: Any = None
        self._commands: Connection | None = None
        self._data: Connection | None = None
        self._reader: threading.Thread | None = None
        self._send_lock = threading.Lock()
        self._ids = itertools.count(1)
        self._pending: dict[int, tuple[threading.Event, list[Any]]] = {}
        self._ready = threading.Event()
        self._fatal = ''
        self.info: dict[str, Any] = {}
        self._status: DriverStatus | None = None
        self._final: FinalReport | None = None
        self._stopping = False
        self._gone = threading.Event()

    @property
    def pid(self) -> int | None:
        """Return the process id of the CAN cycle process."""
        return None if self._process is None else int(self._process.pid)

    @property
    def alive(self) -> bool:
        """Return whether the child runs and answers."""
        return self._process is not None and self._ready.is_set() and not self._gone.is_set()

    def start(self) -> None:
        """Start the child, wait until the drive is up (or the child says why not)."""
        context = multiprocessing.get_context('spawn')
        commands_child, commands = context.Pipe(duplex=False)
        data, data_child = context.Pipe(duplex=False)
        # Daemonic: should this process end without stop(), multiprocessing's exit handler
        # sends the child SIGTERM, on which it stops the axis itself (instead of both waiting).
        self._process = context.Process(
            target=_child_main, name='sbj-can-cycle', daemon=True,
            args=(self.config, self.emulation, commands_child, data_child, self._priority,
                  self._on_ball is not None, self._keep_all))
        # Ctrl-C reaches the whole process group; the child ignores SIGINT once it runs, but
        # one arriving while it still starts up would kill it. Blocked here, the signal stays
        # blocked across the spawn until the child has set its own handlers.
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            self._process.start()
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        commands_child.close()
        data_child.close()
        self._commands, self._data = commands, data
        self._reader = threading.Thread(target=self._read, name='sbj-host-reader', daemon=True)
        self._reader.start()
        deadline = time.monotonic() + self._start_timeout
        while not self._ready.wait(0.1):
            if self._gone.is_set() or time.monotonic() > deadline:
                break
        if not self._ready.is_set():
            self._join(2.0)
            if self._fatal:
                raise BringUpError(self._fatal)
            raise HostError(f'the CAN cycle process did not start within {self._start_timeout} '
                            f's (exit code {self._process.exitcode}); run with cycle_host:=thread '
                            'to see the error in this process')

    def _read(self) -> None:
        data = self._data
        assert data is not None
        try:
            while True:
                for message in data.recv():
                    try:
                        self._dispatch(message)
                    except Exception:  # a failing sink must not end the reader
                        logger.exception('sbj_driver: handling %r from the CAN cycle process '
                                         'failed', message[0])
        except (EOFError, OSError):
            pass
        finally:
            self._gone.set()
            for event, _ in list(self._pending.values()):
                event.set()
            # After a stop request the child ends by design: the reply (read above) may reach
            # stop() only after this thread has seen the pipe close.
            if (self._ready.is_set() and self._final is None and not self._stopping
                    and self._on_event is not None):
                self._on_event('error', 'the CAN cycle process ended unexpectedly')

    def _dispatch(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == 's':
            if self._on_sample is not None:
                self._on_sample(JointSample(*message[1:]))
        elif kind == 'b':
            if self._on_ball is not None:
                self._on_ball(message[1])
        elif kind == 'e':
            if self._on_event is not None:
                self._on_event(message[1], message[2])
        elif kind == 'status':
            self._status = message[1]
        elif kind == 'r':
            slot = self._pending.get(message[1])
            if slot is not None:
                slot[1].append(message[2])
                slot[0].set()
        elif kind == 'ready':
            self.info = message[1]
            self._ready.set()
        elif kind == 'fatal':
            self._fatal = message[1]
        elif kind == 'final':
            self._final = message[1]

    def _send(self, message: tuple[Any, ...]) -> bool:
        commands = self._commands
        if commands is None or self._gone.is_set():
            return False
        try:
            with self._send_lock:
                commands.send(message)
        except (OSError, ValueError):
            return False
        return True

    def _request(self, kind: str, *args: Any, timeout_s: float) -> Any:
        request = next(self._ids)
        event = threading.Event()
        slot: list[Any] = []
        self._pending[request] = (event, slot)
        try:
            if not self._send((kind, request, *args)):
                raise HostError('the CAN cycle process is not running')
            if not event.wait(timeout_s) or not slot:
                raise HostError(f'the CAN cycle process did not answer {kind!r} within '
                                f'{timeout_s} s')
            return slot[0]
        finally:
            self._pending.pop(request, None)

    def submit_trajectory(self, start_s: float, t: list[float], z: list[float],
                          v: list[float]) -> str | None:
        """Send a trajectory down; a refusal by the controller comes back as an event."""
        if not self._send(('trajectory', start_s, t, z, v)):
            return 'trajectory refused: the CAN cycle process is not running'
        return None

    def reset_fault(self, timeout_s: float = 5.0) -> tuple[bool, str]:
        """Leave FAULT; return (success, message)."""
        try:
            result: tuple[bool, str] = self._request('reset_fault', timeout_s=timeout_s)
        except HostError as err:
            return False, str(err)
        return result

    def inject_fault(self, kind: str, clear: bool = False) -> tuple[bool, str]:
        """Inject or clear an emulator fault."""
        try:
            result: tuple[bool, str] = self._request('inject', kind, clear, timeout_s=2.0)
        except HostError as err:
            return False, str(err)
        return result

    def set_publish_rate(self, rate_hz: float) -> None:
        """Set the rate of the samples [Hz]."""
        self._send(('publish_rate', rate_hz))

    def sample_after(self, time_s: float) -> None:
        """Publish the first sample at or after time_s (a nominal impact) as well."""
        self._send(('sample_after', time_s))

    def launch_ball(self, impact_time_s: float, side: int, amplitude_rad: float,
                    flight_time_s: float) -> None:
        """Drop an emulated ball in for a nominal impact (a refusal comes as an event)."""
        self._send(('ball', impact_time_s, side, amplitude_rad, flight_time_s))

    def status(self) -> DriverStatus | None:
        """Return the latest snapshot the child sent (once a second)."""
        return self._status

    def timing_summary(self) -> TimingSummary | None:
        """Return the timing of every cycle so far (keep_all), else None."""
        try:
            summary: TimingSummary | None = self._request('timing', timeout_s=5.0)
        except HostError:
            return None
        return summary

    def stop(self, timeout_s: float | None = None) -> FinalReport:
        """Stop the axis and the child; return the child's final report."""
        if self._final is None and not self._gone.is_set():
            self._stopping = True
            timeout = self.config.stop_timeout_s if timeout_s is None else timeout_s
            try:
                self._final = self._request('stop', timeout, timeout_s=timeout + 5.0)
            except HostError as err:
                if self._final is None:  # else the child stopped on its own (SIGTERM)
                    logger.error('sbj_driver: %s', err)
        self._join(5.0)
        if self._final is None:
            code = None if self._process is None else self._process.exitcode
            self._final = FinalReport(False, math.nan, math.nan, math.nan, math.nan, 'UNKNOWN',
                                      'unknown', f'the CAN cycle process ended without a report '
                                      f'(exit code {code})')
        return self._final

    def _join(self, timeout_s: float) -> None:
        process = self._process
        if process is None:
            return
        process.join(timeout_s)
        if process.is_alive():
            logger.error('sbj_driver: the CAN cycle process did not exit; terminating it')
            process.terminate()
            process.join(2.0)
        if self._commands is not None:
            self._commands.close()
        if self._reader is not None:
            self._reader.join(2.0)
