"""The juggling cycle, pure: the nominal impact schedule and the paddle plan between impacts.

Timeline of one half-swing, impact k at t_k on side s_k (LEFT: phi = +Phi):
  t_k - tau .. t_k + tau      striking motion, paddle acceleration -g/2 (around impact k)
  t_k + tau .. t_k+1 - tau    the transition chosen from the deviation measured at t_k
  t_k+1 = t_k + t_F           the next nominal impact, on side -s_k
A plan published after the deviation at t_k covers the transition, the next strike, and as a
fallback the nominal transition and strike after that: if the next answer is lost, the paddle
still has a command for a whole further half-swing.

Paddle motions are piecewise quadratic (piecewise-constant acceleration), so a plan is knots
(t, z, z', z'') with z'' the acceleration on the interval that starts at the knot; cubic
Hermite interpolation of (z, z') between knots reproduces them exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import math

import numpy as np
from sbj_model import ModelParams
from sbj_model.juggling import JugglingConstants, striking_acceleration

from sbj_planner.deviation import LEFT, RIGHT, Deviation
from sbj_planner.ladder import AmplitudeLadder
from sbj_planner.table_store import TableEntry

#: The interval (23) of the paper: |delta_phi| <= 0.5 deg, |delta_phi_dot| <= 3 deg/s.
INTERVAL_23 = (math.radians(0.5), math.radians(3.0))


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


@dataclass(frozen=True)
class ScheduledImpact:
    """One nominal impact: index since juggling started, absolute time [s], side, amplitude."""

    index: int
    time: float
    side: int
    amplitude: float


@dataclass(frozen=True)
class PaddlePlan:
    """Knots of a paddle motion: absolute t [s], z [m], z' [m/s], z'' [m/s^2] on [t_k, t_k+1)."""

    t: np.ndarray
    z: np.ndarray
    z_dot: np.ndarray
    z_ddot: np.ndarray

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        if n < 2 or any(a.shape != (n,) for a in (self.z, self.z_dot, self.z_ddot)):
            raise ValueError('a paddle plan needs at least two knots and equal-length arrays')
        if not np.all(np.diff(self.t) > 0.0):
            raise ValueError('paddle plan times must increase strictly')

    @property
    def start(self) -> float:
        """Return the absolute start time [s]."""
        return float(self.t[0])

    @property
    def end(self) -> float:
        """Return the absolute end time [s]."""
        return float(self.t[-1])

    def then(self, other: PaddlePlan) -> PaddlePlan:
        """Return this plan followed by one that starts where this one ends."""
        # Message stamps round to nanoseconds: a microsecond is still the same instant here.
        if abs(other.start - self.end) > 1e-6:
            raise ValueError(f'plans do not join: {self.end:.6f} s vs {other.start:.6f} s')
        return PaddlePlan(
            np.concatenate([self.t, other.t[1:]]), np.concatenate([self.z, other.z[1:]]),
            np.concatenate([self.z_dot, other.z_dot[1:]]),
            np.concatenate([self.z_ddot[:-1], other.z_ddot]))


def strike_plan(params: ModelParams, constants: JugglingConstants, t_from: float,
                t_to: float, t_impact: float) -> PaddlePlan:
    """Return the striking motion around t_impact, restricted to [t_from, t_to]."""
    u = striking_acceleration(params)
    z_i, v_i = params.z_p_impact, constants.paddle_velocity_at_impact
    knots = np.array(sorted({t_from, t_to} | ({t_impact} if t_from < t_impact < t_to
                                               else set())))
    dt = knots - t_impact
    return PaddlePlan(knots, z_i + v_i * dt + 0.5 * u * dt**2, v_i + u * dt,
                      np.full(knots.shape, u))


def transition_plan(entry: TableEntry, start: float, end_acceleration: float) -> PaddlePlan:
    """Return a table entry's paddle motion from start; the last knot takes the next strike's u."""
    return PaddlePlan(start + entry.t, entry.states[:, 2].copy(), entry.states[:, 3].copy(),
                      np.append(entry.controls, end_acceleration))


@dataclass(frozen=True)
class TransitionRequest:
    """What to ask the tables for after an impact: deviation against the active amplitude."""

    impact: ScheduledImpact
    amplitude: float
    side: int
    delta_phi: float
    delta_phi_dot: float


@dataclass(frozen=True)
class CyclePlan:
    """The commander's output after one impact: the paddle plan and the next impact."""

    paddle: PaddlePlan
    next_impact: ScheduledImpact
    used_fallback: bool


@dataclass
class JugglingCycle:
    """Owns the schedule: which impact comes next, at which amplitude, with which motion."""

    params: ModelParams
    ladder: AmplitudeLadder
    constants_of: Callable[[float], JugglingConstants]
    nominal_of: Callable[[float], TableEntry]
    target_amplitude: float
    step_interval: int = 10
    step_rungs: int = 1
    bias_gain: float = 0.0
    active_amplitude: float = field(init=False)
    bias: tuple[float, float] = field(default=(0.0, 0.0), init=False)
    impacts_since_step: int = field(default=0, init=False)
    impact_count: int = field(default=0, init=False)
    fallbacks: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        reason = self.set_target(self.target_amplitude)
        if reason is not None:
            raise ValueError(reason)
        self.active_amplitude = self.target_amplitude

    def set_target(self, amplitude: float) -> str | None:
        """Set a new target amplitude; return the reason if refused."""
        rung = self.ladder.index(amplitude) if math.isfinite(amplitude) else None
        if rung is None:
            return self.ladder.why_not(amplitude)
        self.target_amplitude = self.ladder.amplitudes[rung]
        return None

    def first_impact(self, time: float, side: int) -> ScheduledImpact:
        """Return the first nominal impact, aligned to the measured pendulum."""
        if side not in (LEFT, RIGHT):
            raise ValueError(f'side must be LEFT (1) or RIGHT (-1), got {side}')
        self.impact_count = 0
        self.impacts_since_step = 0
        return ScheduledImpact(0, time, side, self.active_amplitude)

    def request_for(self, impact: ScheduledImpact, deviation: Deviation) -> TransitionRequest:
        """Count the impact, step the amplitude if due, return the transition to ask for.

        After a step the deviation is re-measured against the new amplitude, as the paper does
        when it activates the new table.

        With bias_gain > 0 (beyond the paper) the request adds an integral of the deviations:
        a table entry is exact for the planning model, so a model error leaves the same
        deviation after every half-swing; asking for the entry of (deviation + bias) cancels
        it. Only deviations inside the interval (23) are integrated (a push does not wind the
        integral up), and the bias stays inside (23).
        """
        self.impact_count = impact.index + 1
        self.impacts_since_step += 1
        if (self.impacts_since_step >= self.step_interval
                and self.active_amplitude != self.target_amplitude):
            self.active_amplitude = self.ladder.step_toward(
                self.active_amplitude, self.target_amplitude, self.step_rungs)
            self.impacts_since_step = 0
        if (self.bias_gain > 0.0 and math.isfinite(deviation.sample_gap)
                and abs(deviation.delta_phi) <= INTERVAL_23[0]
                and abs(deviation.delta_phi_dot) <= INTERVAL_23[1]):
            self.bias = (
                _clip(self.bias[0] + self.bias_gain * deviation.delta_phi, INTERVAL_23[0]),
                _clip(self.bias[1] + self.bias_gain * deviation.delta_phi_dot, INTERVAL_23[1]))
        return TransitionRequest(
            impact=impact, amplitude=self.active_amplitude, side=impact.side,
            delta_phi=deviation.delta_phi + impact.amplitude - self.active_amplitude
            + self.bias[0],
            delta_phi_dot=deviation.delta_phi_dot + self.bias[1])

    def transition_start(self, impact: ScheduledImpact) -> float:
        """Return when the transition after an impact starts: tau after it."""
        return impact.time + self.params.tau

    def plan(self, request: TransitionRequest, transition: PaddlePlan | None) -> CyclePlan:
        """Compose transition + next strike + a nominal fallback half-swing after it.

        transition None (late or failed answer) means the nominal transition, counted. Only
        the paddle part of a table entry matters here, and that is the same for both sides.
        """
        params, tau = self.params, self.params.tau
        impact, amplitude = request.impact, request.amplitude
        constants = self.constants_of(amplitude)
        u = striking_acceleration(params)
        used_fallback = transition is None
        if transition is None:
            self.fallbacks += 1
            transition = transition_plan(self.nominal_of(amplitude),
                                         self.transition_start(impact), u)
        t_next = impact.time + constants.flight_time
        t_after = t_next + constants.flight_time
        plan = transition.then(strike_plan(params, constants, t_next - tau, t_next + tau,
                                           t_next))
        plan = plan.then(transition_plan(self.nominal_of(amplitude), t_next + tau, u))
        plan = plan.then(strike_plan(params, constants, t_after - tau, t_after + tau, t_after))
        next_impact = ScheduledImpact(impact.index + 1, t_next, -impact.side, amplitude)
        return CyclePlan(plan, next_impact, used_fallback)
