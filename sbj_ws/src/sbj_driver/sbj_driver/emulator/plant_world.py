"""The sbj_sim plant as the emulator's world: the pendulum swings under the axis' actual motion.

Each SYNC period the emulated axis reports where it got to, having moved at constant
acceleration over the period (a `sbj_model.limits` step); `PlantWorld.advance` drives the
plant's paddle with that acceleration (`Plant.advance_driven`: the plant's command limiter,
servo and sensors are bypassed, the motion is the axis') and the plant integrates the
pendulum, and with a ball launched the ball on the moving paddle, over the period.

Cost: about 20 us of Python a 1 ms period (180 us through `advance_steps`, measured), in the
CAN cycle's process only, never in the ROS process (docs/driver.md).
"""

from __future__ import annotations

from collections.abc import Sequence
import math

from sbj_model import ModelParams
from sbj_sim.plant import Plant, PlantConfig, SensorConfig

from sbj_driver.emulator.world import BallSnapshot

__all__ = ['PlantWorld']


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

    def pendulum_angle(self, after_s: float = 0.0) -> float:
        """Return the pendulum angle after_s [s] after now (within a period) [rad].

        At its rate: over a period the curvature's part is 3e-6 rad, below a count.
        """
        state = self.plant.state
        return float(state[0] + state[1] * after_s) if after_s else float(state[0])

    def advance(self, motion: Sequence[tuple[float, float]]) -> None:
        """Advance one period per entry of the axis' (z, z') at the end of that period.

        Period by period: the plant builds a CasADi function per chunk length on first use,
        so only the one for a single period is ever built (at construction).
        """
        for state in motion:
            self._advance_one(state)

    def _advance_one(self, state: tuple[float, float]) -> None:
        # The axis moved at constant acceleration over the period: drive the plant so.
        a = (state[1] - self._paddle[1]) / self.period_s
        self.plant.advance_driven(a, self._substeps)
        self._paddle = state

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
