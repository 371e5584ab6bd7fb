"""The CAN cycle: SYNC at absolute deadlines in a thread of its own, and its timing statistics.

Each period k the thread sleeps until the deadline t0 + k T (perf_counter), lets the client send
its RPDO, sends the SYNC, waits up to `answer_fraction` T for the TPDOs of that SYNC and hands
them to the client, which prepares the next RPDO. Deadlines are absolute, so a late wake-up
does not shift later cycles; a wake-up more than a whole period late skips the periods it
missed (counted as missed SYNCs) instead of sending a burst, and has the client prepare its
target anew for the SYNC it does send (the one prepared before the stall is stale).

The thread must not share its process with busy Python threads: the GIL hands over only every
`sys.getswitchinterval()` (5 ms) to a thread that wants it while another computes, which
stretches a 1 ms cycle to several. See docs/driver.md for where the cycle runs and why.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import logging
import math
import os
import threading
import time
from typing import Protocol, TypeVar

import numpy as np

from sbj_driver.errors import CycleError

__all__ = [
    'CanCycle',
    'CycleClient',
    'CycleStats',
    'SyncSender',
    'TimingSummary',
    'run_with_priority',
    'set_realtime',
]

logger = logging.getLogger(__name__)
T = TypeVar('T')

_RESENDS = 2
"""Times a target is prepared and sent anew when sending its RPDO stalled past the period; a
machine that stalls every time gets its SYNC sent late rather than not at all."""


def set_realtime(priority: int) -> str:
    """Give the calling thread (and threads it starts) SCHED_FIFO priority; return what happened.

    0 leaves the normal scheduler. Needs CAP_SYS_NICE or an rtprio limit (limits.conf);
    without, the thread keeps the normal scheduler and the message says so.
    """
    if priority <= 0:
        return 'normal scheduling'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as err:
        return (f'SCHED_FIFO priority {priority} refused ({err}); running with normal '
                'scheduling: allow it with an rtprio limit or CAP_SYS_NICE')
    return f'SCHED_FIFO priority {priority}'


def run_with_priority(priority: int, start: Callable[[], T]) -> T:
    """Run start() in a helper thread with SCHED_FIFO `priority` where allowed; return its result.

    The threads start() creates (canopen's notifier, the cycle) inherit the priority, while the
    calling thread keeps its own scheduling; priority 0 calls start() directly.
    """
    if priority <= 0:
        return start()
    result: list[T] = []
    failure: list[BaseException] = []

    def run() -> None:
        message = set_realtime(priority)
        if not message.startswith('SCHED_FIFO'):
            logger.warning('sbj_driver: %s', message)
        try:
            result.append(start())
        except BaseException as err:  # handed to the caller below
            failure.append(err)

    thread = threading.Thread(target=run, name='sbj-start-realtime')
    thread.start()
    thread.join()
    if failure:
        raise failure[0]
    return result[0]


class CycleClient(Protocol):
    """What the cycle drives: a `DriveController`, or anything with the same three hooks."""

    answered: threading.Event

    @property
    def answer_time(self) -> float:
        """Return when the last complete answer came in [s, perf_counter]."""

    def before_sync(self) -> None:
        """Send the RPDO prepared for this SYNC."""

    def after_sync(self, stamp_s: float, reference_s: float, dt_s: float) -> None:
        """Process the answers to the SYNC sent at stamp_s; prepare the next target."""

    def prepare(self, reference_s: float, dt_s: float) -> None:
        """Prepare the target anew for reference_s (after skipped periods)."""


class SyncSender(Protocol):
    """Sends one SYNC (canopen's `network.sync`)."""

    def transmit(self, count: int | None = None) -> None:
        """Send a SYNC message."""


@dataclasses.dataclass(frozen=True)
class TimingSummary:
    """Timing of the cycles of a window, in microseconds where the name says `_us`.

    Attributes:
        cycles: cycles in the window.
        period_p50_us, period_p99_us, period_max_us: time between consecutive SYNCs.
        period_min_us: the shortest SYNC period.
        rtt_p50_us, rtt_p99_us, rtt_max_us: SYNC sent to the last expected TPDO received.
        lateness_p99_us, lateness_max_us: SYNC sent after its deadline.
        late_cycles: SYNC later than late_fraction T, or no complete answer within
            answer_fraction T.
        late_per_10k: late_cycles per 10^4 cycles.
        missed_syncs: periods skipped after a wake-up more than a period late.
        unanswered: cycles without a complete answer.

    """

    cycles: int
    period_p50_us: float
    period_p99_us: float
    period_max_us: float
    period_min_us: float
    rtt_p50_us: float
    rtt_p99_us: float
    rtt_max_us: float
    lateness_p99_us: float
    lateness_max_us: float
    late_cycles: int
    late_per_10k: float
    missed_syncs: int
    unanswered: int

    def as_dict(self) -> dict[str, float]:
        """Return the summary as a flat mapping."""
        return dataclasses.asdict(self)


class CycleStats:
    """Per-cycle timing records of the current window (and optionally of the whole run)."""

    def __init__(self, period_s: float, late_fraction: float, *, keep_all: bool = False) -> None:
        self.period_s = period_s
        self.late_s = late_fraction * period_s
        self.keep_all = keep_all
        self._lock = threading.Lock()
        self._window: tuple[list[float], list[float], list[float]] = ([], [], [])
        self._all: tuple[list[float], list[float], list[float]] = ([], [], [])
        self._missed = 0
        self._missed_total = 0
        self.total_cycles = 0
        self.total_late = 0
        self.total_unanswered = 0

    def add(self, period: float, rtt: float, lateness: float) -> None:
        """Record one cycle [s]; rtt is nan without a complete answer."""
        late = lateness > self.late_s or rtt != rtt
        with self._lock:
            periods, rtts, latenesses = self._window
            periods.append(period)
            rtts.append(rtt)
            latenesses.append(lateness)
            if self.keep_all:
                self._all[0].append(period)
                self._all[1].append(rtt)
                self._all[2].append(lateness)
            self.total_cycles += 1
            self.total_late += late
            self.total_unanswered += rtt != rtt

    def add_missed(self, count: int) -> None:
        """Record periods skipped by a late wake-up."""
        with self._lock:
            self._missed += count
            self._missed_total += count

    @property
    def missed_total(self) -> int:
        """Return the SYNCs missed since the start."""
        return self._missed_total

    def take_window(self) -> TimingSummary:
        """Return the summary of the cycles since the last call and start a new window."""
        with self._lock:
            window = self._window
            missed = self._missed
            self._window = ([], [], [])
            self._missed = 0
        return self._summarise(window, missed)

    def summary_all(self) -> TimingSummary:
        """Return the summary of every cycle recorded (keep_all=True)."""
        with self._lock:
            records = tuple(list(column) for column in self._all)
            missed = self._missed_total
        return self._summarise((records[0], records[1], records[2]), missed)

    def records(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return every recorded (period, rtt, lateness) [s] as arrays (keep_all=True)."""
        with self._lock:
            return tuple(np.array(column) for column in self._all)  # type: ignore[return-value]

    def _summarise(self, window: tuple[list[float], list[float], list[float]],
                   missed: int) -> TimingSummary:
        periods = np.array(window[0][1:])  # the first period of a run has no predecessor
        rtts = np.array(window[1])
        lateness = np.array(window[2])
        n = len(window[1])
        answered = rtts[np.isfinite(rtts)] if n else rtts
        late = int(np.count_nonzero((lateness > self.late_s) | ~np.isfinite(rtts))) if n else 0

        def pct(values: np.ndarray, q: float) -> float:
            return float(np.percentile(values, q) * 1e6) if values.size else math.nan

        def top(values: np.ndarray) -> float:
            return float(values.max() * 1e6) if values.size else math.nan

        return TimingSummary(
            cycles=n,
            period_p50_us=pct(periods, 50), period_p99_us=pct(periods, 99),
            period_max_us=top(periods),
            period_min_us=float(periods.min() * 1e6) if periods.size else math.nan,
            rtt_p50_us=pct(answered, 50), rtt_p99_us=pct(answered, 99),
            rtt_max_us=top(answered),
            lateness_p99_us=pct(lateness, 99), lateness_max_us=top(lateness),
            late_cycles=late, late_per_10k=1e4 * late / n if n else math.nan,
            missed_syncs=missed, unanswered=int(n - answered.size),
        )


class CanCycle:
    """The SYNC cycle of one client in a dedicated thread.

    Args:
        sync: sends the SYNC (``network.sync``).
        client: the per-cycle hooks (a `DriveController`).
        rate_hz: SYNC rate [Hz].
        lead_cycles: the client's targets are for the SYNC after next plus this many periods
            minus one (see `DriveController`): reference time = deadline(k + 1) + lead T.
        answer_fraction: part of the period to wait for the answers.
        late_fraction: a SYNC later than this part of the period is a late cycle.
        spin_s: busy-wait this long before each deadline instead of sleeping (0: sleep only;
            a spin holds the GIL, measure before using it).
        keep_all: keep every cycle's timing for `CycleStats.summary_all` (benchmarks).
        priority: SCHED_FIFO priority of the cycle thread (0: the normal scheduler).
        wall_clock: the clock of stamps and reference times (system time: the ROS clock).

    """

    def __init__(self, sync: SyncSender, client: CycleClient, rate_hz: float, *,
                 lead_cycles: int = 1, answer_fraction: float = 0.8,
                 late_fraction: float = 0.25, spin_s: float = 0.0, keep_all: bool = False,
                 priority: int = 0, wall_clock: Callable[[], float] = time.time) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise CycleError(f'cycle rate {rate_hz} Hz must be positive')
        self.period_s = 1.0 / rate_hz
        self._sync = sync
        self._client = client
        self._lead = lead_cycles
        self._answer = answer_fraction * self.period_s
        self._spin = spin_s
        self._priority = priority
        self.scheduling = 'not started'
        self._wall = wall_clock
        self.stats = CycleStats(self.period_s, late_fraction, keep_all=keep_all)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None
        self.sync_count = 0

    @property
    def running(self) -> bool:
        """Return whether the cycle thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def failure(self) -> BaseException | None:
        """Return the exception that ended the thread, if any."""
        return self._failure

    def start(self) -> None:
        """Start sending SYNC."""
        if self.running:
            raise CycleError('the CAN cycle is already running')
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='sbj-can-cycle', daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop sending SYNC and join the thread."""
        self._stop.set()
        thread = self._thread
        if thread is not None:
            thread.join(timeout_s)
            if thread.is_alive():
                raise CycleError(f'the CAN cycle thread did not stop within {timeout_s} s')
        self._thread = None

    def _run(self) -> None:
        try:
            self.scheduling = set_realtime(self._priority)
            self._loop()
        except BaseException as err:  # the thread's last word; the host reports it
            self._failure = err
            logger.exception('sbj_driver: the CAN cycle stopped')

    def _loop(self) -> None:
        period = self.period_s
        clock = time.perf_counter
        sleep = time.sleep
        client = self._client
        stats = self.stats
        wall = self._wall
        offset = wall() - clock()  # wall = perf + offset; re-estimated once a second
        resync_every = max(1, round(1.0 / period))
        start = clock() + period
        k = 0
        previous_send = math.nan
        previous_reference = math.nan
        while not self._stop.is_set():
            deadline = start + k * period
            remaining = deadline - clock()
            if remaining > self._spin:
                sleep(remaining - self._spin)
            while clock() < deadline:
                pass
            # The target in the RPDO; a re-preparation counts its skip from the one prepared
            # after the last SYNC sent (the client bridges from that), however many passes.
            sent_reference = previous_reference
            for attempt in range(_RESENDS + 1):
                lateness = clock() - deadline
                if lateness >= period:
                    skipped = int(lateness // period)
                    stats.add_missed(skipped)
                    k += skipped
                    deadline += skipped * period
                    if previous_reference == previous_reference:
                        reference = deadline + self._lead * period + offset
                        client.prepare(reference, round((reference - previous_reference)
                                                        / period) * period)
                        sent_reference = reference
                client.before_sync()
                sent = clock()
                lateness = sent - deadline
                if lateness < period or attempt == _RESENDS or self._stop.is_set():
                    break
                # Stalled while sending the RPDO: its target is for a period gone by, and the
                # drive would take it for the period this SYNC falls in. Prepare and send anew
                # (the drive latches the last RPDO before the SYNC).
            previous_reference = sent_reference
            self._sync.transmit()
            stamp = wall()
            self.sync_count += 1
            wait = deadline + self._answer - clock()
            answered = client.answered.wait(wait) if wait > 0.0 else client.answered.is_set()
            rtt = client.answer_time - sent if answered else math.nan
            stats.add(sent - previous_send, rtt, lateness)
            previous_send = sent
            if k % resync_every == 0:
                offset = 0.9 * offset + 0.1 * (stamp - sent)
            reference = deadline + (1 + self._lead) * period + offset
            dt = period if previous_reference != previous_reference \
                else max(reference - previous_reference, 1e-6)
            # The grid is exact; only the offset's slow correction moves it by microseconds.
            dt = round(dt / period) * period if dt > 0.5 * period else dt
            previous_reference = reference
            client.after_sync(stamp, reference, dt)
            k += 1
