"""The emulator's physics interface: what the emulated axis drives and the encoder reads.

A `World` advances in periods of the SYNC: the drive emulator hands it the paddle state the axis
reached at the end of each period (the motion between is of constant acceleration), and the
encoder reads the pendulum angle from it. `PlantWorld` (emulator/plant_world.py) couples the
sbj_sim plant; `ClampedWorld` holds the pendulum still, for tests of the axis alone.

`EmulatedAxis` is the drive's motor: a first-order lag on the CSP demand (the servo) and the
motor's stroke, velocity and acceleration limits (a `sbj_model.limits` limiter, so the motion it
hands the world is one the plant can follow exactly). The motor needs headroom above the
limits of the demand: a demand at the acceleration limit (the limiter's bang-bang, the
planner's strikes) leaves a motor with the same limit no way to recover any lag, and it falls
behind by millimetres. The emulator's default is 5 times the demand's 20 m/s^2, a linear
motor's usual peak force over a light slider: a master stall beyond the drive's bridging makes
the demand stop dead, and the motor then overshoots by v^2 / (2 a): 4 mm at 0.9 m/s, where
1.5 times (30 m/s^2) overshot by 13 mm, out of the 10 mm following-error window.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math
from typing import Protocol

from sbj_model.limits import (
    LimiterState,
    PaddleLimits,
    UnrecoverableStateError,
    limit_step,
)

from sbj_driver.errors import DriverConfigError

__all__ = ['BallSnapshot', 'ClampedWorld', 'EmulatedAxis', 'World']


@dataclasses.dataclass(frozen=True)
class BallSnapshot:
    """The emulated ball: time [s, world clock], position and velocity [m, m/s], phase, impacts."""

    t: float
    x: float
    y: float
    vx: float
    vy: float
    phase: int
    impacts: int


class World(Protocol):
    """The emulated pendulum and paddle, advanced period by period."""

    @property
    def t(self) -> float:
        """Return the world time [s]."""

    def pendulum_angle(self, after_s: float = 0.0) -> float:
        """Return the pendulum angle after_s [s] after now (within a period) [rad]."""

    def advance(self, motion: Sequence[tuple[float, float]]) -> None:
        """Advance one period per entry; entry i is the paddle (z [m], z' [m/s]) at its end."""

    def ball(self) -> BallSnapshot | None:
        """Return the ball now, or None without one."""


class ClampedWorld:
    """A world whose pendulum is clamped at a fixed angle (a bench test of the axis alone)."""

    def __init__(self, dt: float, angle_rad: float = 0.0, t0: float = 0.0) -> None:
        self.dt = dt
        self.angle_rad = angle_rad
        self._t = t0
        self.paddle = (math.nan, math.nan)

    @property
    def t(self) -> float:
        """Return the world time [s]."""
        return self._t

    def pendulum_angle(self, after_s: float = 0.0) -> float:
        """Return the clamped angle [rad]."""
        return self.angle_rad

    def advance(self, motion: Sequence[tuple[float, float]]) -> None:
        """Advance the clock; remember the paddle's last state."""
        if motion:
            self._t += len(motion) * self.dt
            self.paddle = motion[-1]

    def ball(self) -> BallSnapshot | None:
        """Return None: no ball."""
        return None


class EmulatedAxis:
    """The paddle motor under CSP: first-order servo lag, stroke, speed and acceleration limits.

    Args:
        limits: the motor's stroke [m], velocity [m/s] and acceleration [m/s^2] limits.
        dt: the period [s].
        servo_lag_s: time constant of the lag between the demand and the motion [s]; 0 follows
            the demand within the limits only.
        position_m: where the paddle starts (at rest).

    """

    def __init__(self, limits: PaddleLimits, dt: float, servo_lag_s: float,
                 position_m: float) -> None:
        if not (math.isfinite(servo_lag_s) and servo_lag_s >= 0.0):
            raise DriverConfigError(f'servo_lag_s={servo_lag_s} must be finite and >= 0')
        self.limits = limits
        self.dt = dt
        self._alpha = 1.0 - math.exp(-dt / servo_lag_s) if servo_lag_s > 0.0 else 1.0
        self.z = min(max(position_m, limits.z_min), limits.z_max)
        self.v = 0.0
        self._reference = self.z
        self._mean_velocity = 0.0
        self._brake_limits: dict[float, PaddleLimits] = {}

    def reset_reference(self) -> None:
        """Start the servo's reference at the actual position (on enabling)."""
        self._reference = self.z
        self._mean_velocity = 0.0

    def follow(self, demand_m: float) -> tuple[float, float]:
        """Move one period toward the demand at the period's end; return (z, z').

        The demand comes as positions only; its velocity at the period's end is extrapolated
        from the mean velocities of the last two periods (exact for constant acceleration).
        """
        previous = self._reference
        reference = previous + self._alpha * (demand_m - previous)
        if abs(demand_m - reference) < 1e-9:
            reference = demand_m  # no endless exponential tail: the servo settles
        self._reference = reference
        mean = (reference - previous) / self.dt
        velocity = 1.5 * mean - 0.5 * self._mean_velocity
        self._mean_velocity = mean
        step = limit_step(self.limits, LimiterState(self.z, self.v), reference, self.dt,
                          velocity)
        self.z, self.v = step.position, step.velocity
        return self.z, self.v

    def brake(self, deceleration: float) -> tuple[float, float]:
        """Brake one period at the deceleration [m/s^2] (at most the motor's); return (z, z')."""
        a = min(deceleration, self.limits.a_max) if deceleration > 0.0 else self.limits.a_max
        limits = self._brake_limits.get(a)
        if limits is None:
            limits = dataclasses.replace(self.limits, a_max=a)
            self._brake_limits[a] = limits
        state = LimiterState(self.z, self.v)
        try:
            step = limit_step(limits, state, None, self.dt)
        except UnrecoverableStateError:
            # The ramp cannot stop inside the stroke from here: the motor's full braking can.
            step = limit_step(self.limits, state, None, self.dt)
        self.z, self.v = step.position, step.velocity
        self._reference = self.z
        self._mean_velocity = 0.0
        return self.z, self.v
