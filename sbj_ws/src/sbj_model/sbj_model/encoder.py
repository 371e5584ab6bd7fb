"""Encoder quantisation and velocity estimation, shared by the simulator and the driver.

The simulator turns the true pendulum angle and paddle position into counts with these models;
the driver turns the counts it reads back into angles and positions with the same ones, and
both estimate velocities with the same `VelocityEstimator`, so a simulated joint state is made
the way a measured one is.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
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
        self._t.append(t)
        self._x.append(x)
        self._velocity = self._fit()
        return self._velocity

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
