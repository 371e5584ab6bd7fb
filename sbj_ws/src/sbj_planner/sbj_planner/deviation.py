"""The pendulum's deviation from the nominal state at a nominal impact (pure, no ROS)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import enum
import math

LEFT = 1
RIGHT = -1


@dataclass(frozen=True)
class StateSample:
    """One measurement of the pendulum: time [s], phi [rad], phi' [rad/s]."""

    t: float
    phi: float
    phi_dot: float


@dataclass(frozen=True)
class Deviation:
    """Mirrored deviation at a nominal impact; positive delta_phi: larger amplitude."""

    t_impact: float
    side: int
    amplitude: float
    delta_phi: float
    delta_phi_dot: float
    sample_gap: float


class Pending(enum.Enum):
    """Why no deviation can be given yet, or at all."""

    NO_SAMPLE_AFTER = 'no sample after the impact time yet'
    NO_SAMPLE_BEFORE = 'no sample before the impact time is kept'
    GAP_TOO_WIDE = 'the samples around the impact time are too far apart'


def mirrored_deviation(phi: float, phi_dot: float, side: int, amplitude: float) -> tuple[
        float, float]:
    """Return (delta_phi, delta_phi_dot) of a state at a nominal impact on side."""
    if side not in (LEFT, RIGHT):
        raise ValueError(f'side must be LEFT (1) or RIGHT (-1), got {side}')
    return side * phi - amplitude, side * phi_dot


def state_at(before: StateSample, after: StateSample, t: float) -> tuple[float, float]:
    """Interpolate (phi, phi') at t between two samples.

    phi by the cubic Hermite through both samples' angle and rate (exact to third order, so
    the error at 1 kHz is far below an encoder count); phi' linearly.
    """
    h = after.t - before.t
    if h <= 0.0:
        return after.phi, after.phi_dot
    s = min(max((t - before.t) / h, 0.0), 1.0)
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    phi = (h00 * before.phi + h10 * h * before.phi_dot + h01 * after.phi
           + h11 * h * after.phi_dot)
    phi_dot = before.phi_dot + s * (after.phi_dot - before.phi_dot)
    return phi, phi_dot


class SampleWindow:
    """The last few seconds of state samples, in time order, for deviations at past times."""

    def __init__(self, keep_s: float = 2.0) -> None:
        if not keep_s > 0.0:
            raise ValueError(f'keep_s must be positive, got {keep_s}')
        self.keep_s = keep_s
        self._samples: deque[StateSample] = deque()
        self.rejected = 0

    def add(self, sample: StateSample) -> bool:
        """Append a sample; an out-of-order or non-finite one is counted and dropped."""
        if not all(math.isfinite(v) for v in (sample.t, sample.phi, sample.phi_dot)):
            self.rejected += 1
            return False
        if self._samples and sample.t <= self._samples[-1].t:
            self.rejected += 1
            return False
        self._samples.append(sample)
        while self._samples and self._samples[0].t < sample.t - self.keep_s:
            self._samples.popleft()
        return True

    @property
    def latest(self) -> StateSample | None:
        """Return the newest sample, if any."""
        return self._samples[-1] if self._samples else None

    def bracket(self, t: float) -> tuple[StateSample, StateSample] | Pending:
        """Return the two samples around t, or why there are none."""
        samples = self._samples
        if not samples or samples[-1].t < t:
            return Pending.NO_SAMPLE_AFTER
        if samples[0].t > t:
            return Pending.NO_SAMPLE_BEFORE
        # Impacts are recent: search backwards from the newest sample.
        for i in range(len(samples) - 1, 0, -1):
            if samples[i - 1].t <= t:
                return samples[i - 1], samples[i]
        return samples[0], samples[0]

    def deviation(self, t_impact: float, side: int, amplitude: float,
                  max_gap_s: float) -> Deviation | Pending:
        """Return the deviation at a nominal impact, or why it cannot be given (yet)."""
        pair = self.bracket(t_impact)
        if isinstance(pair, Pending):
            return pair
        before, after = pair
        gap = after.t - before.t
        if gap > max_gap_s:
            return Pending.GAP_TOO_WIDE
        phi, phi_dot = state_at(before, after, t_impact)
        delta_phi, delta_phi_dot = mirrored_deviation(phi, phi_dot, side, amplitude)
        return Deviation(t_impact=t_impact, side=side, amplitude=amplitude,
                         delta_phi=delta_phi, delta_phi_dot=delta_phi_dot, sample_gap=gap)


@dataclass(frozen=True)
class ScheduledDeviation:
    """A nominal impact to measure at: index, time [s], side, amplitude [rad]."""

    index: int
    time: float
    side: int
    amplitude: float


@dataclass(frozen=True)
class Measured:
    """The deviation at a scheduled impact."""

    index: int
    deviation: Deviation


@dataclass(frozen=True)
class Missed:
    """A scheduled impact whose deviation cannot be given, and why."""

    index: int
    time: float
    why: str


class DeviationTracker:
    """The deviation node's logic: scheduled impacts in, one deviation (or a miss) each out.

    A deviation is given as soon as a sample after the impact arrives (the two samples around
    it closer than max_gap_s); an impact whose samples cannot give one is missed, and so is
    one still without a sample after it give_up_after_s after it by the clock (`tick`: the
    samples may have stopped). The deviation node and the offline loop both use it.
    """

    def __init__(self, max_gap_s: float = 0.02, give_up_after_s: float = 0.04,
                 keep_s: float = 2.0) -> None:
        self.window = SampleWindow(keep_s=keep_s)
        self.max_gap_s = max_gap_s
        self.give_up_after_s = give_up_after_s
        self.pending: dict[int, ScheduledDeviation] = {}
        self.measured = 0
        self.missed = 0
        self._clock_offset: float | None = None

    def schedule(self, impact: ScheduledDeviation) -> list[Measured | Missed]:
        """Remember a coming impact (a repeated index replaces the earlier one)."""
        if impact.side not in (LEFT, RIGHT):
            raise ValueError(f'impact {impact.index}: side {impact.side} is not LEFT (1) or '
                             'RIGHT (-1)')
        self.pending[impact.index] = impact
        return self._answer()

    def add(self, sample: StateSample, now: float | None = None) -> list[Measured | Missed]:
        """Add a sample (arrived at clock time now); return what it answers.

        A non-finite or out-of-order sample is dropped (counted in window.rejected).
        """
        if self.window.add(sample) and now is not None:
            self._clock_offset = now - sample.t
        return self._answer() if self.pending else []

    def tick(self, now: float) -> list[Missed]:
        """Give up on the impacts that have waited give_up_after_s by the clock [s].

        The clock is carried over to the samples' time by the offset seen at the last sample
        (`add(sample, now)`), so stamps of another clock (a bag played back) work too.
        """
        if self._clock_offset is None:
            return []
        sample_time = now - self._clock_offset
        out = []
        for index, impact in sorted(self.pending.items()):
            if sample_time > impact.time + self.give_up_after_s:
                out.append(Missed(index, impact.time, f'no sample within '
                                  f'{self.give_up_after_s:g} s after it'))
                self.missed += 1
                del self.pending[index]
        return out

    def _answer(self) -> list[Measured | Missed]:
        latest = self.window.latest
        if latest is None:
            return []
        out: list[Measured | Missed] = []
        for index, impact in sorted(self.pending.items()):
            result = self.window.deviation(impact.time, impact.side, impact.amplitude,
                                           self.max_gap_s)
            if isinstance(result, Deviation):
                out.append(Measured(index, result))
                self.measured += 1
                del self.pending[index]
            elif (result is not Pending.NO_SAMPLE_AFTER
                  or latest.t > impact.time + self.give_up_after_s):
                why = (result.value if result is not Pending.NO_SAMPLE_AFTER
                       else f'no sample within {self.give_up_after_s:g} s after it')
                out.append(Missed(index, impact.time, why))
                self.missed += 1
                del self.pending[index]
        return out
