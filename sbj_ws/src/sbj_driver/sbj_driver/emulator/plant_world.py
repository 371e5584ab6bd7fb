"""The sbj_sim plant as the emulator's world: the pendulum swings under the axis' actual motion.

Each SYNC period the emulated axis reports where it got to; `PlantWorld.advance` commands the
plant a `PaddleTrajectory` through those states (cubic Hermite of (z, z'), which reproduces the
axis' constant-acceleration periods exactly, so the plant's own limiter follows it without a
clamp) and advances the plant over the periods. The plant integrates the pendulum with that
paddle motion and, with a ball launched, the ball on the moving paddle.

Cost: about 0.2 ms of Python a 1 ms period (one plant chunk of one step), which is why the
emulator runs in the CAN cycle's process only, never in the ROS process (docs/driver.md).
"""

from __future__ import annotations

from collections.abc import Sequence
import math

import numpy as np
from sbj_model import ModelParams
from sbj_model.trajectory import PaddleTrajectory
from sbj_sim.plant import Plant, PlantConfig, SensorConfig

from sbj_driver.emulator.world import BallSnapshot

__all__ = ['PlantWorld']

_EXTEND = 1e-3
"""The last knot is extended by this fraction of a period, extrapolated: the plant's step
times are computed as t0 + k / rate and may exceed the knot's sum by an ulp."""


class PlantWorld:
    """The sbj_sim `Plant` advanced period by period with the emulated axis as its paddle.

    Args:
        params: the true robot's parameters.
        period_s: the SYNC period [s]; the plant steps at the multiple of the cycle rate that
            reaches 1 kHz.
        start_amplitude_rad: the pendulum is released at rest at +amplitude.
        paddle_m: the paddle's start position [m] (the axis' start).
        t0: world time at the start [s].

    """

    def __init__(self, params: ModelParams, period_s: float, *, start_amplitude_rad: float,
                 paddle_m: float, t0: float = 0.0) -> None:
        rate = round(1.0 / period_s)
        self._substeps = max(1, math.ceil(1000 / rate))
        self.period_s = period_s
        config = PlantConfig(physics_rate_hz=rate * self._substeps, chunk_steps=250,
                             sensors=SensorConfig(rate_hz=float(rate * self._substeps)))
        # Released one period before t0: the first advance below builds the plant's CasADi
        # chunk function for one period (milliseconds), which must not happen inside a SYNC.
        self.plant = Plant(params, config, initial_state=[start_amplitude_rad, 0.0, paddle_m, 0.0],
                           t0=t0 - period_s)
        self.params = params
        self._paddle = (float(paddle_m), 0.0)
        # A ball far from the paddle for that step builds the ball's pose function as well.
        self.plant.launch_ball(self.plant.t + 1.0, 1, 0.35, flight_time=0.95)
        self.advance([(float(paddle_m), 0.0)])
        self.plant.remove_ball()

    @property
    def t(self) -> float:
        """Return the plant time [s]."""
        return self.plant.t

    def pendulum_angle(self) -> float:
        """Return the pendulum angle now [rad]."""
        return float(self.plant.state[0])

    def advance(self, motion: Sequence[tuple[float, float]]) -> None:
        """Advance one period per entry of the axis' (z, z') at the end of that period.

        Period by period: the plant builds a CasADi function per chunk length on first use,
        so only the one for a single period is ever built (at construction).
        """
        for state in motion:
            self._advance_one(state)

    def _advance_one(self, state: tuple[float, float]) -> None:
        period = self.period_s
        z0, v0 = self._paddle
        z1, v1 = state
        a = (v1 - v0) / period  # constant over the period
        h = (1.0 + _EXTEND) * period
        plant = self.plant
        # The knot at h > period is the same quadratic extrapolated: sampled at the period's end
        # the cubic Hermite gives (z1, v1) exactly.
        plant.command(PaddleTrajectory(plant.t, np.array([0.0, h]),
                                       np.array([z0, z0 + (v0 + 0.5 * a * h) * h]),
                                       np.array([v0, v0 + a * h])))
        plant.advance_steps(self._substeps)
        self._paddle = (z1, v1)

    def launch_ball(self, first_impact_time: float, side: int, amplitude_rad: float,
                    flight_time_s: float | None = None) -> None:
        """Put a ball on its nominal orbit for an impact at first_impact_time [s, world clock].

        flight_time_s: the nominal flight (computing it here takes 10 ms, too long in a SYNC).
        """
        self.plant.launch_ball(first_impact_time, side, amplitude_rad, flight_time=flight_time_s)

    def ball(self) -> BallSnapshot | None:
        """Return the ball now, or None before a launch."""
        ball = self.plant.ball
        if ball is None:
            return None
        state = ball.state
        return BallSnapshot(state.t, state.x, state.y, state.vx, state.vy, int(ball.phase),
                            ball.impacts)
