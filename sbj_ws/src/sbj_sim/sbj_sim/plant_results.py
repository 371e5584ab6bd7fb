"""What the simulated plant reports: sensor samples, the steps of a span, and running totals.

Values only: read-only numpy arrays in frozen dataclasses, so a block handed to a controller or
a study cannot be changed under the plant. Shapes: n physics steps, m sensor samples.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
import dataclasses
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sbj_model.limits import LimitReason
from sbj_model.model import STATE_SIZE

from sbj_sim.ball import BallEvent, ImpactEvent

__all__ = [
    'LIMIT_REASONS',
    'AppliedPush',
    'Measurement',
    'Measurements',
    'PlantSummary',
    'SampleBlock',
    'empty_measurements',
    'reason_counts',
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Single limiter reasons in reporting order (LimitReason is a Flag; a step may carry several).
LIMIT_REASONS: tuple[LimitReason, ...] = (
    LimitReason.POSITION,
    LimitReason.VELOCITY,
    LimitReason.ACCELERATION,
    LimitReason.NON_FINITE,
    LimitReason.STALE,
)


class Measurement(NamedTuple):
    """One sensor sample: time [s], angle [rad], rate [rad/s], paddle [m], paddle speed [m/s]."""

    t: float
    phi: float
    phi_dot: float
    z_p: float
    z_p_dot: float


def _frozen(*arrays: np.ndarray) -> None:
    for array in arrays:
        array.setflags(write=False)


@dataclasses.dataclass(frozen=True, eq=False)
class Measurements:
    """Sensor samples of a span: measured values and the true state at the same instants.

    Attributes:
        t: sample times [s], shape [m].
        phi, phi_dot: encoder angle [rad] and its estimated rate [rad/s].
        z_p, z_p_dot: motor encoder position [m] and its estimated speed [m/s].
        true_states: the true state s at the sample times, shape [m, 4].

    """

    t: FloatArray
    phi: FloatArray
    phi_dot: FloatArray
    z_p: FloatArray
    z_p_dot: FloatArray
    true_states: FloatArray

    def __post_init__(self) -> None:
        _frozen(self.t, self.phi, self.phi_dot, self.z_p, self.z_p_dot, self.true_states)

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.t.size)

    def __iter__(self) -> Iterator[Measurement]:
        """Yield the samples as Measurement tuples."""
        for row in zip(self.t.tolist(), self.phi.tolist(), self.phi_dot.tolist(),
                       self.z_p.tolist(), self.z_p_dot.tolist(), strict=True):
            yield Measurement(*row)

    @classmethod
    def concatenate(cls, parts: Sequence[Measurements]) -> Measurements:
        """Return the samples of consecutive spans as one."""
        if not parts:
            return empty_measurements()
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts])
                     for f in dataclasses.fields(cls)))


def empty_measurements() -> Measurements:
    """Return the samples of a span without any."""
    empty = np.zeros(0)
    return Measurements(empty, empty.copy(), empty.copy(), empty.copy(), empty.copy(),
                        np.zeros((0, STATE_SIZE)))


@dataclasses.dataclass(frozen=True)
class AppliedPush:
    """A push applied at a step boundary: time [s] and the changes of phi [rad], phi' [rad/s]."""

    t: float
    delta_phi: float
    delta_phi_dot: float


def reason_counts(reasons: ArrayLike) -> dict[str, int]:
    """Return how many steps carried each single LimitReason (lower-case names)."""
    values = np.asarray(reasons, dtype=np.int64)
    return {str(r.name).lower(): int(np.count_nonzero(values & r.value))
            for r in LIMIT_REASONS}


@dataclasses.dataclass(frozen=True, eq=False)
class SampleBlock:
    """What the plant did over a span of physics steps.

    Attributes:
        t: end time of every step [s], shape [n].
        states: true state at those times, shape [n, 4] (paddle: the limiter's setpoint, or
            the servo's position with a ServoModel).
        setpoints: limited setpoints (position [m], velocity [m/s], step acceleration
            [m/s^2]), shape [n, 3].
        torque: pivot torque over every step [N m] (the torque noise; zeros without it),
            shape [n].
        reasons: LimitReason value of every step's setpoint (0: not clamped), shape [n].
        servo_reasons: LimitReason value of the servo's limiter (zeros without a servo).
        measurements: the sensor samples taken in the span.
        ball_events: impacts and drops in the span, in order.
        pushes: pushes applied in the span (at its start or inside it).

    """

    t: FloatArray
    states: FloatArray
    setpoints: FloatArray
    torque: FloatArray
    reasons: IntArray
    servo_reasons: IntArray
    measurements: Measurements
    ball_events: tuple[BallEvent, ...]
    pushes: tuple[AppliedPush, ...]

    def __post_init__(self) -> None:
        _frozen(self.t, self.states, self.setpoints, self.torque, self.reasons,
                self.servo_reasons)

    @property
    def n_steps(self) -> int:
        """Return the number of physics steps."""
        return int(self.t.size)

    @property
    def clamps(self) -> dict[str, int]:
        """Return the command limiter's clamps in the span by reason."""
        return reason_counts(self.reasons)

    @property
    def servo_clamps(self) -> dict[str, int]:
        """Return the servo limiter's clamps in the span by reason."""
        return reason_counts(self.servo_reasons)

    @property
    def impacts(self) -> tuple[ImpactEvent, ...]:
        """Return the ball impacts in the span."""
        return tuple(e for e in self.ball_events if isinstance(e, ImpactEvent))

    @classmethod
    def concatenate(cls, blocks: Sequence[SampleBlock]) -> SampleBlock:
        """Return consecutive blocks as one."""
        def cat(name: str, width: int | None, dtype: type) -> Any:
            parts = [getattr(b, name) for b in blocks]
            if parts:
                return np.concatenate(parts)
            return np.zeros((0,) if width is None else (0, width), dtype=dtype)

        return cls(cat('t', None, float), cat('states', STATE_SIZE, float),
                   cat('setpoints', 3, float), cat('torque', None, float),
                   cat('reasons', None, np.int64), cat('servo_reasons', None, np.int64),
                   Measurements.concatenate([b.measurements for b in blocks]),
                   tuple(e for b in blocks for e in b.ball_events),
                   tuple(p for b in blocks for p in b.pushes))


@dataclasses.dataclass(frozen=True)
class PlantSummary:
    """Running totals since the plant was made.

    Attributes:
        t: plant time [s].
        steps: physics steps taken.
        clamps: the command limiter's LimiterStats.as_dict(): cycles, clamped, and per reason.
        servo_clamps: the same for the servo's limiter (empty without a servo).
        pushes: pushes applied.
        ball_impacts, ball_drops: ball events (all balls launched).

    """

    t: float
    steps: int
    clamps: dict[str, int]
    servo_clamps: dict[str, int]
    pushes: int
    ball_impacts: int
    ball_drops: int
