"""Encoder quantisation and velocity estimation, shared by the simulator and the driver.

The simulator turns the true pendulum angle and paddle position into counts with these models;
the driver turns the counts it reads back into angles and positions with the same ones, and
both estimate velocities with the same `VelocityEstimator`, so a simulated joint state is made
the way a measured one is.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import functools
import math

import numpy as np
import numpy.typing as npt

__all__ = [
    'EncoderError',
    'EncoderModel',
    'LinearEncoderModel',
    'NonIncreasingTimeError',
    'Quantizer',
    'VelocityEstimator',
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class EncoderError(ValueError):
    """An invalid encoder model, estimator setting or sample."""


class NonIncreasingTimeError(EncoderError):
    """A sample whose time is not after the previous sample's."""


@dataclass(frozen=True)
class Quantizer:
    """Nearest-count quantisation with a resolution [units per count] and a zero offset.

    A value x reads as counts round(x / resolution) + zero_offset_counts (halves round up), so
    each count is the centre of its cell and the read-back error lies within half a count,
    without bias. A real encoder's cell edges sit wherever its disc puts them; with nearest
    rounding they sit half a count from the zero, which is as good a choice as any.
    Counts are not wrapped: they model a multi-turn (or unwrapped) reading.
    """

    resolution: float
    zero_offset_counts: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and self.resolution > 0.0):
            raise EncoderError(
                f'resolution={self.resolution!r} must be finite and positive (units per count)'
            )

    def to_counts(self, value: float) -> int:
        """Return the counts that read the value."""
        if not math.isfinite(value):
            raise EncoderError(f'cannot quantise {value!r}; the value must be finite')
        return math.floor(value / self.resolution + 0.5) + self.zero_offset_counts

    def to_value(self, counts: int) -> float:
        """Return the value that the counts stand for (the centre of the cell)."""
        return (counts - self.zero_offset_counts) * self.resolution

    def quantize(self, value: float) -> float:
        """Return the value as read back through the counts."""
        return self.to_value(self.to_counts(value))

    def to_counts_array(self, values: npt.ArrayLike) -> IntArray:
        """Return the counts for an array of values."""
        x = np.asarray(values, dtype=np.float64)
        if not np.all(np.isfinite(x)):
            raise EncoderError('cannot quantise non-finite values; every value must be finite')
        counts: IntArray = np.floor(x / self.resolution + 0.5).astype(np.int64)
        return counts + self.zero_offset_counts

    def to_value_array(self, counts: npt.ArrayLike) -> FloatArray:
        """Return the values for an array of counts."""
        c = np.asarray(counts, dtype=np.int64)
        values: FloatArray = (c - self.zero_offset_counts).astype(np.float64) * self.resolution
        return values


def _noisy_counts(
    quantizer: Quantizer,
    value: float,
    noise_std_counts: float,
    rng: np.random.Generator | None,
) -> int:
    if noise_std_counts == 0.0:
        return quantizer.to_counts(value)
    if rng is None:
        raise EncoderError(
            f'noise_std_counts={noise_std_counts} needs a random generator: pass '
            'rng=np.random.default_rng(seed)'
        )
    noise = float(rng.normal(0.0, noise_std_counts)) * quantizer.resolution
    return quantizer.to_counts(value + noise)


def _noisy_counts_array(
    quantizer: Quantizer,
    values: npt.ArrayLike,
    noise_std_counts: float,
    rng: np.random.Generator | None,
) -> IntArray:
    """Return the counts read at each value, noise added (the vector form of _noisy_counts)."""
    x = np.asarray(values, dtype=np.float64)
    if noise_std_counts != 0.0:
        if rng is None:
            raise EncoderError(
                f'noise_std_counts={noise_std_counts} needs a random generator: pass '
                'rng=np.random.default_rng(seed)'
            )
        x = x + rng.normal(0.0, noise_std_counts, size=x.shape) * quantizer.resolution
    return quantizer.to_counts_array(x)


def _check_model(counts_name: str, counts: int, noise_std_counts: float) -> None:
    if isinstance(counts, bool) or not isinstance(counts, int) or counts <= 0:
        raise EncoderError(f'{counts_name}={counts!r} must be a positive integer')
    if not (math.isfinite(noise_std_counts) and noise_std_counts >= 0.0):
        raise EncoderError(
            f'noise_std_counts={noise_std_counts!r} must be finite and non-negative'
        )


@dataclass(frozen=True)
class EncoderModel:
    """A rotary encoder: counts per revolution, the count at zero angle, noise [counts, 1 sigma].

    The default 2^16 counts per revolution (0.0055 deg) is a common absolute encoder.
    """

    counts_per_rev: int = 2**16
    zero_offset_counts: int = 0
    noise_std_counts: float = 0.0
    quantizer: Quantizer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_model('counts_per_rev', self.counts_per_rev, self.noise_std_counts)
        object.__setattr__(
            self,
            'quantizer',
            Quantizer(2.0 * math.pi / self.counts_per_rev, int(self.zero_offset_counts)),
        )

    @property
    def resolution_rad(self) -> float:
        """Return the angle of one count [rad]."""
        return self.quantizer.resolution

    def angle_to_counts(self, phi: float) -> int:
        """Return the counts read at the angle [rad] (nearest count, no wrapping)."""
        return self.quantizer.to_counts(phi)

    def counts_to_angle(self, counts: int) -> float:
        """Return the angle [rad] the counts stand for."""
        return self.quantizer.to_value(counts)

    def measure(self, phi: float, rng: np.random.Generator | None = None) -> int:
        """Return the counts read at the angle [rad], with the model's noise added."""
        return _noisy_counts(self.quantizer, phi, self.noise_std_counts, rng)

    def measure_many(
        self, phi: npt.ArrayLike, rng: np.random.Generator | None = None
    ) -> IntArray:
        """Return the counts read at each angle [rad] (the vector form of measure)."""
        return _noisy_counts_array(self.quantizer, phi, self.noise_std_counts, rng)


@dataclass(frozen=True)
class LinearEncoderModel:
    """A linear encoder (the paddle motor's): counts per metre, zero offset, noise [counts].

    The default of 10^6 counts per metre is a 1 um resolution.
    """

    counts_per_meter: int = 1_000_000
    zero_offset_counts: int = 0
    noise_std_counts: float = 0.0
    quantizer: Quantizer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_model('counts_per_meter', self.counts_per_meter, self.noise_std_counts)
        object.__setattr__(
            self, 'quantizer', Quantizer(1.0 / self.counts_per_meter, int(self.zero_offset_counts))
        )

    @property
    def resolution_m(self) -> float:
        """Return the length of one count [m]."""
        return self.quantizer.resolution

    def position_to_counts(self, z: float) -> int:
        """Return the counts read at the position [m] (nearest count)."""
        return self.quantizer.to_counts(z)

    def counts_to_position(self, counts: int) -> float:
        """Return the position [m] the counts stand for."""
        return self.quantizer.to_value(counts)

    def measure(self, z: float, rng: np.random.Generator | None = None) -> int:
        """Return the counts read at the position [m], with the model's noise added."""
        return _noisy_counts(self.quantizer, z, self.noise_std_counts, rng)

    def measure_many(self, z: npt.ArrayLike, rng: np.random.Generator | None = None) -> IntArray:
        """Return the counts read at each position [m] (the vector form of measure)."""
        return _noisy_counts_array(self.quantizer, z, self.noise_std_counts, rng)


class VelocityEstimator:
    """Velocity from position samples: a least-squares polynomial over the last samples.

    Each update fits a polynomial of `order` (1 or 2) to the last `window` samples, using
    their actual times, and returns its slope at the newest sample: a Savitzky-Golay
    differentiator that also takes uneven or dropped samples. Why this one:

    * A line fit (order 1) is the derivative at the middle of the window, so it lags by half
      the window: at 1 kHz with a window of 40 that is 19.5 ms, 2.1 deg/s of error at the
      turning points of a 20 deg swing. A first-order-filtered difference lags the same way.
    * A quadratic fit (order 2) evaluated at the newest sample has no lag for motion of
      constant acceleration; its bias grows with jerk * window^2 and its noise falls with the
      window, so a window balances the two. With 2^16 counts/rev at 1 kHz, 40 samples is the
      best: 0.12 deg/s RMS on a 20 deg, 1.875 s swing, 0.04 ms of lag (test_encoder.py).
    * A tracking (alpha-beta-gamma) filter reaches a similar balance, but its memory is
      infinite and its transient after a reset or a gap depends on its gains; the fit is
      exact for polynomials up to its order as soon as order + 1 samples are in, and forgets
      everything older than the window.

    Before the window fills, the fit uses the samples it has (velocity 0.0 from a single
    sample, a difference from two; `ready` is False). A sample more than `max_gap_s` after
    the previous one restarts the window, as stale samples would spoil the fit; a dropped
    sample or two just widens the window in time. A sample not after the previous one raises
    `NonIncreasingTimeError` (a duplicated or reordered sample is the caller's bug or bus
    fault; call `reset()` after a clock jump).
    """

    def __init__(self, window: int = 40, order: int = 2, max_gap_s: float | None = 0.05) -> None:
        if order not in (1, 2):
            raise EncoderError(f'order={order!r} must be 1 (line) or 2 (quadratic)')
        if isinstance(window, bool) or not isinstance(window, int) or window < order + 1:
            raise EncoderError(
                f'window={window!r} must be an integer of at least order + 1 = {order + 1}'
            )
        if max_gap_s is not None and not (math.isfinite(max_gap_s) and max_gap_s > 0.0):
            raise EncoderError(f'max_gap_s={max_gap_s!r} must be positive and finite, or None')
        self.window = window
        self.order = order
        self.max_gap_s = max_gap_s
        self._t: deque[float] = deque(maxlen=window)
        self._x: deque[float] = deque(maxlen=window)
        self._velocity = 0.0
        # Set by a block of update_many: the held window is spaced evenly by grid[0] and ends
        # at grid[1]; x_tail holds its last window - 1 positions. Any other sample clears it.
        self._grid: tuple[float, float] | None = None
        self._x_tail: FloatArray = np.zeros(0)

    @property
    def velocity(self) -> float:
        """Return the latest estimate [units of position per second]."""
        return self._velocity

    @property
    def ready(self) -> bool:
        """Return whether the window is full (the estimate has its designed noise and lag)."""
        return len(self._t) == self.window

    def reset(self) -> None:
        """Forget every sample."""
        self._t.clear()
        self._x.clear()
        self._velocity = 0.0
        self._grid = None

    def update(self, t: float, x: float) -> float:
        """Add a sample (time [s], position) and return the velocity estimate at t.

        Raises:
            EncoderError: t or x is not finite.
            NonIncreasingTimeError: t is not after the previous sample's time.

        """
        if not (math.isfinite(t) and math.isfinite(x)):
            raise EncoderError(f'sample (t={t!r}, x={x!r}) is not finite; pass finite values')
        if self._t:
            last = self._t[-1]
            if not t > last:
                raise NonIncreasingTimeError(
                    f'sample time {t!r} s is not after the previous {last!r} s; feed samples in '
                    'time order, drop duplicates, or reset() after a clock jump'
                )
            if self.max_gap_s is not None and t - last > self.max_gap_s:
                self.reset()
        self._grid = None
        self._t.append(t)
        self._x.append(x)
        self._velocity = self._fit()
        return self._velocity

    def update_many(
        self, t: npt.ArrayLike, x: npt.ArrayLike, *, period_s: float | None = None
    ) -> FloatArray:
        """Add samples in time order; return the velocity estimate at each (update's vector form).

        With period_s [s], samples spaced evenly by it are evaluated as a block: the fit of a
        full window of evenly spaced samples is linear in the positions, a fixed FIR filter
        whose taps are read off the fit itself (one probe per tap), so it is the same
        estimator and agrees with `update` to rounding (about 1e-13 of the velocity). Samples
        while the window fills, samples not spaced by period_s (within a millionth of it; a
        gap, a jitter) and every sample without period_s go through `update` one by one.

        Raises:
            EncoderError: a time or position is not finite, or period_s is not positive.
            NonIncreasingTimeError: the times are not increasing.

        """
        tq = np.asarray(t, dtype=np.float64).reshape(-1)
        xq = np.asarray(x, dtype=np.float64).reshape(-1)
        if tq.shape != xq.shape:
            raise EncoderError(f'{tq.size} times for {xq.size} positions; give one time per '
                               'position')
        first = tq.size  # the samples before `first` go through update
        if period_s is not None:
            if not (math.isfinite(period_s) and period_s > 0.0):
                raise EncoderError(f'period_s={period_s!r} must be positive and finite, or None')
            first = min(tq.size, max(0, self.window - 1 - len(self._t)))
            if first == 0 and self._block_fits(tq, xq, period_s):  # the common case
                return self._filter_block(tq, xq, period_s)
        out = np.empty(tq.size)
        update = self.update
        for i in range(first):
            out[i] = update(float(tq[i]), float(xq[i]))
        if first < tq.size:
            assert period_s is not None
            tb, xb = tq[first:], xq[first:]
            if self._block_fits(tb, xb, period_s):
                out[first:] = self._filter_block(tb, xb, period_s)
            else:
                for i in range(first, tq.size):
                    out[i] = update(float(tq[i]), float(xq[i]))
        return out

    def _block_fits(self, t: FloatArray, x: FloatArray, period_s: float) -> bool:
        """Return whether the filter may take the block: evenly spaced, finite positions."""
        # A sum is not finite when a value is not (or, harmlessly, when it overflows).
        return self._evenly_spaced(t, period_s) and math.isfinite(x.sum())

    def _evenly_spaced(self, t: FloatArray, period_s: float) -> bool:
        """Return whether the window before t and t itself are spaced by period_s, no reset."""
        held = len(self._t)
        if held < self.window - 1:
            return False  # a gap restarted the window while it was filling
        if self.max_gap_s is not None and period_s > self.max_gap_s:
            return False  # every sample would restart the window
        tolerance = 1e-6 * period_s
        grid = self._grid
        if grid is not None and grid[0] == period_s:  # the window is known even: check t only
            if t.size > 32:
                return (abs(float(t[0]) - grid[1] - period_s) <= tolerance
                        and float(np.abs(np.diff(t) - period_s).max()) <= tolerance)
            previous = grid[1]
            for time_s in t.tolist():  # a few samples: cheaper in Python than through numpy
                if abs(time_s - previous - period_s) > tolerance:
                    return False
                previous = time_s
            return True
        history = np.fromiter(self._t, dtype=np.float64, count=held)[held - (self.window - 1):]
        steps = np.diff(np.concatenate((history, t)))
        return float(np.abs(steps - period_s).max()) <= tolerance

    def fir_taps(self, period_s: float) -> FloatArray:
        """Return the weights w of the full-window fit at even spacing: v = sum_i w_i x_i.

        Read off the fit itself (one probe per tap) and kept for every estimator of the same
        window, order and period; the first call costs window^2 updates.
        """
        return _fir_taps(self.window, self.order, float(period_s))

    def _filter_block(self, t: FloatArray, x: FloatArray, period_s: float) -> FloatArray:
        """Return the estimates at evenly spaced samples after a full window; keep the state."""
        window = self.window
        if self._grid is not None and self._grid[0] == period_s:
            tail = self._x_tail
        else:
            held = len(self._x)
            tail = np.fromiter(self._x, dtype=np.float64, count=held)[held - (window - 1):]
        values = np.concatenate((tail, x))
        # sum_i w_i x_i over each window (the taps sum to zero: the fit's x - x_new form
        # differs by rounding only).
        velocities: FloatArray = np.correlate(values, self.fir_taps(period_s), mode='valid')
        self._t.extend(t[-window:].tolist())
        self._x.extend(x[-window:].tolist())
        self._x_tail = values[-(window - 1):]
        self._grid = (period_s, float(t[-1]))
        self._velocity = float(velocities[-1])
        return velocities

    def _fit(self) -> float:
        n = len(self._t)
        if n < 2:
            return 0.0
        t_new, x_new = self._t[-1], self._x[-1]
        inv_span = 1.0 / (t_new - self._t[0])
        # Times scaled to u in [-1, 0] and positions relative to the newest: well conditioned.
        s1 = s2 = s3 = s4 = b0 = b1 = b2 = 0.0
        for ti, xi in zip(self._t, self._x, strict=True):
            u = (ti - t_new) * inv_span
            y = xi - x_new
            u2 = u * u
            s1 += u
            s2 += u2
            s3 += u2 * u
            s4 += u2 * u2
            b0 += y
            b1 += y * u
            b2 += y * u2
        if self.order == 1 or n == 2:
            slope = (n * b1 - s1 * b0) / (n * s2 - s1 * s1)
        else:
            det = n * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
            det1 = n * (b1 * s4 - s3 * b2) - b0 * (s1 * s4 - s3 * s2) + s2 * (s1 * b2 - b1 * s2)
            slope = det1 / det
        return slope * inv_span


@functools.lru_cache(maxsize=32)
def _fir_taps(window: int, order: int, period_s: float) -> FloatArray:
    taps = np.zeros(window)
    for i in range(window):
        probe = VelocityEstimator(window, order, max_gap_s=None)
        for k in range(window):
            probe.update(k * period_s, 1.0 if k == i else 0.0)
        taps[i] = probe.velocity
    taps.setflags(write=False)  # shared by every estimator of this window, order and period
    return taps
