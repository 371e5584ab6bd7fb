"""The measures of a juggling run, pure numpy on the value objects of `topics` and `deviation`.

Deviation statistics, amplitude steps, push recovery, ball drops, service latency, fallbacks.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import itertools
import math

import numpy as np

from sbj_analysis.deviation import (
    INTERVAL_DELTA_PHI,
    INTERVAL_DELTA_PHI_DOT,
    ImpactDeviation,
)
from sbj_analysis.topics import (
    BALL_DROPPED,
    LEFT,
    RIGHT,
    BallSeries,
    JointStates,
    PushRecord,
    ScheduledImpact,
    StatusSeries,
    TrajectorySegment,
)

#: Impacts that must lie inside (23) in a row before a push counts as recovered.
SETTLE_IMPACTS = 3


# --- statistics (paper V.A) -------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class AmplitudeStatistics:
    """Deviation statistics at one nominal amplitude (rad, rad/s; std with ddof = 1)."""

    amplitude: float
    impacts: int
    excluded: int
    first_time: float
    last_time: float
    mean_delta_phi: float
    std_delta_phi: float
    mean_delta_phi_dot: float
    std_delta_phi_dot: float


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    data = np.asarray(values, dtype=float)
    if data.size == 0:
        return math.nan, math.nan
    return float(np.mean(data)), float(np.std(data, ddof=1)) if data.size > 1 else math.nan


def statistics_by_amplitude(deviations: Sequence[ImpactDeviation],
                            excluded: set[int] | None = None) -> list[AmplitudeStatistics]:
    """Return the mean and std of the deviations per nominal amplitude, ascending.

    Impacts whose index is in `excluded` (push recoveries) are counted but left out.
    """
    skip = excluded or set()
    groups: dict[float, list[ImpactDeviation]] = {}
    for d in deviations:
        groups.setdefault(round(d.amplitude, 9), []).append(d)
    result = []
    for amplitude in sorted(groups):
        members = groups[amplitude]
        used = [d for d in members if d.index not in skip]
        mean_phi, std_phi = _mean_std([d.delta_phi for d in used])
        mean_phi_dot, std_phi_dot = _mean_std([d.delta_phi_dot for d in used])
        times = [d.time for d in used] or [math.nan]
        result.append(AmplitudeStatistics(amplitude, len(used), len(members) - len(used),
                                          min(times), max(times), mean_phi, std_phi,
                                          mean_phi_dot, std_phi_dot))
    return result


# --- push recovery ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PushResponse:
    """One push and the recovery back into the interval (23).

    Attributes:
        source: 'record' (a /sbj/sim/push message) or 'deviation jump'.
        time: the push time (the record's, or the nominal impact where the jump was seen) [s].
        onset_index, onset_time: the first nominal impact after the push.
        delta_phi, delta_phi_dot: the deviation at that impact [rad, rad/s].
        peak_delta_phi, peak_delta_phi_dot: the largest |deviation| until recovery (signed).
        half_swings: impacts from the onset to the first of SETTLE_IMPACTS impacts in a row
            inside (23); None if it never got back.
        recovered_index, recovered_time: that first impact; None if not recovered.
        settled_fully: False when the bag ended before SETTLE_IMPACTS inside impacts.
        excluded: the impact indices of the recovery (onset up to, not including, recovery).

    """

    source: str
    time: float
    onset_index: int
    onset_time: float
    delta_phi: float
    delta_phi_dot: float
    peak_delta_phi: float
    peak_delta_phi_dot: float
    half_swings: int | None
    recovered_index: int | None
    recovered_time: float | None
    settled_fully: bool
    excluded: tuple[int, ...]


def _onsets_from_jumps(deviations: Sequence[ImpactDeviation]) -> list[int]:
    onsets = []
    for k in range(1, len(deviations)):
        before, now = deviations[k - 1], deviations[k]
        jump_phi = abs(now.delta_phi - before.delta_phi) > INTERVAL_DELTA_PHI
        jump_phi_dot = abs(now.delta_phi_dot - before.delta_phi_dot) > INTERVAL_DELTA_PHI_DOT
        if before.inside_interval() and not now.inside_interval() and (jump_phi or jump_phi_dot):
            onsets.append(k)
    return onsets


def detect_pushes(deviations: Sequence[ImpactDeviation], records: Sequence[PushRecord] = (),
                  *, settle_impacts: int = SETTLE_IMPACTS,
                  amplitude_steps: Sequence[float] = ()) -> list[PushResponse]:
    """Return the pushes (recorded, or else jumps of the deviation out of (23)) and recoveries.

    A jump is an impact outside (23) right after one inside, whose deviation changed by more
    than the half-width of (23) in phi or phi'; a jump within two impacts after an amplitude
    step (times in amplitude_steps) is the step, not a push. The recovery counts the
    half-swings (impacts) until `settle_impacts` impacts in a row lie inside (23).
    """
    devs = sorted(deviations, key=lambda d: d.index)
    if not devs:
        return []
    times = np.array([d.time for d in devs])
    starts: list[tuple[int, str, float]] = []
    if records:
        for record in sorted(records, key=lambda r: r.time):
            k = int(np.searchsorted(times, record.time, side='right'))
            if k < len(devs) and (not starts or starts[-1][0] != k):
                starts.append((k, 'record', record.time))
    else:
        steps = np.asarray(sorted(amplitude_steps), dtype=float)

        def after_step(k: int) -> bool:
            earlier = steps[steps <= devs[k].time]
            return bool(earlier.size) and sum(
                1 for d in devs if earlier[-1] <= d.time <= devs[k].time) <= 2

        starts = [(k, 'deviation jump', devs[k].time) for k in _onsets_from_jumps(devs)
                  if not after_step(k)]
    inside = [d.inside_interval() for d in devs]
    responses: list[PushResponse] = []
    busy_until = -1
    for n, (k, source, time) in enumerate(starts):
        if k <= busy_until:
            continue
        limit = starts[n + 1][0] if n + 1 < len(starts) else len(devs)
        recovered = None
        fully = True
        for j in range(k, limit):
            run = inside[j:min(j + settle_impacts, limit)]
            if all(run) and (len(run) == settle_impacts or j + len(run) == len(devs)):
                recovered = j
                fully = len(run) == settle_impacts
                break
        end = recovered if recovered is not None else limit
        window = devs[k:max(end, k + 1)]
        peak_phi = max((d.delta_phi for d in window), key=abs)
        peak_phi_dot = max((d.delta_phi_dot for d in window), key=abs)
        onset = devs[k]
        responses.append(PushResponse(
            source, time, onset.index, onset.time, onset.delta_phi, onset.delta_phi_dot,
            peak_phi, peak_phi_dot,
            None if recovered is None else devs[recovered].index - onset.index,
            None if recovered is None else devs[recovered].index,
            None if recovered is None else devs[recovered].time,
            fully and recovered is not None,
            tuple(d.index for d in devs[k:end])))
        busy_until = end - 1
    return responses


# --- amplitude over time ----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Peak:
    """One measured peak of the swing: time [s], side (LEFT: phi > 0), amplitude |phi| [rad]."""

    time: float
    side: int
    amplitude: float


def measured_peaks(states: JointStates, *, min_amplitude: float = math.radians(2.0)
                   ) -> list[Peak]:
    """Return the peaks of |phi| between consecutive zero crossings (parabola-refined)."""
    phi = states.phi
    if phi.size < 5:
        return []
    sign = np.sign(phi)
    crossings = np.flatnonzero(sign[1:] * sign[:-1] < 0) + 1
    peaks = []
    for a, b in itertools.pairwise(crossings):
        segment = np.abs(phi[a:b])
        if segment.size < 3:
            continue
        i = int(np.argmax(segment)) + a
        t, value = float(states.t[i]), abs(float(phi[i]))
        if a < i < b - 1:
            y0, y1, y2 = abs(phi[i - 1]), abs(phi[i]), abs(phi[i + 1])
            denominator = y0 - 2 * y1 + y2
            if denominator < 0.0:
                shift = 0.5 * (y0 - y2) / denominator
                if abs(shift) <= 1.0:
                    value = float(y1 - 0.25 * (y0 - y2) * shift)
                    h = 0.5 * (states.t[i + 1] - states.t[i - 1])
                    t = float(states.t[i] + shift * h)
        if value >= min_amplitude:
            peaks.append(Peak(t, LEFT if phi[i] > 0 else RIGHT, value))
    return peaks


@dataclasses.dataclass(frozen=True)
class AmplitudeStep:
    """A change of the commanded amplitude and how the measured peaks followed it.

    Attributes:
        time: when the commander status first showed the new value [s].
        kind: 'active' (the tables in use) or 'target'.
        before, after: amplitudes [rad].
        half_swings_to_settle: measured peaks from the step to the first of three in a row
            within 0.5 deg (the phi half-width of (23)) of `after`; None if never (or for
            target steps).
        settled_time: the time of that peak [s].

    """

    time: float
    kind: str
    before: float
    after: float
    half_swings_to_settle: int | None
    settled_time: float | None


def _settle(peaks: Sequence[Peak], time: float, amplitude: float, run: int = 3
            ) -> tuple[int | None, float | None]:
    after = [p for p in peaks if p.time > time]
    close = [abs(p.amplitude - amplitude) <= INTERVAL_DELTA_PHI for p in after]
    for j in range(len(after)):
        window = close[j:j + run]
        if window and all(window) and (len(window) == run or j + len(window) == len(after)):
            return j, after[j].time
    return None, None


def commanded_steps(status: StatusSeries, peaks: Sequence[Peak]) -> list[AmplitudeStep]:
    """Return the steps of the active and target amplitude, with the measured settling."""
    steps = []
    for kind, values in (('active', status.active_amplitude),
                         ('target', status.target_amplitude)):
        for k in range(1, values.size):
            if abs(values[k] - values[k - 1]) > 1e-9:
                settle = (_settle(peaks, float(status.t[k]), float(values[k])) if
                          kind == 'active' else (None, None))
                steps.append(AmplitudeStep(float(status.t[k]), kind, float(values[k - 1]),
                                           float(values[k]), *settle))
    return sorted(steps, key=lambda s: (s.time, s.kind))


@dataclasses.dataclass(frozen=True)
class AmplitudeLevel:
    """A stretch of constant active amplitude and the peaks measured in it (rad, s)."""

    amplitude: float
    start: float
    end: float
    peaks: int
    mean_peak: float
    std_peak: float


def amplitude_levels(status: StatusSeries, peaks: Sequence[Peak], end_time: float
                     ) -> list[AmplitudeLevel]:
    """Return the constant-active-amplitude stretches with their measured peak amplitudes."""
    levels = []
    values = status.active_amplitude
    edges = [0] + [k for k in range(1, values.size) if abs(values[k] - values[k - 1]) > 1e-9]
    for n, k in enumerate(edges):
        start = float(status.t[k])
        end = float(status.t[edges[n + 1]]) if n + 1 < len(edges) else end_time
        inside = [p.amplitude for p in peaks if start <= p.time < end]
        mean, std = _mean_std(inside)
        levels.append(AmplitudeLevel(float(values[k]), start, end, len(inside), mean, std))
    return levels


@dataclasses.dataclass(frozen=True)
class MeasuredStep:
    """A level change of the measured peak amplitude: at the peak `time`, before/after [rad]."""

    time: float
    before: float
    after: float


def measured_steps(peaks: Sequence[Peak], *, window: int = 4,
                   threshold: float = math.radians(0.3)) -> list[MeasuredStep]:
    """Return level changes of the peak amplitude (medians of `window` peaks either side)."""
    values = np.array([p.amplitude for p in peaks])
    if values.size < 2 * window:
        return []
    change = np.zeros(values.size)
    for k in range(window, values.size - window + 1):
        change[k] = np.median(values[k:k + window]) - np.median(values[k - window:k])
    steps = []
    k = window
    while k <= values.size - window:
        if abs(change[k]) > threshold:
            stop = min(k + window, values.size - window + 1)
            best = k + int(np.argmax(np.abs(change[k:stop])))
            steps.append(MeasuredStep(peaks[best].time,
                                      float(np.median(values[best - window:best])),
                                      float(np.median(values[best:best + window]))))
            k = best + window
        else:
            k += 1
    return steps


# --- ball drops -------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Drop:
    """A transition of the ball to DROPPED: time [s], paddle impacts before it, position [m]."""

    time: float
    impacts: int
    x: float
    y: float


def ball_drops(ball: BallSeries) -> tuple[list[Drop], bool]:
    """Return the DROPPED transitions and whether the bag starts with the ball dropped."""
    dropped = ball.phase == BALL_DROPPED
    drops = []
    for k in np.flatnonzero(dropped[1:] & ~dropped[:-1]) + 1:
        drops.append(Drop(float(ball.t[k]), int(max(ball.impacts[k], ball.impacts[k - 1])),
                          float(ball.x[k]), float(ball.y[k])))
    return drops, bool(dropped.size and dropped[0])


# --- service latency and fallbacks ------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Latency:
    """Nominal impact to the arrival of the next /sbj/paddle_trajectory in the bag [s]."""

    index: int
    impact_time: float
    arrival_time: float
    latency: float


def service_latencies(impacts: Sequence[ScheduledImpact],
                      trajectories: Sequence[TrajectorySegment]
                      ) -> tuple[list[Latency], list[int]]:
    """Return the latency at every impact and the impacts no trajectory followed in time.

    The next trajectory must arrive before the next nominal impact to count.
    """
    arrivals = np.sort(np.array([s.receive_time for s in trajectories]))
    ordered = sorted(impacts, key=lambda i: i.time)
    found: list[Latency] = []
    unanswered: list[int] = []
    for n, impact in enumerate(ordered):
        k = int(np.searchsorted(arrivals, impact.time, side='left'))
        limit = ordered[n + 1].time if n + 1 < len(ordered) else math.inf
        if k < arrivals.size and arrivals[k] < limit:
            found.append(Latency(impact.index, impact.time, float(arrivals[k]),
                                 float(arrivals[k] - impact.time)))
        elif arrivals.size and impact.time < arrivals[-1]:
            unanswered.append(impact.index)
    return found, unanswered


@dataclasses.dataclass(frozen=True)
class FallbackEvent:
    """A rise of CommanderStatus.fallbacks: time [s], new count, the reason then given."""

    time: float
    fallbacks: int
    reason: str


def fallback_events(status: StatusSeries) -> list[FallbackEvent]:
    """Return every increase of the fallback count with the reason the status gave."""
    events = []
    previous = 0
    for k in range(status.fallbacks.size):
        count = int(status.fallbacks[k])
        if count > previous:
            events.append(FallbackEvent(float(status.t[k]), count,
                                        status.last_fallback_reason[k]))
        previous = max(previous, count)
    return events


def percentiles(values: Sequence[float]) -> dict[str, float]:
    """Return count, mean, p50, p99 and max of values (NaN where empty)."""
    data = np.asarray(values, dtype=float)
    if data.size == 0:
        return {'count': 0, 'mean': math.nan, 'p50': math.nan, 'p99': math.nan,
                'max': math.nan}
    return {'count': int(data.size), 'mean': float(np.mean(data)),
            'p50': float(np.percentile(data, 50)), 'p99': float(np.percentile(data, 99)),
            'max': float(np.max(data))}
