"""Paddle limiter: the last check between a commanded paddle motion and the motor.

The simulator and the hardware driver both pass every paddle setpoint through `limit_step`, so
a command the motor must not follow is clamped the same way in both, and counted.

Discrete kinematics
-------------------
Each step holds the acceleration constant over the step of length dt:

    a_k = (v_k - v_{k-1}) / dt,    p_k = p_{k-1} + (v_{k-1} + v_k) / 2 * dt.

The emitted setpoints are therefore samples of a continuous motion whose acceleration is
piecewise constant and never exceeds a_max, and the step length may change from call to call.

Why no input sequence can break a limit
---------------------------------------
Let a = a_max and write v+ = max(v, 0), v- = max(-v, 0). The limiter keeps its state in

    S = { z_min <= p <= z_max,  |v| <= v_max,
          p + (v+)^2 / (2 a) <= z_max,  p - (v-)^2 / (2 a) >= z_min },

the states from which braking at a_max stops inside the stroke. S does not depend on dt.
The next velocity v' must satisfy |v' - v| <= a dt, |v'| <= v_max and (p', v') in S. Both wall
conditions are monotone in v': p' + (v'+)^2 / (2 a) grows with v' and p' - (v'-)^2 / (2 a) too,
so they read v' <= U and v' >= L, with U and L in closed form (`_wall_bound`). One-dimensional
bounds admit a common value if and only if every lower bound is below every upper bound:

* v - a dt <= U: full braking keeps (p', v') on the parabola of constant deceleration, whose
  apex p + v^2 / (2 a) is at or below z_max; if v' <= 0 then p' is below that apex too.
  By symmetry L <= v + a dt.
* -v_max <= U and L <= v_max: v' = -v_max gives p' <= p when v <= v_max, and symmetrically.
* L <= U: if p + v dt / 2 lies in the stroke, v' = 0 satisfies both walls. Otherwise, say it
  is above z_max (so v > 0): v' = 2 (z_max - p) / dt - v lands exactly on z_max moving away
  with |v'| <= v <= sqrt(2 a (z_max - p)) <= sqrt(2 a (z_max - z_min)), so it also clears
  z_min.

So from any state in S, for any dt > 0, the admissible velocities form a nonempty interval; the
limiter takes the point of it closest to the velocity the tracking law asks for, and the new
state lies in S again. By induction every emitted setpoint is inside the stroke and the velocity
limit, and every step's acceleration is within a_max, whatever the targets were: NaN, inf,
1e300, outside the stroke or missing. Floating point only adds rounding: the new position is
clamped into [z_min, z_max] (a change of an ulp) and, should rounding ever make the interval
empty, the acceleration limit wins and the position clamp absorbs the ulp.

The guarantee is about the samples (and any linear interpolation between them, as a CSP drive
does). The piecewise-quadratic motion between two samples whose velocities have opposite signs
can bulge past a wall by less than 0.05 a_max dt^2 (1 um at 1 kHz).

Tracking law
------------
The target (z_t, v_t) is the reference at the time of the setpoint being computed, i.e. one dt
after the state. Seen from a frame moving with v_t, the target sits at rest at the origin, and
the velocity that reaches it at rest in two steps is

    w = -q / dt - (v - v_t) / 2,   q = p - (z_t - v_t dt):

the error dynamics of this law are nilpotent (both eigenvalues zero), so a reference the
limits allow is tracked exactly after two steps, and a smooth one with an error of order
jerk * dt^3. Where those two steps would need more than a_max, the law instead follows the
braking envelope toward the target (the same bound as toward a wall, in the target's frame):
the axis accelerates at a_max, cruises at v_max, brakes at a_max, and the two-step law takes
over for the landing. That landing may pass the target by a_max dt^2 / 16 (1.25 um at
1 kHz) from a start at rest, and by a_max dt^2 / 2 at most: the slack is deliberate, because
forbidding any overshoot of a target that lies an ulp from a wall traps the axis bouncing
between the two for ever. Walls are never passed. Without a target velocity the target is a
point to stop at (v_t = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import enum
import math

__all__ = [
    'MAX_DT_S',
    'MIN_DT_S',
    'LimitReason',
    'LimitedSetpoint',
    'LimiterError',
    'LimiterState',
    'LimiterStats',
    'PaddleLimiter',
    'PaddleLimits',
    'UnrecoverableStateError',
    'brake_to_hold',
    'is_recoverable',
    'limit_step',
]

MIN_DT_S = 1e-9
"""Shortest step accepted [s]: anything shorter is a clock error."""
MAX_DT_S = 1e3
"""Longest step accepted [s]."""

_STATE_TOL_M = 1e-12
"""Rounding slack on the braking condition of an incoming state [m]."""
_FLAG_TOL = 1e-12
"""A bound must cut the wanted velocity by more than this [m/s] to count as a clamp."""
_SNAP_MPS = 1e-12
"""A velocity correction below this [m/s] is rounding, and is dropped (see also ulp)."""


class LimiterError(ValueError):
    """Invalid limits, time step or limiter state."""


class UnrecoverableStateError(LimiterError):
    """A state from which the paddle cannot stop inside the stroke within the limits."""


@dataclass(frozen=True)
class PaddleLimits:
    """Stroke [m], velocity limit [m/s] and acceleration limit [m/s^2] of the paddle axis."""

    z_min: float = 0.0
    z_max: float = 0.18
    v_max: float = 3.0
    a_max: float = 20.0

    def __post_init__(self) -> None:
        for name in ('z_min', 'z_max', 'v_max', 'a_max'):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise LimiterError(f'PaddleLimits.{name}={value!r} is not finite; give a number')
        if not self.z_min < self.z_max:
            raise LimiterError(
                f'PaddleLimits: z_min={self.z_min} m must be below z_max={self.z_max} m'
            )
        if self.v_max <= 0.0:
            raise LimiterError(f'PaddleLimits.v_max={self.v_max} m/s must be positive')
        if self.a_max <= 0.0:
            raise LimiterError(f'PaddleLimits.a_max={self.a_max} m/s^2 must be positive')


@dataclass(frozen=True)
class LimiterState:
    """The last emitted setpoint: paddle position [m] and velocity [m/s]."""

    position: float
    velocity: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position) and math.isfinite(self.velocity)):
            raise LimiterError(
                f'LimiterState({self.position!r}, {self.velocity!r}) is not finite; start the '
                'limiter from the measured paddle position at rest'
            )


class LimitReason(enum.Flag):
    """Why an emitted setpoint differs from the commanded one."""

    NONE = 0
    POSITION = enum.auto()
    """The target was outside the stroke, or the braking envelope toward a wall cut in."""
    VELOCITY = enum.auto()
    """The velocity limit cut in (or the target velocity exceeded it)."""
    ACCELERATION = enum.auto()
    """The acceleration limit cut in."""
    NON_FINITE = enum.auto()
    """The target was NaN or infinite: braking to hold."""
    STALE = enum.auto()
    """No target (stale command stream): braking to hold."""


_SINGLE_REASONS = (
    LimitReason.POSITION,
    LimitReason.VELOCITY,
    LimitReason.ACCELERATION,
    LimitReason.NON_FINITE,
    LimitReason.STALE,
)


@dataclass(frozen=True)
class LimitedSetpoint:
    """A setpoint within the limits: position [m], velocity [m/s], step acceleration [m/s^2]."""

    position: float
    velocity: float
    acceleration: float
    reason: LimitReason = LimitReason.NONE

    @property
    def clamped(self) -> bool:
        """Return whether the limiter changed or replaced the command."""
        return bool(self.reason)

    @property
    def state(self) -> LimiterState:
        """Return the limiter state to pass to the next step."""
        return LimiterState(self.position, self.velocity)


def is_recoverable(limits: PaddleLimits, state: LimiterState) -> bool:
    """Return whether braking at a_max from the state stops inside the stroke."""
    p, v = state.position, state.velocity
    two_a = 2.0 * limits.a_max
    return (
        limits.z_min <= p <= limits.z_max
        and abs(v) <= limits.v_max
        and p + max(v, 0.0) ** 2 / two_a <= limits.z_max + _STATE_TOL_M
        and p - max(-v, 0.0) ** 2 / two_a >= limits.z_min - _STATE_TOL_M
    )


def _wall_bound(room: float, a_max: float, dt: float) -> float:
    """Return the largest v' with v' dt / 2 + (v'+)^2 / (2 a_max) <= room [m/s].

    room is the distance left to the wall after coasting half a step at the current velocity,
    room = z_wall - p - v dt / 2 (it may be negative).
    """
    if room <= 0.0:
        return 2.0 * room / dt
    half_adt = 0.5 * a_max * dt
    # The positive root of v'^2 + a dt v' - 2 a room = 0, in the form without cancellation.
    return 2.0 * a_max * room / (half_adt + math.sqrt(half_adt * half_adt + 2.0 * a_max * room))


def _tracking_velocity(
    p: float, v: float, z_t: float, v_t: float, a_max: float, dt: float
) -> float:
    """Return the velocity [m/s] that reaches the moving target at rest in two steps.

    Where that needs more than a_max, approach along the braking envelope toward the target
    instead, so a distant target is approached at a_max and v_max (see the module doc).
    """
    q = p - (z_t - v_t * dt)
    w = v - v_t
    w_des = -q / dt - 0.5 * w
    dv = a_max * dt
    if abs(w_des - w) <= dv and abs(w_des) <= dv:
        # A correction that moves the position by less than rounding can resolve is dropped:
        # otherwise the velocity chatters (or halves forever) around a reached target.
        if abs(w_des) < _SNAP_MPS or (abs(w_des) + abs(w)) * dt <= 4.0 * math.ulp(
            abs(p) + abs(z_t)
        ):
            return v_t
        return v_t + w_des
    if q < 0.0:
        w_des = min(w_des, _wall_bound(-q - 0.5 * w * dt, a_max, dt))
    elif q > 0.0:
        w_des = max(w_des, -_wall_bound(q + 0.5 * w * dt, a_max, dt))
    return v_t + w_des


def _check_dt(dt: float) -> None:
    if not (math.isfinite(dt) and MIN_DT_S <= dt <= MAX_DT_S):
        raise LimiterError(
            f'time step dt={dt!r} s is outside [{MIN_DT_S}, {MAX_DT_S}] s; pass the time '
            'since the previous setpoint'
        )


def limit_step(
    limits: PaddleLimits,
    state: LimiterState,
    target_position: float | None,
    dt: float,
    target_velocity: float | None = None,
) -> LimitedSetpoint:
    """Return the next setpoint toward the target that keeps every limit [m, m/s, m/s^2].

    Args:
        limits: the paddle limits.
        state: the previous setpoint (see `LimitedSetpoint.state`); it must be recoverable.
        target_position: the reference position [m] one dt after the state; None when the
            command stream is stale, which brakes at a_max to a hold.
        dt: the time [s] from the state to the new setpoint.
        target_velocity: the reference velocity [m/s] at the same time; None means the target
            is a point to stop at.

    Raises:
        LimiterError: dt is not finite or outside [MIN_DT_S, MAX_DT_S].
        UnrecoverableStateError: the state cannot stop inside the stroke (see module doc).

    """
    _check_dt(dt)
    if not is_recoverable(limits, state):
        raise UnrecoverableStateError(
            f'limiter state p={state.position} m, v={state.velocity} m/s cannot stop inside '
            f'[{limits.z_min}, {limits.z_max}] m with |v| <= {limits.v_max} m/s and '
            f'|a| <= {limits.a_max} m/s^2; start from the measured position at rest'
        )
    p, v = state.position, state.velocity
    a_max, v_max = limits.a_max, limits.v_max

    reason = LimitReason.NONE
    commanded = True
    if target_position is None:
        v_want, reason, commanded = 0.0, LimitReason.STALE, False
    elif not math.isfinite(target_position) or (
        target_velocity is not None and not math.isfinite(target_velocity)
    ):
        v_want, reason, commanded = 0.0, LimitReason.NON_FINITE, False
    else:
        z_t = target_position
        v_t = 0.0 if target_velocity is None else target_velocity
        if z_t > limits.z_max or z_t < limits.z_min:
            z_t = min(max(z_t, limits.z_min), limits.z_max)
            v_t = 0.0
            reason |= LimitReason.POSITION
        if abs(v_t) > v_max:
            v_t = math.copysign(v_max, v_t)
            reason |= LimitReason.VELOCITY
        v_want = _tracking_velocity(p, v, z_t, v_t, a_max, dt)

    dv = a_max * dt
    wall_hi = _wall_bound(limits.z_max - p - 0.5 * v * dt, a_max, dt)
    wall_lo = -_wall_bound(p - limits.z_min + 0.5 * v * dt, a_max, dt)
    acc_hi = min(v + dv, v_max)
    acc_lo = max(v - dv, -v_max)
    upper = min(acc_hi, wall_hi)
    lower = max(acc_lo, wall_lo)

    if v_want > upper:
        v_new = upper
        if commanded and v_want > upper + _FLAG_TOL:
            reason |= _binding(upper, v + dv, v_max, wall_hi)
    elif v_want < lower:
        v_new = lower
        if commanded and v_want < lower - _FLAG_TOL:
            reason |= _binding(lower, v - dv, -v_max, wall_lo)
    else:
        v_new = v_want
    if lower > upper:
        # Only rounding gets here (the module doc shows the interval is never empty): keep
        # the velocity and acceleration limits; the position clamp below takes the ulp.
        v_new = min(max(v_new, acc_lo), acc_hi)

    p_new = min(max(p + 0.5 * (v + v_new) * dt, limits.z_min), limits.z_max)
    return LimitedSetpoint(p_new, v_new, (v_new - v) / dt, reason)


def _binding(bound: float, accel: float, velocity: float, wall: float) -> LimitReason:
    """Return the reasons whose bound is the active one."""
    reason = LimitReason.NONE
    if bound == accel:
        reason |= LimitReason.ACCELERATION
    if bound == velocity:
        reason |= LimitReason.VELOCITY
    if bound == wall:
        reason |= LimitReason.POSITION
    return reason


def brake_to_hold(limits: PaddleLimits, state: LimiterState, dt: float) -> LimitedSetpoint:
    """Return the next setpoint of the watchdog profile: brake at a_max, then hold still."""
    return limit_step(limits, state, None, dt)


@dataclass
class LimiterStats:
    """Counts of limiter cycles, of clamped ones and of each reason, for reporting."""

    cycles: int = 0
    clamped: int = 0
    by_reason: dict[LimitReason, int] = field(
        default_factory=lambda: dict.fromkeys(_SINGLE_REASONS, 0)
    )

    def add(self, setpoint: LimitedSetpoint) -> None:
        """Count one emitted setpoint."""
        self.cycles += 1
        if not setpoint.reason:
            return
        self.clamped += 1
        for reason in _SINGLE_REASONS:
            if setpoint.reason & reason:
                self.by_reason[reason] = self.by_reason.get(reason, 0) + 1

    def count(self, reason: LimitReason) -> int:
        """Return how many cycles had the given single reason."""
        return self.by_reason.get(reason, 0)

    def as_dict(self) -> dict[str, int]:
        """Return the counts keyed by lower-case names (for diagnostics and logs)."""
        counts = {'cycles': self.cycles, 'clamped': self.clamped}
        for reason in _SINGLE_REASONS:
            counts[str(reason.name).lower()] = self.count(reason)
        return counts

    def summary(self) -> str:
        """Return a one-line human-readable summary."""
        parts = [
            f'{str(reason.name).lower()} {self.count(reason)}'
            for reason in _SINGLE_REASONS
            if self.count(reason)
        ]
        detail = f' ({", ".join(parts)})' if parts else ''
        return f'{self.cycles} cycles, {self.clamped} clamped{detail}'


class PaddleLimiter:
    """Stateful wrapper of `limit_step` that keeps the last setpoint and the statistics."""

    def __init__(self, limits: PaddleLimits, initial: LimiterState) -> None:
        if not is_recoverable(limits, initial):
            raise UnrecoverableStateError(
                f'initial state p={initial.position} m, v={initial.velocity} m/s cannot stop '
                f'inside [{limits.z_min}, {limits.z_max}] m; start from the measured position '
                'at rest'
            )
        self.limits = limits
        self.state = initial
        self.stats = LimiterStats()

    def step(
        self,
        target_position: float | None,
        dt: float,
        target_velocity: float | None = None,
    ) -> LimitedSetpoint:
        """Return the next limited setpoint and make it the state (see `limit_step`)."""
        setpoint = limit_step(self.limits, self.state, target_position, dt, target_velocity)
        self.state = setpoint.state
        self.stats.add(setpoint)
        return setpoint

    def reset(self, state: LimiterState) -> None:
        """Restart from a state (e.g. the measured position at rest); keep the statistics."""
        if not is_recoverable(self.limits, state):
            raise UnrecoverableStateError(
                f'state p={state.position} m, v={state.velocity} m/s cannot stop inside '
                f'[{self.limits.z_min}, {self.limits.z_max}] m; reset to a position at rest'
            )
        self.state = state
