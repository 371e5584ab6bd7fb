"""Start-up: find the pendulum's peak and plan the approach to the first strike (pure)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sbj_model import (
    ModelParams,
    integrate_constant_control,
    juggling_constants,
    striking_acceleration,
    transition_problem,
)

from sbj_planner.cycle import PaddlePlan, ScheduledImpact, strike_plan
from sbj_planner.deviation import LEFT, RIGHT, StateSample
from sbj_planner.errors import ApproachError


@dataclass(frozen=True)
class Peak:
    """A turning point of the pendulum: time [s], side, angle [rad]."""

    t: float
    side: int
    phi: float


class PeakDetector:
    """Finds turning points (phi' changing sign) in a stream of samples.

    A turning point counts only after phi' kept one sign for min_run_s: a real peak ends a
    half-swing, while the start of a release from rest, or encoder noise near rest, flips
    the sign of the estimated phi' after a sample or two.
    """

    def __init__(self, min_amplitude: float, min_run_s: float = 0.2) -> None:
        self.min_amplitude = min_amplitude
        self.min_run_s = min_run_s
        self._last: StateSample | None = None
        self._run_start: float | None = None

    def add(self, sample: StateSample) -> Peak | None:
        """Feed one sample; return the peak it completes, if any."""
        last, self._last = self._last, sample
        if last is None or sample.t <= last.t:
            self._run_start = sample.t if last is None else self._run_start
            return None
        if last.phi_dot == sample.phi_dot or (last.phi_dot > 0.0) == (sample.phi_dot > 0.0):
            return None
        run_start, self._run_start = self._run_start, sample.t
        if run_start is None or last.t - run_start < self.min_run_s:
            return None
        s = last.phi_dot / (last.phi_dot - sample.phi_dot)
        t = last.t + s * (sample.t - last.t)
        phi = last.phi + s * (sample.phi - last.phi)
        if abs(phi) < self.min_amplitude:
            return None
        return Peak(t, LEFT if phi > 0.0 else RIGHT, phi)


@dataclass(frozen=True)
class Approach:
    """The first impact and the paddle motion that reaches its strike."""

    first_impact: ScheduledImpact
    transition: PaddlePlan
    predicted_error: tuple[float, float]

    def paddle_plan(self, params: ModelParams, hold_from: float) -> PaddlePlan:
        """Return hold (from hold_from) + approach + the first strike.

        The axis is never left without a command until the first deviation is answered.
        """
        start = self.transition.start
        hold = PaddlePlan(np.array([min(hold_from, start - 1e-3), start]),
                          np.full(2, self.transition.z[0]), np.zeros(2), np.zeros(2))
        first, tau = self.first_impact, params.tau
        constants = juggling_constants(params, first.amplitude)
        return hold.then(self.transition).then(strike_plan(
            params, constants, first.time - tau, first.time + tau, first.time))


def plan_approach(params: ModelParams, amplitude: float, peak: Peak,
                  peak_state: np.ndarray, *, n_intervals: int = 60,
                  solver: str = 'fatrop') -> Approach:
    """Plan from a measured peak to a first strike one period later, on the same side.

    The pendulum swings freely (paddle held) for t_F + tau after the peak; from the predicted
    state there the relaxed problem (27) moves the paddle from rest to the strike's start
    state while pulling the pendulum toward the nominal swing. One full half-swing of slack
    leaves the solver a whole second, however loaded the machine.
    """
    constants = juggling_constants(params, amplitude)
    tau = params.tau
    free = integrate_constant_control(params, peak_state, 0.0,
                                      constants.flight_time + tau)
    start = free.states[-1].copy()
    # The problem is written for the swing from the LEFT; mirror a swing from the right.
    side_after = -peak.side
    if side_after == RIGHT:
        start[0:2] *= -1.0
    problem = transition_problem(params, amplitude, relaxed=True, n_intervals=n_intervals,
                                 solver=solver)  # type: ignore[arg-type]
    solution = problem.solve(start)
    if not solution.success:
        raise ApproachError(f'the approach problem did not solve ({solution.return_status})')
    t0 = peak.t + constants.flight_time + tau
    first = ScheduledImpact(0, peak.t + 2.0 * constants.flight_time, peak.side, amplitude)
    plan = PaddlePlan(t0 + solution.t, solution.states[:, 2].copy(),
                      solution.states[:, 3].copy(),
                      np.append(solution.controls, striking_acceleration(params)))
    return Approach(first, plan, solution.final_error)
