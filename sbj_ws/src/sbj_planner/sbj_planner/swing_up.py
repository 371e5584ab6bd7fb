"""Swing-up with the paddle alone: from near rest to the juggling amplitude (pure, no ROS).

The paper's Section V.D found its juggling feedback unable to swing the pendulum up with the
paddle; it used the pivot motors. This module pumps with the paddle (the linear motor moving
the 1 kg slider along the pendulum) and hands over to table juggling at a peak.

Physics. The slider's COM sits at P + (z0 + z_p) n, and n points up towards the pivot, so a
larger z_p shortens the pendulum. Three effects add with the same phase: shortening near the
bottom (where phi' is largest) and lengthening near the extremes raises the energy as a child
on a swing does; the slider's reaction force -m3 u n has a lever l1 sin((1 - c) phi) about the
pivot, so u > 0 stiffens the pendulum by about m3 l1 (1 - c) u (up to 30 % of the gravity
stiffness at |u| = 20 m/s^2) while it falls inwards; and the slider's own weight softens it
when z_p is high. Every one is proportional to the amplitude, so pumping grows the amplitude
geometrically: 7.3 % a half-swing with the whole stroke on the nominal plant, net of the
damping's 0.8 %, which is 2 -> 20 deg in 34 half-swings, 31 s (docs/benchmarks.md).

Strategies (both re-plan once a half-swing, at each measured peak):

* 'pumping': two time-optimal bang-bang moves at 0.98 u_max per half-swing, up across the
  whole stroke centred on the predicted zero crossing and down centred on the predicted next
  peak. The event times come from the planning model, integrated from the measured peak
  through the candidate plan (a fixed point: the moves shift the events slightly).
* 'optimal': a receding-horizon OCP per half-swing (direct multiple shooting as in
  sbj_model.ocp, built once, ipopt with fatrop as fallback: fatrop does not converge on this
  maximisation) that maximises the energy at the end of the move through the next peak,
  subject to |u| <= 0.98 u_max, the stroke less 1.5 mm at the nodes (so the pieces between
  them keep 1 mm), |z_p'| <= v_max, and the paddle ending at rest at the bottom of the stroke,
  where the next half-swing (the mirror image) starts. The pumping plan is its initial guess
  (a cold start finds a local optimum that removes energy) and its fallback. It converges to
  the same bang-bang structure and pumps as well, not better (docs/benchmarks.md).

Hand-over. When the planning model predicts that full pumping would carry the next peak past
the aim (the target less half the tolerance), the controller plans a final half-swing instead:
the pumping stroke is chosen (bisection; for 'optimal' an OCP on the energy error) so the next
peak lands on the aim, and the paddle comes to rest at `handover_z` at that peak. If the
measured peak is inside [target - tolerance_below, target + tolerance_above], the controller is
done: the paddle is held at rest at handover_z, which is what `sbj_planner.alignment.
plan_approach` assumes at its peak; `Handover.peak` and `Handover.peak_state` are its
arguments. Otherwise the next half-swing corrects from there (from mid-stroke the stroke can
add or remove energy).

Feedback. The controller sees measured samples only: the encoder angle (counts and noise) for
the peaks, and the paddle position for a tracking check. A peak is confirmed once |phi| has
fallen 3 % below its running extreme in three samples in a row (not in the first half of the
quarter swing after a zero crossing, where noise could fake one); a parabola through the
samples around it gives the peak time and angle. Every plan starts `latency_s` after the
sample that triggered it, continuous with the plan before (it takes over that plan's state, and
`_issue` refuses one that does not), switches acceleration on the 1 ms grid of the paddle's
limiter, and keeps the paddle covered with a fallback (one more pumping half-swing, then a hold
of hold_after_s) past the next planning time; a hold about to run out is extended.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
import dataclasses
import enum
import functools
import math
import time
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from sbj_model import (
    PLANNING_ACCELERATION_RESERVE,
    PLANNING_STROKE_RESERVE,
    STATE_SIZE,
    ModelParams,
    energy_function,
    integrator_step_dt,
    juggling_constants,
    planning_acceleration_limit,
    small_amplitude_period,
)

from sbj_planner.alignment import Peak
from sbj_planner.cycle import PaddlePlan
from sbj_planner.deviation import LEFT, RIGHT, StateSample
from sbj_planner.errors import PlannerError

__all__ = [
    'Handover',
    'PlanCheck',
    'Strategy',
    'SwingUpConfig',
    'SwingUpController',
    'SwingUpError',
    'SwingUpPhase',
    'SwingUpStats',
    'check_plan',
    'plan_state',
]

FloatArray = NDArray[np.float64]

_KNOT_TOL_S = 1e-9
_CHECK_TOL = 1e-7
_STAGE = STATE_SIZE + 1


class SwingUpError(PlannerError):
    """A swing-up plan that breaks a paddle limit, or a controller used out of order."""


class Strategy(enum.Enum):
    """How each half-swing's paddle motion is chosen."""

    PUMPING = 'pumping'
    OPTIMAL = 'optimal'


class SwingUpPhase(enum.Enum):
    """Where the swing-up is."""

    IDLE = 'idle'
    """`start` has not been called."""
    WAITING = 'waiting'
    """Holding the paddle until the first peak is measured."""
    PUMPING = 'pumping'
    """Pumping half-swing planned."""
    FINAL = 'final'
    """The half-swing planned to end at the aim with the paddle at rest at handover_z."""
    DONE = 'done'
    """A peak inside the tolerance with the paddle held at handover_z: hand over."""
    TIMED_OUT = 'timed_out'
    """max_duration_s passed; the paddle is braked to a hold."""


@dataclasses.dataclass(frozen=True)
class SwingUpConfig:
    """Settings of the swing-up controller (SI units; angles in rad).

    Attributes:
        tolerance_below: the hand-over accepts a peak this far below the target [rad].
        tolerance_above: ... and this far above it [rad].
        aim_fraction: the final half-swing aims at target - aim_fraction * tolerance_below.
        handover_z: paddle height at rest at the final peak [m]; None takes the paddle
            height after the left strike at the target, where the closed loop starts.
        latency_s: a plan starts this long after the sample that triggered it [s].
        acceleration_reserve: fraction of u_max kept from the limiter (as the tables do).
        stroke_reserve: stroke kept free at each end [m] (as the tables do).
        hold_after_s: the fallback hold at the end of every plan [s].
        max_duration_s: give up (brake and hold) after this long [s].
        peak_drop_fraction: a peak is confirmed once |phi| is this fraction below the extreme
            (in three samples in a row, and not in the first half of the quarter swing).
        peak_drop_min: ... and at least this far below it [rad] (above encoder noise).
        min_amplitude: peaks below this are not pumped from (no usable phase) [rad].
        prediction_step_s: the planning model's integration step for predictions [s].
        time_grid_s: plans switch acceleration on multiples of this [s] (the paddle's control
            period, so the limiter can follow them exactly); None: anywhere.
        zero_lead_s: the pumping move up is centred this long before the zero crossing [s].
        peak_lead_s: the pumping move down is centred this long before the peak [s].
        n_intervals: control intervals of the OCP (strategy 'optimal').
        solver: 'fatrop' or 'ipopt' for the OCP; the other one is the fallback.
        effort_weight: weight of the normalised effort sum (u / u_max)^2 dt [1/s].
        final_weight: weight of the squared relative energy error of the final OCP.

    """

    tolerance_below: float = math.radians(0.3)
    tolerance_above: float = 0.0
    aim_fraction: float = 0.5
    handover_z: float | None = None
    latency_s: float = 0.01
    acceleration_reserve: float = PLANNING_ACCELERATION_RESERVE
    stroke_reserve: float = PLANNING_STROKE_RESERVE
    hold_after_s: float = 5.0
    max_duration_s: float = 120.0
    peak_drop_fraction: float = 0.03
    peak_drop_min: float = math.radians(0.03)
    min_amplitude: float = math.radians(0.3)
    prediction_step_s: float = 0.005
    time_grid_s: float | None = 0.001
    zero_lead_s: float = 0.0
    peak_lead_s: float = 0.0
    n_intervals: int = 60
    solver: str = 'ipopt'
    effort_weight: float = 1e-2
    final_weight: float = 1e4

    def __post_init__(self) -> None:
        positive = ('tolerance_below', 'hold_after_s', 'max_duration_s', 'peak_drop_fraction',
                    'peak_drop_min', 'min_amplitude', 'prediction_step_s', 'final_weight')
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise SwingUpError(f'SwingUpConfig.{name} = {value!r} must be positive')
        for name in ('tolerance_above', 'latency_s', 'effort_weight', 'stroke_reserve'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise SwingUpError(f'SwingUpConfig.{name} = {value!r} must be >= 0')
        if not 0.0 <= self.aim_fraction <= 1.0:
            raise SwingUpError(f'SwingUpConfig.aim_fraction = {self.aim_fraction} must lie in '
                               '[0, 1]')
        if not 0.0 <= self.acceleration_reserve < 0.5:
            raise SwingUpError(f'SwingUpConfig.acceleration_reserve = '
                               f'{self.acceleration_reserve} must lie in [0, 0.5)')
        if self.time_grid_s is not None and not (math.isfinite(self.time_grid_s)
                                                 and 0.0 < self.time_grid_s <= 0.01):
            raise SwingUpError(f'SwingUpConfig.time_grid_s = {self.time_grid_s!r} must lie in '
                               '(0, 0.01] s, or be None')
        if self.n_intervals < 10:
            raise SwingUpError(f'SwingUpConfig.n_intervals = {self.n_intervals} must be >= 10')
        if self.solver not in ('fatrop', 'ipopt'):
            raise SwingUpError(f"SwingUpConfig.solver = {self.solver!r}; choose 'fatrop' or "
                               "'ipopt'")
        if self.peak_drop_fraction >= 0.2:
            raise SwingUpError(f'SwingUpConfig.peak_drop_fraction = {self.peak_drop_fraction} '
                               'must be below 0.2 (a peak would be found too late)')


@dataclasses.dataclass(frozen=True)
class Handover:
    """The final peak and the held paddle: what `plan_approach` needs to start juggling.

    Attributes:
        peak: the measured peak (time [s], side, angle [rad]).
        z_hold: the paddle height at rest from the peak on [m].
        detected_at: the sample time at which the peak was confirmed [s].
        hold_until: the controller's last plan holds the paddle until then [s].

    """

    peak: Peak
    z_hold: float
    detected_at: float
    hold_until: float

    @property
    def amplitude(self) -> float:
        """Return the measured amplitude |phi| at the peak [rad]."""
        return abs(self.peak.phi)

    @property
    def peak_state(self) -> FloatArray:
        """Return [phi, 0, z_hold, 0] at the peak, the peak_state of plan_approach."""
        return np.array([self.peak.phi, 0.0, self.z_hold, 0.0])


@dataclasses.dataclass(frozen=True)
class SwingUpStats:
    """Counts of one swing-up, for reports (times [s], acceleration [m/s^2], error [m]).

    max_tracking_error is the largest |measured z_p - planned z_p| seen at a sample.
    """

    peaks: int
    plans: int
    final_plans: int
    ocp_solves: int
    ocp_failures: int
    ocp_solve_time_s: float
    planning_time_s: float
    max_planned_acceleration: float
    max_tracking_error: float


@dataclasses.dataclass(frozen=True)
class PlanCheck:
    """Extremes of a paddle plan: position [m], speed [m/s], acceleration [m/s^2]."""

    z_min: float
    z_max: float
    v_max: float
    u_max: float
    travel: float


# --------------------------------------------------------------------------------------------
# Paddle plans: piecewise-quadratic motions as knots (t, z, z', z'').


def plan_state(plan: PaddlePlan, t: float) -> tuple[float, float, float]:
    """Return (z [m], z' [m/s], z'' [m/s^2]) of a plan at time t (held after its end)."""
    if t < plan.start - _KNOT_TOL_S:
        raise SwingUpError(f'time {t:.6f} s is before the plan starts ({plan.start:.6f} s)')
    k = int(np.searchsorted(plan.t, t, side='right')) - 1
    k = min(max(k, 0), plan.t.size - 1)
    h = t - float(plan.t[k])
    u = float(plan.z_ddot[k])
    return (float(plan.z[k]) + float(plan.z_dot[k]) * h + 0.5 * u * h * h,
            float(plan.z_dot[k]) + u * h, u)


def check_plan(params: ModelParams, plan: PaddlePlan, *,
               acceleration_reserve: float = PLANNING_ACCELERATION_RESERVE,
               stroke_reserve: float = PLANNING_STROKE_RESERVE) -> PlanCheck:
    """Return a plan's extremes; raise SwingUpError if it breaks the planning limits.

    The knots must join (each piece of constant z'' reaches the next knot's z and z'), stay
    within the stroke less stroke_reserve (extremes between knots included), |z'| <= v_max and
    |z''| <= u_max (1 - acceleration_reserve).
    """
    t, z, v, u = plan.t, plan.z, plan.z_dot, plan.z_ddot
    h = np.diff(t)
    z_end = z[:-1] + v[:-1] * h + 0.5 * u[:-1] * h**2
    v_end = v[:-1] + u[:-1] * h
    if z.size > 1:
        k = int(np.argmax(np.abs(z_end - z[1:]) + np.abs(v_end - v[1:]) * 1e-3))
        if abs(z_end[k] - z[k + 1]) > 1e-6 or abs(v_end[k] - v[k + 1]) > 1e-5:
            raise SwingUpError(f'plan pieces do not join at t = {t[k + 1]:.6f} s: the piece '
                               f'ends at z = {z_end[k]:.7f} m, z\' = {v_end[k]:.6f} m/s, the '
                               f'knot says {z[k + 1]:.7f} m, {v[k + 1]:.6f} m/s')
    # Extremes inside a piece: where z' = 0.
    extremes = [z]
    with np.errstate(divide='ignore', invalid='ignore'):
        t_turn = np.where(u[:-1] != 0.0, -v[:-1] / u[:-1], -1.0)
    inside = (t_turn > 0.0) & (t_turn < h)
    if np.any(inside):
        tt = t_turn[inside]
        extremes.append(z[:-1][inside] + v[:-1][inside] * tt + 0.5 * u[:-1][inside] * tt**2)
    all_z = np.concatenate(extremes)
    low, high = params.z_p_min + stroke_reserve, params.z_p_max - stroke_reserve
    u_limit = planning_acceleration_limit(params, acceleration_reserve)
    checked = PlanCheck(float(all_z.min()), float(all_z.max()), float(np.max(np.abs(v))),
                        float(np.max(np.abs(u))),
                        float(np.sum(_piece_travel(z[:-1], v[:-1], u[:-1], h))))
    if checked.z_min < low - _CHECK_TOL or checked.z_max > high + _CHECK_TOL:
        raise SwingUpError(f'plan leaves the stroke [{low:.4f}, {high:.4f}] m: z from '
                           f'{checked.z_min:.5f} to {checked.z_max:.5f} m')
    if checked.v_max > params.v_max + _CHECK_TOL:
        raise SwingUpError(f'plan speed {checked.v_max:.4f} m/s exceeds v_max = '
                           f'{params.v_max} m/s')
    if checked.u_max > u_limit + 1e-6:
        raise SwingUpError(f'plan acceleration {checked.u_max:.4f} m/s^2 exceeds the planning '
                           f'limit {u_limit:.4f} m/s^2')
    return checked


def _piece_travel(z: FloatArray, v: FloatArray, u: FloatArray, h: FloatArray) -> FloatArray:
    """Return the distance travelled on each piece (a turn inside a piece counted) [m]."""
    z_end = z + v * h + 0.5 * u * h**2
    with np.errstate(divide='ignore', invalid='ignore'):
        t_turn = np.where(u != 0.0, -v / u, -1.0)
    turns = (t_turn > 0.0) & (t_turn < h)
    z_turn = z + v * t_turn + 0.5 * u * t_turn**2
    return np.where(turns, np.abs(z_turn - z) + np.abs(z_end - z_turn), np.abs(z_end - z))


class _Knots:
    """A growing piecewise-quadratic motion: append moves and holds, then make a plan.

    With a time grid, holds end and moves switch on multiples of it (a move's acceleration is
    lowered a little to fit): a limiter stepping on that grid then follows the plan exactly.
    """

    def __init__(self, t: float, z: float, v: float, grid: float | None = None) -> None:
        self.t = [t]
        self.z = [z]
        self.v = [v]
        self.u: list[float] = []
        self.grid = grid

    def _round(self, duration: float, up: bool = True) -> float:
        if self.grid is None:
            return duration
        steps = duration / self.grid
        return self.grid * (math.ceil(steps - 1e-6) if up else round(steps))

    @property
    def end(self) -> tuple[float, float, float]:
        """Return the last knot (t, z, z')."""
        return self.t[-1], self.z[-1], self.v[-1]

    def piece(self, u: float, duration: float) -> None:
        """Append a piece of constant acceleration u [m/s^2] lasting duration [s]."""
        if duration <= _KNOT_TOL_S:
            return
        t, z, v = self.end
        self.u.append(u)
        self.t.append(t + duration)
        self.z.append(z + v * duration + 0.5 * u * duration**2)
        self.v.append(v + u * duration)

    def hold_until(self, t_end: float) -> None:
        """Hold still until t_end (the motion must be at rest)."""
        t, _, v = self.end
        if abs(v) > 1e-9:
            raise SwingUpError(f'cannot hold at t = {t:.4f} s: the paddle moves at {v} m/s')
        self.v[-1] = 0.0
        if t_end > t:
            self.piece(0.0, self._round(t_end - t, up=False))

    def move(self, z_to: float, a: float) -> None:
        """Move from rest to rest at z_to, time-optimal at |u| = a (bang-bang)."""
        _, z, v = self.end
        if abs(v) > 1e-9:
            raise SwingUpError('a move must start at rest')
        dz = z_to - z
        if abs(dz) < 1e-9:
            return
        half = self._round(math.sqrt(abs(dz) / a))
        sign = math.copysign(abs(dz) / half**2, dz)
        self.piece(sign, half)
        self.piece(-sign, half)
        self.z[-1] = z_to
        self.v[-1] = 0.0

    def brake(self, a: float) -> None:
        """Brake at |u| = a to rest."""
        _, _, v = self.end
        if abs(v) > 1e-12:
            duration = self._round(abs(v) / a)
            self.piece(-v / duration, duration)
        self.v[-1] = 0.0

    def extend(self, plan: PaddlePlan, t_to: float) -> None:
        """Append the pieces of plan from the last knot's time to t_to (states taken over)."""
        t_from = self.t[-1]
        inner = [float(x) for x in plan.t if t_from + _KNOT_TOL_S < x < t_to - _KNOT_TOL_S]
        for t_next in [*inner, t_to]:
            # The acceleration in the middle of the piece: a knot time that differs from
            # self.t[-1] by rounding must not pick the neighbouring piece's.
            _, _, u = plan_state(plan, 0.5 * (self.t[-1] + t_next))
            self.piece(u, t_next - self.t[-1])
            z, v, _ = plan_state(plan, t_next)
            self.z[-1], self.v[-1] = z, v

    def plan(self) -> PaddlePlan:
        """Return the knots as a PaddlePlan (the last acceleration 0: held after the end)."""
        if len(self.t) < 2:
            raise SwingUpError('a plan needs at least one piece')
        return PaddlePlan(np.array(self.t), np.array(self.z), np.array(self.v),
                          np.array([*self.u, 0.0]))


def _move_duration(distance: float, acceleration: float) -> float:
    """Return the time of a rest-to-rest bang-bang move over distance [m] at |u| [s]."""
    return 2.0 * math.sqrt(abs(distance) / acceleration)


# --------------------------------------------------------------------------------------------
# Prediction with the planning model.


@dataclasses.dataclass(frozen=True, eq=False)
class _Prediction:
    """The planning model's swing from a peak under a paddle plan."""

    t_zero: float
    t_peak: float
    amplitude: float
    t: FloatArray
    states: FloatArray


class _Predictor:
    """Integrates the planning model (RK4) through a paddle plan, splitting steps at its knots."""

    _CAPACITY = 512

    def __init__(self, params: ModelParams, step_s: float) -> None:
        self.params = params
        self.step_s = step_s
        self._f = _chunk_function(params, self._CAPACITY)

    def simulate(self, s0: FloatArray, t0: float, plan: PaddlePlan, t_end: float
                 ) -> tuple[FloatArray, FloatArray]:
        """Return times and states from t0 (state s0) to t_end under the plan."""
        grid = np.arange(t0, t_end, self.step_s)
        knots = plan.t[(plan.t > t0 + _KNOT_TOL_S) & (plan.t < t_end - _KNOT_TOL_S)]
        grid = np.unique(np.concatenate([grid, knots, [t_end]]))
        dt = np.diff(grid)
        middle = 0.5 * (grid[:-1] + grid[1:])
        index = np.clip(np.searchsorted(plan.t, middle, side='right') - 1, 0, plan.t.size - 1)
        u = plan.z_ddot[index]
        states = np.empty((dt.size, STATE_SIZE))
        s = np.asarray(s0, dtype=float)
        for start in range(0, dt.size, self._CAPACITY):
            n = min(self._CAPACITY, dt.size - start)
            uu = np.zeros(self._CAPACITY)
            hh = np.zeros(self._CAPACITY)
            uu[:n] = u[start:start + n]
            hh[:n] = dt[start:start + n]
            out = np.asarray(self._f(s, uu[None, :], hh[None, :]), dtype=float)
            states[start:start + n] = out[:, :n].T
            s = states[start + n - 1]
        return grid, np.vstack([np.asarray(s0, dtype=float)[None, :], states])

    def swing(self, peak: Peak, plan: PaddlePlan, horizon: float) -> _Prediction | None:
        """Return the next zero crossing and peak from a peak (phi' = 0) under the plan."""
        z, v, _ = plan_state(plan, peak.t)
        t, s = self.simulate(np.array([peak.phi, 0.0, z, v]), peak.t, plan, peak.t + horizon)
        side = LEFT if peak.phi > 0.0 else RIGHT
        phi = side * s[:, 0]
        crossed = np.flatnonzero((phi[:-1] > 0.0) & (phi[1:] <= 0.0))
        if crossed.size == 0:
            return None
        i = int(crossed[0])
        t_zero = float(t[i] + (t[i + 1] - t[i]) * phi[i] / (phi[i] - phi[i + 1]))
        rate = side * s[:, 1]
        turned = np.flatnonzero((rate[i:-1] < 0.0) & (rate[i + 1:] >= 0.0))
        if turned.size == 0:
            return None
        j = i + int(turned[0])
        w = rate[j] / (rate[j] - rate[j + 1])
        t_peak = float(t[j] + (t[j + 1] - t[j]) * w)
        amplitude = float(abs(s[j, 0] + w * (s[j + 1, 0] - s[j, 0])))
        return _Prediction(t_zero, t_peak, amplitude, t, s)


@functools.lru_cache(maxsize=16)
def _chunk_function(params: ModelParams, capacity: int) -> ca.Function:
    """Return the RK4 step (s, u, dt) accumulated over `capacity` steps (one call a chunk)."""
    chunk: ca.Function = integrator_step_dt(params, 1).mapaccum('sbj_swing_up_prediction',
                                                                capacity)
    return chunk


# --------------------------------------------------------------------------------------------
# Peak detection on the measured angle.


class _PeakFinder:
    """Confirms peaks of the measured angle and fits a parabola through the samples there.

    A half-swing starts when phi crosses zero (with hysteresis); its peak is confirmed when
    `confirm` samples in a row lie `drop` below the running extreme, and not before
    `min_after_zero_s` after the crossing (noise cannot fake a peak just past zero, where phi
    rises by less than the noise between two samples at small amplitudes).
    """

    def __init__(self, drop_fraction: float, drop_min: float, hysteresis: float,
                 min_after_zero_s: float, confirm: int = 3) -> None:
        self.drop_fraction = drop_fraction
        self.drop_min = drop_min
        self.hysteresis = hysteresis
        self.min_after_zero_s = min_after_zero_s
        self.confirm = confirm
        self._side = 0
        self._extreme = 0.0
        self._reported = False
        self._below = 0
        self._samples: deque[tuple[float, float]] = deque()
        self._since = -math.inf

    def add(self, t: float, phi: float) -> Peak | None:
        """Feed one measured angle; return the peak it confirms, if any."""
        samples = self._samples
        samples.append((t, phi))
        while samples and samples[0][0] < t - 1.5:
            samples.popleft()
        if self._side == 0:
            if abs(phi) > self.hysteresis:
                self._new_half_swing(LEFT if phi > 0.0 else RIGHT, phi, -math.inf)
            return None
        side = self._side
        if side * phi < -self.hysteresis:
            self._new_half_swing(-side, phi, t)
            return None
        if side * phi > side * self._extreme:
            self._extreme = phi
        drop = max(self.drop_min, self.drop_fraction * abs(self._extreme))
        if self._reported or t - self._since < self.min_after_zero_s:
            return None
        if side * phi > side * self._extreme - drop:
            self._below = 0
            return None
        self._below += 1
        if self._below < self.confirm:
            return None
        self._reported = True
        return self._fit(side, 2.5 * drop)

    def _new_half_swing(self, side: int, phi: float, t: float) -> None:
        self._side = side
        self._extreme = phi
        self._reported = False
        self._below = 0
        self._since = t

    def _fit(self, side: int, window: float) -> Peak:
        data = np.array([(t, p) for t, p in self._samples
                         if t >= self._since and side * p >= side * self._extreme - window])
        t_ext = float(data[np.argmax(side * data[:, 1]), 0])
        if data.shape[0] < 5:
            return Peak(t_ext, side, float(self._extreme))
        x = data[:, 0] - t_ext
        c2, c1, c0 = np.polyfit(x, data[:, 1], 2)
        if side * c2 >= 0.0:
            return Peak(t_ext, side, float(self._extreme))
        # Extrapolate the vertex a little only when the samples start after a zero crossing
        # (the first half-swing may start at its peak: then the vertex is the first sample).
        slack = 0.05 if math.isfinite(self._since) else 0.0
        x_v = min(max(-c1 / (2.0 * c2), float(x.min()) - slack), float(x.max()))
        return Peak(t_ext + x_v, side, float(c0 + c1 * x_v + c2 * x_v**2))


# --------------------------------------------------------------------------------------------
# The optimal control problem of one half-swing.

# p = [s_start (4), duration, E_start, E_ref, z_end, v_end, E_aim, w_pump, w_final]
_P_START = slice(0, STATE_SIZE)
_P_DURATION = 4
_P_E_START, _P_E_REF, _P_Z_END, _P_V_END, _P_E_AIM, _P_W_PUMP, _P_W_FINAL = range(5, 12)
_N_P = 12
_OCP_NODE_MARGIN_M = 0.0005
_OCP_END_MARGIN_S = 0.03
#: A plan whose end comes this close without a new peak is extended by a hold [s].
_EXTEND_BEFORE_END_S = 1.0


class _HalfSwingNlp:
    """The half-swing OCP: maximise energy (pump) or meet an energy (final), compiled once."""

    def __init__(self, params: ModelParams, n: int, solver: str, effort_weight: float,
                 reserves: tuple[float, float]) -> None:
        self.n = n
        step = integrator_step_dt(params, 1)
        energy = energy_function(params)
        w = ca.SX.sym('w', n * _STAGE + STATE_SIZE)
        p = ca.SX.sym('p', _N_P)
        dt = p[_P_DURATION] / n
        xs = [w[k * _STAGE:k * _STAGE + STATE_SIZE] for k in range(n + 1)]
        us = [w[k * _STAGE + STATE_SIZE] for k in range(n)]
        constraints = []
        for k in range(n):
            constraints.append(xs[k + 1] - step(xs[k], us[k], dt))
            if k == 0:
                constraints.append(xs[0] - p[_P_START])
        constraints.append(xs[n][2:] - ca.vertcat(p[_P_Z_END], p[_P_V_END]))
        kinetic, potential = energy(xs[n])
        gain = (kinetic + potential - p[_P_E_START]) / p[_P_E_REF]
        error = (kinetic + potential - p[_P_E_AIM]) / p[_P_E_REF]
        effort = dt * ca.sumsqr(ca.vertcat(*us)) / params.u_max**2
        objective = (-p[_P_W_PUMP] * gain + p[_P_W_FINAL] * error**2
                     + effort_weight * effort)
        g = ca.vertcat(*constraints)
        nlp = {'x': w, 'p': p, 'f': objective, 'g': g}
        self.lbx = np.full(w.numel(), -np.inf)
        self.ubx = np.full(w.numel(), np.inf)
        # The stroke is bounded at the nodes; between two nodes a piece that turns bulges past
        # them by v^2 / (2 |u|) (0.2 mm seen): the nodes keep a further margin for it.
        self.lbx[2::_STAGE] = params.z_p_min + reserves[1] + _OCP_NODE_MARGIN_M
        self.ubx[2::_STAGE] = params.z_p_max - reserves[1] - _OCP_NODE_MARGIN_M
        for node in (2, n * _STAGE + 2):  # fixed by the boundary states
            self.lbx[node] = params.z_p_min + reserves[1]
            self.ubx[node] = params.z_p_max - reserves[1]
        self.lbx[3::_STAGE] = -params.v_max
        self.ubx[3::_STAGE] = params.v_max
        u_plan = planning_acceleration_limit(params, reserves[0])
        self.lbx[STATE_SIZE::_STAGE] = -u_plan
        self.ubx[STATE_SIZE::_STAGE] = u_plan
        # Both solvers relax bounds by about 1e-8 (see sbj_model.ocp): tighten by as much.
        for bound, sign in ((self.lbx, 1.0), (self.ubx, -1.0)):
            finite = np.isfinite(bound)
            bound[finite] += sign * 1e-8 * np.maximum(1.0, np.abs(bound[finite]))
        self.n_g = int(g.numel())
        self.solvers = {name: self._solver(nlp, name) for name in ('fatrop', 'ipopt')}
        self.first = solver

    def _solver(self, nlp: dict[str, Any], name: str) -> ca.Function:
        if name == 'ipopt':
            options: dict[str, Any] = {
                'print_time': False,
                'ipopt': {'print_level': 0, 'sb': 'yes', 'tol': 1e-8, 'max_iter': 300}}
        else:
            options = {'print_time': False, 'structure_detection': 'auto',
                       'equality': [True] * self.n_g,
                       'fatrop': {'print_level': 0, 'tol': 1e-8, 'max_iter': 300}}
        return ca.nlpsol(f'sbj_swing_up_{name}', name, nlp, options)

    def solve(self, p: FloatArray, guess: FloatArray) -> tuple[FloatArray | None, float]:
        """Return the solution vector (None if neither solver converged) and the wall time."""
        started = time.perf_counter()
        x0 = np.clip(guess, self.lbx, self.ubx)
        order = [self.first, *(name for name in self.solvers if name != self.first)]
        for name in order:
            solver = self.solvers[name]
            result = solver(x0=x0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)
            if solver.stats().get('success', False):
                return np.asarray(result['x'], dtype=float).ravel(), \
                    time.perf_counter() - started
        return None, time.perf_counter() - started


@functools.lru_cache(maxsize=8)
def _half_swing_nlp(params: ModelParams, n: int, solver: str, effort_weight: float,
                    reserves: tuple[float, float]) -> _HalfSwingNlp:
    return _HalfSwingNlp(params, n, solver, effort_weight, reserves)


# --------------------------------------------------------------------------------------------
# The controller.


@dataclasses.dataclass(frozen=True, eq=False)
class _Candidate:
    """A half-swing plan from t_c and what the planning model expects it to do."""

    plan: PaddlePlan
    prediction: _Prediction
    final: bool


class SwingUpController:
    """Swing the pendulum up with the paddle from measured samples, then hand over at a peak.

    Usage: `plan = start(t, z_p)` with the paddle at rest, command it; then feed every
    measured sample to `update(sample, z_p)` and command each plan it returns (it begins
    latency_s after the sample and joins the previous plan). When `done`, `handover` holds the
    final peak and the held paddle height for `sbj_planner.alignment.plan_approach`; the last
    plan holds the paddle at rest there until `handover.hold_until`.
    """

    def __init__(self, params: ModelParams, target_amplitude_rad: float,
                 strategy: Strategy | str = Strategy.PUMPING,
                 config: SwingUpConfig | None = None) -> None:
        self.params = params
        self.config = cfg = SwingUpConfig() if config is None else config
        try:
            self.strategy = Strategy(strategy)
        except ValueError:
            raise SwingUpError(f"unknown strategy {strategy!r}; choose 'pumping' or "
                               "'optimal'") from None
        target = float(target_amplitude_rad)
        if not cfg.tolerance_below < target < 0.5 * math.pi:
            raise SwingUpError(f'target amplitude {math.degrees(target):.4g} deg must lie in '
                               f'({math.degrees(cfg.tolerance_below):.3g}, 90) deg')
        self.target = target
        self.aim = target - cfg.aim_fraction * cfg.tolerance_below
        self.acceleration = planning_acceleration_limit(params, cfg.acceleration_reserve)
        # The pumping levels; under 'optimal' they keep the OCP's node margin, so that the
        # OCP can start from any state of a pumping plan.
        margin = cfg.stroke_reserve + (_OCP_NODE_MARGIN_M if self.strategy is Strategy.OPTIMAL
                                       else 0.0)
        self.z_low = params.z_p_min + margin
        self.z_high = params.z_p_max - margin
        if cfg.handover_z is None:
            z_hold = float(juggling_constants(params, target).state_after_left_strike[2])
        else:
            z_hold = float(cfg.handover_z)
        if not self.z_low <= z_hold <= self.z_high:
            raise SwingUpError(f'handover_z = {z_hold} m lies outside the planning stroke '
                               f'[{self.z_low}, {self.z_high}] m')
        self.z_hold = z_hold
        self._energy = energy_function(params)
        self._predictor = _Predictor(params, cfg.prediction_step_s)
        self._nlp = (_half_swing_nlp(params, cfg.n_intervals, cfg.solver, cfg.effort_weight,
                                     (cfg.acceleration_reserve, cfg.stroke_reserve))
                     if self.strategy is Strategy.OPTIMAL else None)
        quarter = 0.25 * small_amplitude_period(params, params.z_p_max)
        self._finder = _PeakFinder(cfg.peak_drop_fraction, cfg.peak_drop_min,
                                   hysteresis=max(cfg.peak_drop_min, math.radians(0.02)),
                                   min_after_zero_s=0.5 * quarter)
        self._phase = SwingUpPhase.IDLE
        self._plan: PaddlePlan | None = None
        self._t_start = math.nan
        self._half_period = 0.5 * small_amplitude_period(params, 0.5 * (self.z_low + self.z_high))
        self._peaks: list[Peak] = []
        self._handover: Handover | None = None
        self._finished_at: float | None = None
        self._counts = dict.fromkeys(('plans', 'final_plans', 'ocp_solves', 'ocp_failures'), 0)
        self._ocp_time = 0.0
        self._planning_time = 0.0
        self._max_u = 0.0
        self._tracking_error = 0.0

    # ---- state

    @property
    def status(self) -> SwingUpPhase:
        """Return the phase of the swing-up."""
        return self._phase

    @property
    def done(self) -> bool:
        """Return whether the swing-up has handed over (see `handover`)."""
        return self._phase is SwingUpPhase.DONE

    @property
    def finished_at(self) -> float | None:
        """Return the time of the final peak [s] (None before it)."""
        return self._finished_at

    @property
    def handover(self) -> Handover | None:
        """Return the final peak and the held paddle, once done."""
        return self._handover

    @property
    def plan(self) -> PaddlePlan | None:
        """Return the last plan returned (the one the caller is commanding)."""
        return self._plan

    @property
    def peaks(self) -> tuple[Peak, ...]:
        """Return the measured peaks so far."""
        return tuple(self._peaks)

    @property
    def stats(self) -> SwingUpStats:
        """Return the counts so far."""
        return SwingUpStats(peaks=len(self._peaks), plans=self._counts['plans'],
                            final_plans=self._counts['final_plans'],
                            ocp_solves=self._counts['ocp_solves'],
                            ocp_failures=self._counts['ocp_failures'],
                            ocp_solve_time_s=self._ocp_time,
                            planning_time_s=self._planning_time,
                            max_planned_acceleration=self._max_u,
                            max_tracking_error=self._tracking_error)

    # ---- inputs

    def start(self, t: float, z_p: float) -> PaddlePlan:
        """Start at time t [s] with the paddle at rest at z_p [m]; return the hold to command."""
        if self._phase is not SwingUpPhase.IDLE:
            raise SwingUpError(f'start() called twice (phase {self._phase.value})')
        z = float(z_p)
        if not (math.isfinite(t) and self.z_low <= z <= self.z_high):
            raise SwingUpError(f'start at t = {t} s with z_p = {z} m: need a finite time and '
                               f'the paddle at rest inside [{self.z_low:.4f}, '
                               f'{self.z_high:.4f}] m (the stroke less the planning reserve); '
                               'move it there first')
        knots = _Knots(t, z, 0.0, self.config.time_grid_s)
        knots.hold_until(t + self.config.hold_after_s)
        self._t_start = float(t)
        self._phase = SwingUpPhase.WAITING
        return self._issue(knots.plan())

    def update(self, sample: StateSample, z_p: float) -> PaddlePlan | None:
        """Feed one measured sample (and the measured paddle position [m]); maybe re-plan.

        Returns a plan beginning latency_s after sample.t that the caller must command, or
        None. Plans come once a half-swing, when a peak is confirmed (and when a hold is
        about to run out). Non-finite samples are ignored.

        Raises:
            SwingUpError: no plan within the limits could be made (a bug, or a planning model
                that predicts no swing from the peak); the plan being commanded ends in a
                hold, so the caller can stop the swing-up there.

        """
        if self._phase is SwingUpPhase.IDLE:
            raise SwingUpError('update() before start(): start with the paddle at rest')
        if not all(math.isfinite(x) for x in (sample.t, sample.phi, sample.phi_dot, z_p)):
            return None
        if self._phase in (SwingUpPhase.DONE, SwingUpPhase.TIMED_OUT):
            return None
        t_plan = sample.t + self.config.latency_s
        if self.config.time_grid_s is not None:
            t_plan = self.config.time_grid_s * math.ceil(t_plan / self.config.time_grid_s - 1e-6)
        if sample.t - self._t_start > self.config.max_duration_s:
            self._phase = SwingUpPhase.TIMED_OUT
            return self._issue(self._stop_plan(t_plan))
        assert self._plan is not None
        if sample.t >= self._plan.start:
            z_plan, _, _ = plan_state(self._plan, sample.t)
            self._tracking_error = max(self._tracking_error, abs(z_p - z_plan))
        peak = self._finder.add(sample.t, sample.phi)
        if peak is None or abs(peak.phi) < self.config.min_amplitude:
            if self._plan.end - t_plan < _EXTEND_BEFORE_END_S:
                return self._issue(self._extended_plan(t_plan))
            return None
        if peak.t < self._t_start:
            peak = Peak(self._t_start, peak.side, peak.phi)
        if self._peaks:
            self._half_period = min(max(peak.t - self._peaks[-1].t, 0.8 * self._half_period),
                                    1.25 * self._half_period)
        self._peaks.append(peak)
        if self._phase is SwingUpPhase.FINAL and self._in_band(abs(peak.phi)):
            assert self._plan is not None
            self._phase = SwingUpPhase.DONE
            self._finished_at = peak.t
            self._handover = Handover(peak, self.z_hold, sample.t, self._plan.end)
            return None
        started = time.perf_counter()
        candidate = self._plan_half_swing(peak, t_plan)
        self._planning_time += time.perf_counter() - started
        self._phase = SwingUpPhase.FINAL if candidate.final else SwingUpPhase.PUMPING
        if candidate.final:
            self._counts['final_plans'] += 1
        return self._issue(candidate.plan)

    # ---- planning

    def _in_band(self, amplitude: float) -> bool:
        cfg = self.config
        return (self.target - cfg.tolerance_below <= amplitude
                <= self.target + cfg.tolerance_above)

    def _issue(self, plan: PaddlePlan) -> PaddlePlan:
        checked = check_plan(self.params, plan,
                             acceleration_reserve=self.config.acceleration_reserve,
                             stroke_reserve=self.config.stroke_reserve)
        if self._plan is not None:
            z, v, _ = plan_state(self._plan, plan.start)
            if abs(z - plan.z[0]) > 1e-7 or abs(v - plan.z_dot[0]) > 1e-6:
                raise SwingUpError(f'the plan from {plan.start:.4f} s starts at z = '
                                   f'{plan.z[0]:.6f} m, z\' = {plan.z_dot[0]:.5f} m/s, where '
                                   f'the paddle is at {z:.6f} m, {v:.5f} m/s')
        self._max_u = max(self._max_u, checked.u_max)
        self._plan = plan
        self._counts['plans'] += 1
        return plan

    def _extended_plan(self, t_c: float) -> PaddlePlan:
        """Return the committed plan from t_c with its final hold extended (no peak came)."""
        assert self._plan is not None
        knots = _Knots(t_c, *plan_state(self._plan, t_c)[:2], grid=self.config.time_grid_s)
        knots.extend(self._plan, self._plan.end)
        knots.hold_until(max(self._plan.end, t_c) + self.config.hold_after_s)
        return knots.plan()

    def _stop_plan(self, t_c: float) -> PaddlePlan:
        assert self._plan is not None
        z, v, _ = plan_state(self._plan, t_c)
        knots = _Knots(t_c, z, v, self.config.time_grid_s)
        knots.brake(self.acceleration)
        knots.hold_until(knots.end[0] + self.config.hold_after_s)
        return knots.plan()

    def _rest_point(self, t_c: float) -> tuple[float, float]:
        """Return when and where the committed plan is next at rest and held (>= t_c)."""
        assert self._plan is not None
        z, v, u = plan_state(self._plan, t_c)
        if abs(v) < 1e-9 and u == 0.0:
            return t_c, z
        t_rest = self._rest_after(self._plan, t_c)
        return t_rest, plan_state(self._plan, t_rest)[0]

    @staticmethod
    def _rest_after(plan: PaddlePlan, t: float) -> float:
        """Return the first knot after t from which the plan holds still."""
        for k in np.flatnonzero(plan.t > t):
            if abs(plan.z_dot[k]) < 1e-9 and plan.z_ddot[k] == 0.0:
                return float(plan.t[k])
        return plan.end

    def _pumping_candidate(self, peak: Peak, t_c: float, z_mid: float, final: bool,
                           guess: tuple[float, float]) -> _Candidate:
        """Return the two-move half-swing through z_mid, its moves timed on the predictions.

        Pumping: up to z_mid centred on the zero crossing, down to z_low centred on the next
        peak, then the same again a half-swing later as a fallback. Final: the second move
        goes to handover_z and ends at the next peak, then holds.
        """
        assert self._plan is not None
        committed = self._plan
        t_rest, z_rest = self._rest_point(t_c)
        a = self.acceleration
        t_zero, t_next = guess
        prediction: _Prediction | None = None
        plan: PaddlePlan | None = None
        for _ in range(4):
            knots = _Knots(t_c, *plan_state(committed, t_c)[:2], grid=self.config.time_grid_s)
            knots.extend(committed, t_rest)
            z_end = self.z_hold if final else self.z_low
            up_at = t_zero - self.config.zero_lead_s
            down_at = t_next - (0.0 if final else self.config.peak_lead_s)
            z_from = z_rest
            if not final and z_rest > self.z_low + 1e-4:
                # Resting above the bottom of the stroke (at the start, or after a final
                # half-swing that missed): lower the slider first, near the extreme, so the
                # move up uses the whole stroke.
                lower = _move_duration(z_rest - self.z_low, a)
                if t_rest + lower + 0.5 * _move_duration(z_mid - self.z_low, a) <= up_at:
                    knots.move(self.z_low, a)
                    z_from = self.z_low
            first = _move_duration(z_mid - z_from, a)
            knots.hold_until(max(up_at - 0.5 * first, knots.end[0]))
            knots.move(z_mid, a)
            second = _move_duration(z_end - z_mid, a)
            lead = second if final else 0.5 * second
            knots.hold_until(max(down_at - lead, knots.end[0]))
            knots.move(z_end, a)
            if not final:
                period = t_next - peak.t
                up = _move_duration(self.z_high - z_end, a)
                knots.hold_until(max(up_at + period - 0.5 * up, knots.end[0]))
                knots.move(self.z_high, a)
                knots.hold_until(max(down_at + period - 0.5 * up, knots.end[0]))
                knots.move(z_end, a)
            knots.hold_until(knots.end[0] + self.config.hold_after_s)
            plan = knots.plan()
            prediction = self._predict(peak, committed, plan)
            if prediction is None:
                break
            converged = (abs(prediction.t_zero - t_zero) < 5e-4
                         and abs(prediction.t_peak - t_next) < 5e-4)
            t_zero, t_next = prediction.t_zero, prediction.t_peak
            if converged:
                break
        if plan is None or prediction is None:
            raise SwingUpError(f'the planning model predicts no swing from the peak at '
                               f'{peak.t:.3f} s ({math.degrees(peak.phi):.3f} deg)')
        return _Candidate(plan, prediction, final)

    def _predict(self, peak: Peak, committed: PaddlePlan, plan: PaddlePlan
                 ) -> _Prediction | None:
        """Return the planning model's swing from the peak: committed plan, then the new one."""
        knots = _Knots(peak.t, *plan_state(committed, peak.t)[:2])
        knots.extend(committed, plan.start)
        joined = knots.plan().then(plan) if plan.start > peak.t + _KNOT_TOL_S else plan
        return self._predictor.swing(peak, joined, 1.6 * self._half_period)

    def _plan_half_swing(self, peak: Peak, t_c: float) -> _Candidate:
        guess = (peak.t + 0.5 * self._half_period, peak.t + self._half_period)
        pump = self._pumping_candidate(peak, t_c, self.z_high, False, guess)
        aim = self.aim
        if pump.prediction.amplitude < aim:
            if self.strategy is Strategy.OPTIMAL:
                return self._optimal(peak, t_c, pump)
            return pump
        # Final half-swing: bisect the stroke so the next peak lands on the aim.
        timing = (pump.prediction.t_zero, pump.prediction.t_peak)
        low, high = self.z_low, self.z_high
        best: _Candidate | None = None
        for _ in range(14):
            z_mid = 0.5 * (low + high)
            candidate = self._pumping_candidate(peak, t_c, z_mid, True, timing)
            timing = (candidate.prediction.t_zero, candidate.prediction.t_peak)
            error = candidate.prediction.amplitude - aim
            if best is None or abs(error) < abs(best.prediction.amplitude - aim):
                best = candidate
            if error > 0.0:
                high = z_mid
            else:
                low = z_mid
            if abs(error) < math.radians(0.005):
                break
        assert best is not None
        if self.strategy is Strategy.OPTIMAL:
            return self._optimal(peak, t_c, best)
        return best

    def _optimal(self, peak: Peak, t_c: float, guess: _Candidate) -> _Candidate:
        """Return the OCP's half-swing from t_c; the pumping candidate is guess and fallback."""
        assert self._nlp is not None and self._plan is not None
        nlp = self._nlp
        n = nlp.n
        prediction = guess.prediction
        s_c = _state_at(prediction, t_c)
        e_start = self._total_energy(s_c)
        e_rest = self._total_energy(np.array([0.0, 0.0, s_c[2], 0.0]))
        e_ref = max(e_start - e_rest, 1e-9)
        if guess.final:
            t_end = prediction.t_peak
            z_end, v_end = self.z_hold, 0.0
            next_side = -1.0 if peak.phi > 0.0 else 1.0
            e_aim = self._total_energy(np.array([next_side * self.aim, 0.0, self.z_hold, 0.0]))
            weights = (0.0, self.config.final_weight)
        else:
            # To the end of the pumping plan's move through the next peak, where it rests at
            # z_low: the OCP may then move the paddle across that peak too (both halves of
            # that move pump), and the pumping plan's next half-swing follows as the fallback.
            t_end = self._rest_after(guess.plan, prediction.t_peak) + _OCP_END_MARGIN_S
            z_end, v_end, _ = plan_state(guess.plan, t_end)
            e_aim = e_start
            weights = (1.0, 0.0)
        duration = t_end - t_c
        grid = self.config.time_grid_s
        if grid is not None:
            # Intervals on the grid: a pumping horizon ends later (the guess rests there), a
            # final one earlier (at rest before the peak).
            steps = duration / (n * grid)
            duration = n * grid * (math.floor(steps) if guess.final else math.ceil(steps))
            t_end = t_c + duration
            if not guess.final:
                z_end, v_end, _ = plan_state(guess.plan, t_end)
        if duration < 0.2:
            return guess
        p = np.concatenate([s_c, [duration, e_start, e_ref, z_end, v_end, e_aim, *weights]])
        x0 = self._nlp_guess(s_c, t_c, duration, guess.plan, n)
        self._counts['ocp_solves'] += 1
        solution, elapsed = nlp.solve(p, x0)
        self._ocp_time += elapsed
        if solution is None:
            self._counts['ocp_failures'] += 1
            return guess
        controls = solution[STATE_SIZE:n * _STAGE:_STAGE]
        h = duration / n
        knots = _Knots(t_c, float(s_c[2]), float(s_c[3]), self.config.time_grid_s)
        for u in controls:
            knots.piece(float(u), h)
        knots.z[-1], knots.v[-1] = z_end, v_end
        if guess.final:
            knots.hold_until(knots.end[0] + self.config.hold_after_s)
        else:
            knots.extend(guess.plan, guess.plan.end)
        plan = knots.plan()
        try:
            check_plan(self.params, plan, acceleration_reserve=self.config.acceleration_reserve,
                       stroke_reserve=self.config.stroke_reserve)
        except SwingUpError:
            self._counts['ocp_failures'] += 1
            return guess
        predicted = self._predict(peak, self._plan, plan)
        if predicted is None:
            self._counts['ocp_failures'] += 1
            return guess
        return _Candidate(plan, predicted, guess.final)

    def _nlp_guess(self, s_c: FloatArray, t_c: float, duration: float, plan: PaddlePlan,
                   n: int) -> FloatArray:
        """Return the NLP's starting point: the plan's u at the interval midpoints, RK4 states."""
        h = duration / n
        mids = t_c + (np.arange(n) + 0.5) * h
        index = np.clip(np.searchsorted(plan.t, mids, side='right') - 1, 0, plan.t.size - 1)
        u = np.clip(plan.z_ddot[index], -self.acceleration, self.acceleration)
        states = np.asarray(_chunk_function(self.params, n)(s_c, u[None, :], np.full((1, n), h)),
                            dtype=float)
        w = np.zeros(n * _STAGE + STATE_SIZE)
        w[0:STATE_SIZE] = s_c
        for k in range(n):
            w[k * _STAGE + STATE_SIZE] = u[k]
            w[(k + 1) * _STAGE:(k + 1) * _STAGE + STATE_SIZE] = states[:, k]
        return w

    def _total_energy(self, s: Sequence[float] | FloatArray) -> float:
        kinetic, potential = self._energy(np.asarray(s, dtype=float))
        return float(kinetic) + float(potential)


def _state_at(prediction: _Prediction, t: float) -> FloatArray:
    """Return the predicted state at t (linear between the prediction's samples)."""
    return np.array([np.interp(t, prediction.t, prediction.states[:, i])
                     for i in range(STATE_SIZE)])
