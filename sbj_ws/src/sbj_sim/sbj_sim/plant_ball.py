"""The ball coupled to the plant's paddle: launched onto its nominal orbit, stepped with it.

The ball does not act back on the pendulum (the integrator knows nothing of it); it sees the
paddle's pose at both ends of every physics step, from sbj_model's
`paddle_kinematics` of the true states, evaluated for a whole chunk in one CasADi call.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from sbj_model import ModelParams, juggling_constants, paddle_kinematics
from sbj_model.model import STATE_SIZE

from sbj_sim.ball import (
    BallConfig,
    BallEvent,
    BallSimulator,
    BallState,
    DropEvent,
    ImpactEvent,
    PaddlePose,
    Phase,
    nominal_ball_state,
)
from sbj_sim.plant_integrator import MappedCall, MappedCalls

__all__ = ['BallCoupling', 'pose_function']

FloatArray = NDArray[np.float64]


def pose_function(params: ModelParams) -> ca.Function:
    """Return s[4] -> [x, y, vx, vy, theta, theta'] of the paddle centre (paddle_kinematics)."""
    s = ca.SX.sym('s', STATE_SIZE)
    centre, velocity, _normal, theta, theta_dot = paddle_kinematics(params)(s)
    return ca.Function('sbj_paddle_pose', [s], [ca.vertcat(centre, velocity, theta, theta_dot)])


class BallCoupling:
    """At most one ball on the paddle, and the impacts and drops of every ball launched.

    Args:
        params: the true robot's parameters (the ball's nominal orbit and the paddle's pose).
        config: ball settings; None takes g, e_z, kappa and paddle_radius of params and a
            60 mm ball.

    """

    def __init__(self, params: ModelParams, config: BallConfig | None) -> None:
        self.params = params
        self._config = config
        pose = pose_function(params)
        self._poses = MappedCalls(lambda n: MappedCall(pose.map(n), [(n, STATE_SIZE)], (n, 6)))
        self.ball: BallSimulator | None = None
        self.impacts = 0
        self.drops = 0

    def launch(self, now: float, first_impact_time: float, side: int, amplitude: float,
               flight_time: float | None) -> BallState:
        """Put a ball, at now [s], on its nominal trajectory to the impact at first_impact_time.

        side +1 is the impact at phi = +amplitude [rad]; flight_time defaults to t_F of the
        parameters at that amplitude. The ball replaces any earlier one.
        """
        if flight_time is None:
            flight_time = juggling_constants(self.params, float(amplitude)).flight_time
        config = self._config if self._config is not None \
            else BallConfig.from_params(self.params)
        state = nominal_ball_state(self.params, float(amplitude), float(flight_time),
                                   first_impact_time - now, radius=config.radius, side=side,
                                   impact_time=first_impact_time)
        state = dataclasses.replace(state, t=now)
        self.ball = BallSimulator(config, state)
        return state

    def remove(self) -> None:
        """Take the ball away (a hand catching it); its counts so far stay."""
        self.ball = None

    @property
    def in_play(self) -> bool:
        """Return whether a ball is launched and has not dropped (it needs stepping)."""
        return self.ball is not None and self.ball.phase is not Phase.DROPPED

    def step(self, t_start: float, start_state: FloatArray, times: FloatArray,
             states: FloatArray) -> list[BallEvent]:
        """Step the ball over the physics steps ending at times; return its events in order.

        start_state is the true state at t_start [s], states [n, 4] those at times [n]; the
        ball stops being stepped once it has dropped (none in play: no events).
        """
        ball = self.ball
        n = times.size
        if n == 0 or ball is None or not self.in_play:
            return []
        call = self._poses.get(n + 1)
        s = call.inputs[0]
        s[0] = start_state
        s[1:] = states
        call.evaluate()
        poses = [PaddlePose(*row) for row in call.output.tolist()]
        t_list = [t_start, *times.tolist()]
        events: list[BallEvent] = []
        step = ball.step
        for i in range(n):
            found = step(t_list[i], t_list[i + 1], (poses[i], poses[i + 1]))
            if found:
                events.extend(found)
                if ball.phase is Phase.DROPPED:
                    break
        self.impacts += sum(isinstance(e, ImpactEvent) for e in events)
        self.drops += sum(isinstance(e, DropEvent) for e in events)
        return events
