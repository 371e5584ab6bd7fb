"""Paddle trajectories: interpolation of the commander's points, and their composition.

A `PaddleTrajectory` is one joint of a trajectory_msgs/JointTrajectory: an absolute start time
and points at relative times with position, velocity and (optionally) acceleration. Between two
points it is the quintic Hermite polynomial that matches position, velocity and acceleration at
both ends (C2, exact at the points), or, without accelerations, the cubic Hermite polynomial that
matches position and velocity (C1; its acceleration is piecewise linear and jumps at the points).

Coverage is the closed interval [begin_time_s, end_time_s] from the first to the last point.
Outside it `PaddleTrajectory.sample` returns None: for the driver's watchdog "no valid trajectory
covering now" is a normal state to handle (brake to hold), and the Optional return makes the
type checker insist on the check. `sample_many`, an offline tool, raises `NotCoveredError`
instead, because asking it outside the coverage is a bug.

Successive trajectories compose in a `TrajectoryBuffer`: accepting one that begins at time b
replaces whatever was queued from b on, and before b the older trajectory keeps running. The
commander sends each transition or strike ahead of time, beginning where the previous one
is at that instant; the buffer does not smooth a mismatch (the limiter catches a jump).

Times are seconds on the caller's clock; positions in metres along the motor axis.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

__all__ = [
    'NotCoveredError',
    'PaddleSetpoint',
    'PaddleTrajectory',
    'TrajectoryBuffer',
    'TrajectoryError',
    'TrajectoryRejectedError',
]

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike


class TrajectoryError(ValueError):
    """An invalid paddle trajectory."""


class NotCoveredError(TrajectoryError):
    """A time outside the trajectory's coverage."""


class TrajectoryRejectedError(TrajectoryError):
    """A trajectory the buffer cannot accept (it begins before now)."""


class PaddleSetpoint(NamedTuple):
    """Paddle position [m], velocity [m/s] and acceleration [m/s^2] at one instant."""

    position: float
    velocity: float
    acceleration: float


def _as_vector(name: str, values: ArrayLike) -> FloatArray:
    try:
        array = np.array(values, dtype=np.float64)  # a copy: the caller keeps its own
    except (TypeError, ValueError) as err:
        raise TrajectoryError(f'{name} must be a sequence of numbers: {err}') from err
    if array.ndim != 1:
        raise TrajectoryError(f'{name} must be one-dimensional, got shape {array.shape}')
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise TrajectoryError(
            f'{name}[{bad[0]}] = {array[bad[0]]} is not finite; every point needs finite values'
        )
    array.flags.writeable = False
    return array


def _segment_coefficients(
    t: FloatArray, z: FloatArray, v: FloatArray, a: FloatArray | None
) -> FloatArray:
    """Return (n - 1, 6) polynomial coefficients in s = (t - t_i) / h_i on [0, 1]."""
    h = np.diff(t)
    p0, p1 = z[:-1], z[1:]
    v0, v1 = v[:-1] * h, v[1:] * h
    dp = p1 - p0
    c = np.zeros((h.size, 6))
    c[:, 0] = p0
    c[:, 1] = v0
    if a is None:
        c[:, 2] = 3.0 * dp - 2.0 * v0 - v1
        c[:, 3] = -2.0 * dp + v0 + v1
    else:
        a0, a1 = a[:-1] * h * h, a[1:] * h * h
        c[:, 2] = 0.5 * a0
        c[:, 3] = 10.0 * dp - 6.0 * v0 - 4.0 * v1 - 1.5 * a0 + 0.5 * a1
        c[:, 4] = -15.0 * dp + 8.0 * v0 + 7.0 * v1 + 1.5 * a0 - a1
        c[:, 5] = 6.0 * dp - 3.0 * (v0 + v1) - 0.5 * (a0 - a1)
    return c


@dataclass(frozen=True, eq=False)
class PaddleTrajectory:
    """A paddle trajectory: absolute start [s], point times from start [s], z [m], z' [m/s].

    accelerations [m/s^2] are optional: with them the interpolation is quintic, without cubic.
    The arrays are copied and made read-only.
    """

    start_time_s: float
    t: FloatArray
    positions: FloatArray
    velocities: FloatArray
    accelerations: FloatArray | None = None
    _coeffs: FloatArray = field(init=False, repr=False)
    _abs_t: FloatArray = field(init=False, repr=False)
    _inv_h: FloatArray = field(init=False, repr=False)
    _knots: list[float] = field(init=False, repr=False)
    _rows: list[tuple[float, ...]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        try:
            start = float(self.start_time_s)
        except (TypeError, ValueError) as err:
            raise TrajectoryError(f'start_time_s={self.start_time_s!r} is not a number') from err
        if not np.isfinite(start):
            raise TrajectoryError(f'start_time_s={self.start_time_s!r} is not finite')
        t = _as_vector('t', self.t)
        z = _as_vector('positions', self.positions)
        v = _as_vector('velocities', self.velocities)
        a = None if self.accelerations is None else _as_vector('accelerations', self.accelerations)
        if t.size < 2:
            raise TrajectoryError(f'a trajectory needs at least 2 points, got {t.size}')
        for name, array in (('positions', z), ('velocities', v), ('accelerations', a)):
            if array is not None and array.size != t.size:
                raise TrajectoryError(
                    f'{name} has {array.size} values for {t.size} times; give one per point'
                )
        if t[0] < 0.0:
            raise TrajectoryError(f't[0] = {t[0]} s is negative; times are from start_time_s')
        steps = np.diff(t)
        bad = np.flatnonzero(steps <= 0.0)
        if bad.size:
            i = int(bad[0]) + 1
            raise TrajectoryError(
                f't[{i}] = {t[i]} s is not after t[{i - 1}] = {t[i - 1]} s; point times must '
                'increase strictly'
            )
        coeffs = _segment_coefficients(t, z, v, a)
        coeffs.flags.writeable = False
        set_ = object.__setattr__
        set_(self, 'start_time_s', start)
        set_(self, 't', t)
        set_(self, 'positions', z)
        set_(self, 'velocities', v)
        set_(self, 'accelerations', a)
        set_(self, '_coeffs', coeffs)
        abs_t = t + start
        inv_h = 1.0 / steps
        abs_t.flags.writeable = False
        inv_h.flags.writeable = False
        set_(self, '_abs_t', abs_t)
        set_(self, '_inv_h', inv_h)
        # Plain Python floats for the scalar path: bisect and float arithmetic take 0.9 us a
        # sample, np.searchsorted and numpy scalars 3.4 us (docs/benchmarks.md).
        set_(self, '_knots', abs_t.tolist())
        rows = np.column_stack([abs_t[:-1], inv_h, coeffs])
        set_(self, '_rows', [tuple(row) for row in rows.tolist()])

    @property
    def quintic(self) -> bool:
        """Return whether the interpolation is quintic (accelerations given)."""
        return self.accelerations is not None

    @property
    def begin_time_s(self) -> float:
        """Return the absolute time [s] of the first point."""
        return self._knots[0]

    @property
    def end_time_s(self) -> float:
        """Return the absolute time [s] of the last point."""
        return self._knots[-1]

    def covers(self, t_abs: float) -> bool:
        """Return whether the absolute time [s] lies within [begin_time_s, end_time_s]."""
        return self._knots[0] <= t_abs <= self._knots[-1]

    def sample(self, t_abs: float) -> PaddleSetpoint | None:
        """Return the setpoint at the absolute time [s], or None outside the coverage."""
        knots = self._knots
        if not knots[0] <= t_abs <= knots[-1]:  # also rejects NaN
            return None
        i = min(bisect_right(knots, t_abs) - 1, len(self._rows) - 1)
        t0, inv_h, c0, c1, c2, c3, c4, c5 = self._rows[i]
        s = (t_abs - t0) * inv_h
        z = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        dz = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))
        ddz = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))
        return PaddleSetpoint(z, dz * inv_h, ddz * inv_h * inv_h)

    def sample_many(self, times: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return positions [m], velocities [m/s], accelerations [m/s^2] at absolute times [s].

        Raises:
            NotCoveredError: a time is outside [begin_time_s, end_time_s] or not finite.

        """
        tq = np.asarray(times, dtype=np.float64)
        inside = (tq >= self.begin_time_s) & (tq <= self.end_time_s)  # False for NaN
        if not np.all(inside):
            first = int(np.flatnonzero(~inside.ravel())[0])
            raise NotCoveredError(
                f'time {tq.ravel()[first]} s (index {first}) is outside '
                f'[{self.begin_time_s}, {self.end_time_s}] s; sample inside the coverage'
            )
        # The same arithmetic as `sample`, element by element, so both give the same numbers.
        knots = self._abs_t
        i = np.clip(np.searchsorted(knots, tq, side='right') - 1, 0, knots.size - 2)
        inv_h = self._inv_h[i]
        s = (tq - knots[i]) * inv_h
        c = self._coeffs[i]
        c0, c1, c2, c3, c4, c5 = (c[..., k] for k in range(6))
        z = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        dz = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))
        ddz = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))
        return z, dz * inv_h, ddz * inv_h * inv_h

    @classmethod
    def from_points(
        cls,
        start_time_s: float,
        t: Sequence[float],
        positions: Sequence[float],
        velocities: Sequence[float],
        accelerations: Sequence[float] | None = None,
    ) -> PaddleTrajectory:
        """Return a trajectory from plain sequences (as read from a JointTrajectory)."""
        return cls(
            start_time_s,
            np.asarray(t, dtype=np.float64),
            np.asarray(positions, dtype=np.float64),
            np.asarray(velocities, dtype=np.float64),
            None if accelerations is None else np.asarray(accelerations, dtype=np.float64),
        )

    def from_time(self, now: float) -> PaddleTrajectory:
        """Return the part of the trajectory from now on [s] (cubic): a late arrival obeyed.

        Raises:
            TrajectoryError: it ended before now, or ends now.

        """
        setpoint = self.sample(now)
        if setpoint is None:
            raise TrajectoryError(f'it ended {now - self.end_time_s:.4f} s before it arrived')
        rel = now - self.start_time_s
        keep = [i for i, t in enumerate(self.t.tolist()) if t > rel + 1e-9]
        if not keep:
            raise TrajectoryError('it ends now')
        return PaddleTrajectory.from_points(
            now, [0.0, *(float(self.t[i]) - rel for i in keep)],
            [setpoint.position, *(float(self.positions[i]) for i in keep)],
            [setpoint.velocity, *(float(self.velocities[i]) for i in keep)])


@dataclass(frozen=True)
class _Piece:
    trajectory: PaddleTrajectory
    valid_from_s: float


class TrajectoryBuffer:
    """The active paddle trajectory and the ones queued after it.

    The buffer is a timeline of pieces: piece k is served by its trajectory from its begin time
    up to the begin time of piece k + 1 (the last piece up to its own end). Accepting a
    trajectory that begins at b drops every piece that begins at or after b and cuts the rest
    at b, so a new trajectory always wins from its first point on and the older one runs
    until then. Where the serving trajectory has ended before the next begins, there is no
    setpoint (a gap): `sample` returns None and the watchdog brakes.
    """

    def __init__(self) -> None:
        self._pieces: list[_Piece] = []

    def __len__(self) -> int:
        """Return the number of pieces held (the served one and those queued)."""
        return len(self._pieces)

    def accept(self, trajectory: PaddleTrajectory, now_s: float) -> None:
        """Queue a trajectory that begins at or after now [s]; it replaces the timeline from then.

        Raises:
            TrajectoryRejectedError: the trajectory begins before now.

        """
        begin = trajectory.begin_time_s
        if not begin >= now_s:
            raise TrajectoryRejectedError(
                f'trajectory begins at {begin} s, {now_s - begin:.6f} s before now ({now_s} s); '
                'the commander must publish a trajectory before its first point is due'
            )
        pieces = [p for p in self._pieces if p.valid_from_s < begin]
        pieces.append(_Piece(trajectory, begin))
        # Pieces wholly in the past go: the one serving now is the last to have begun.
        serving = [i for i, p in enumerate(pieces) if p.valid_from_s <= now_s]
        self._pieces = pieces[serving[-1] :] if serving else pieces

    def clear(self) -> None:
        """Drop every trajectory (e.g. when the drive is disabled)."""
        self._pieces = []

    def _serving(self, t_abs: float) -> PaddleTrajectory | None:
        for piece in reversed(self._pieces):
            if piece.valid_from_s <= t_abs:
                return piece.trajectory
        return None

    def sample(self, t_abs: float) -> PaddleSetpoint | None:
        """Return the setpoint at the absolute time [s], or None where no trajectory covers it."""
        trajectory = self._serving(t_abs)
        return None if trajectory is None else trajectory.sample(t_abs)

    def sample_many(self, times: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return positions [m], velocities [m/s], accelerations [m/s^2] at absolute times [s].

        The vector form of `sample` (equal to it to rounding): NaN where no trajectory covers
        a time, as None there; an offline tool, for the simulator's chunks of steps.
        """
        tq = np.asarray(times, dtype=np.float64)
        z, dz, ddz = (np.full(tq.shape, np.nan) for _ in range(3))
        pieces = self._pieces
        for j, piece in enumerate(pieces):
            until = pieces[j + 1].valid_from_s if j + 1 < len(pieces) else math.inf
            trajectory = piece.trajectory
            # False for NaN: an unknown time has no setpoint.
            served = (tq >= piece.valid_from_s) & (tq < until) & (tq <= trajectory.end_time_s)
            if served.any():
                z[served], dz[served], ddz[served] = trajectory.sample_many(tq[served])
        return z, dz, ddz

    def covers(self, t_abs: float) -> bool:
        """Return whether a trajectory provides a setpoint at the absolute time [s]."""
        trajectory = self._serving(t_abs)
        return trajectory is not None and trajectory.covers(t_abs)

    @property
    def end_time_s(self) -> float | None:
        """Return the end [s] of the last queued trajectory, or None when empty."""
        return self._pieces[-1].trajectory.end_time_s if self._pieces else None
