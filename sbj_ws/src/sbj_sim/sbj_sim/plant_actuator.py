"""The plant's paddle drive: commanded trajectories, the driver's limiter, and the servo.

For every physics step ending at t_k the paddle reference at t_k (the `TrajectoryBuffer` of
commanded `PaddleTrajectory`s, or none: stale) goes through `sbj_model.limits.PaddleLimiter`,
the driver's limiter, which returns the setpoint (p_k, v_k) and the step acceleration a_k,
clamped and counted by reason. Exact following (default): the paddle state at t_k is that
setpoint. With a `ServoModel` a second-order servo follows the setpoints instead, through a
second limiter (the motor's own limits). Either way the paddle's acceleration over a step is
constant, which is what the integrator needs. The limiters are stateful, so this runs in a
Python loop over the steps.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sbj_model.limits import LimiterState, LimiterStats, LimitReason, PaddleLimiter, PaddleLimits
from sbj_model.trajectory import PaddleTrajectory, TrajectoryBuffer

from sbj_sim.plant_config import PlantConfig

__all__ = ['ActuatorSteps', 'PaddleActuator']

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_NO_REASON = LimitReason.NONE


class ActuatorSteps(NamedTuple):
    """The paddle over n steps: where it is at each step's end and how the limiters clamped.

    positions [m], velocities [m/s] at the end of each step and accelerations [m/s^2] over it
    are the paddle's own (the setpoints', or the servo's with a ServoModel); setpoints [n, 3]
    are the command limiter's (position, velocity, step acceleration); reasons and
    servo_reasons the LimitReason values of the two limiters (zeros without a servo).
    """

    positions: list[float]
    velocities: list[float]
    accelerations: list[float]
    setpoints: FloatArray
    reasons: IntArray
    servo_reasons: IntArray


class PaddleActuator:
    """The commanded trajectories, the command limiter and (optionally) the servo of the paddle.

    Args:
        limits: the robot's stroke, speed and acceleration limits (both limiters use them).
        paddle: the paddle's state at the start (it must be able to stop inside the stroke).
        config: the plant's settings (its step, interpolation and servo).

    """

    def __init__(self, limits: PaddleLimits, paddle: LimiterState, config: PlantConfig) -> None:
        self._dt = config.dt
        self._cubic = config.interpolation == 'cubic'
        self._buffer = TrajectoryBuffer()
        self._limiter = PaddleLimiter(limits, paddle)
        servo = config.servo
        self._servo_limiter = PaddleLimiter(limits, paddle) if servo is not None else None
        self._servo_gains = (0.0, 0.0, 0.0)  # (kp, kd, feedforward)
        if servo is not None:
            wn = 2.0 * math.pi * servo.bandwidth_hz
            self._servo_gains = (wn * wn, 2.0 * servo.damping * wn,
                                 1.0 if servo.feedforward else 0.0)

    @property
    def limiter_stats(self) -> LimiterStats:
        """Return the command limiter's running statistics."""
        return self._limiter.stats

    @property
    def servo_stats(self) -> LimiterStats | None:
        """Return the servo limiter's running statistics, or None without a servo."""
        return None if self._servo_limiter is None else self._servo_limiter.stats

    def command(self, trajectory: PaddleTrajectory, now: float) -> None:
        """Queue a paddle trajectory beginning at or after now [s] (see TrajectoryBuffer.accept).

        With interpolation 'cubic' a trajectory with accelerations is rebuilt without them:
        PaddleTrajectory interpolates quintic when accelerations are given, which does not
        reproduce a piecewise-quadratic motion whose acceleration jumps at the knots.

        Raises:
            sbj_model.trajectory.TrajectoryRejectedError: it begins before now.

        """
        if self._cubic and trajectory.quintic:
            trajectory = PaddleTrajectory(trajectory.start_time_s, trajectory.t,
                                          trajectory.positions, trajectory.velocities)
        self._buffer.accept(trajectory, now)

    def clear(self) -> None:
        """Drop every queued trajectory: the limiter brakes the paddle to a hold."""
        self._buffer.clear()

    def reference(self, times: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Return the commanded z_p [m], z_p' [m/s] at times [s]; NaN where none covers them."""
        z, v, _ = self._buffer.sample_many(times)
        return z, v

    def steps(self, times: FloatArray, paddle: tuple[float, float]) -> ActuatorSteps:
        """Run the limiter (and the servo) over the steps ending at times; paddle: (z, z') now."""
        start = (self._limiter.state.position, self._limiter.state.velocity)
        pos, vel, acc, reasons = self._setpoints(times)
        setpoints = np.column_stack([pos, vel, acc]) if times.size else np.zeros((0, 3))
        servo_reasons = [0] * times.size
        if self._servo_limiter is not None:
            pos, vel, acc, servo_reasons = self._servo(self._servo_limiter, pos, vel, acc,
                                                       paddle, start)
        return ActuatorSteps(pos, vel, acc, setpoints, np.asarray(reasons, dtype=np.int64),
                             np.asarray(servo_reasons, dtype=np.int64))

    def driven_to(self, paddle: LimiterState) -> None:
        """Start both limiters from where the paddle was driven to from outside."""
        self._limiter.reset(paddle)
        if self._servo_limiter is not None:
            self._servo_limiter.reset(paddle)

    def _setpoints(self, times: FloatArray
                   ) -> tuple[list[float], list[float], list[float], list[int]]:
        """Run the command limiter over steps ending at times: positions, velocities, accel."""
        n = times.size
        dt = self._dt
        z_ref, v_ref = self.reference(times)
        targets = z_ref.tolist()
        speeds = v_ref.tolist()
        step = self._limiter.step
        pos = [0.0] * n
        vel = [0.0] * n
        acc = [0.0] * n
        reasons = [0] * n
        for i in range(n):
            target = targets[i]
            # NaN: no trajectory covers the time (stale).
            sp = step(target, dt, speeds[i]) if target == target else step(None, dt)
            pos[i] = sp.position
            vel[i] = sp.velocity
            acc[i] = sp.acceleration
            if sp.reason is not _NO_REASON:
                reasons[i] = sp.reason.value
        return pos, vel, acc, reasons

    def _servo(self, limiter: PaddleLimiter, pos: list[float], vel: list[float],
               acc: list[float], paddle: tuple[float, float], start: tuple[float, float]
               ) -> tuple[list[float], list[float], list[float], list[int]]:
        """Follow the setpoints with the servo from paddle; start: the setpoint before them."""
        kp, kd, ff = self._servo_gains
        dt = self._dt
        step = limiter.step
        n = len(pos)
        z, v = paddle
        p_sp, v_sp = start
        out_z = [0.0] * n
        out_v = [0.0] * n
        out_a = [0.0] * n
        reasons = [0] * n
        for i in range(n):
            a = ff * acc[i] + kp * (p_sp - z) + kd * (v_sp - v)
            motor = step(z + (v + 0.5 * a * dt) * dt, dt, v + a * dt)
            z, v = motor.position, motor.velocity
            out_z[i], out_v[i], out_a[i] = z, v, motor.acceleration
            if motor.reason is not _NO_REASON:
                reasons[i] = motor.reason.value
            p_sp, v_sp = pos[i], vel[i]
        return out_z, out_v, out_a, reasons
