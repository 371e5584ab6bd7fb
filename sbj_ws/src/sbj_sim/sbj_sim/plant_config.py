"""How the simulated plant is set up: its errors, the servo, the sensors and the physics step.

Values only (frozen dataclasses that check themselves); the plant's parts read them. SI units
inside, degrees only where a name says `_deg`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from sbj_model.encoder import EncoderModel, LinearEncoderModel

from sbj_sim.ball import BallConfig

__all__ = [
    'Interpolation',
    'PlantConfig',
    'PlantConfigError',
    'PlantError',
    'PlantInputError',
    'PlantTimeError',
    'SensorConfig',
    'ServoModel',
]


class PlantError(Exception):
    """Base of every error the plant raises on purpose."""


class PlantConfigError(PlantError, ValueError):
    """A plant setting is unusable; the message names it and says what to give instead."""


class PlantTimeError(PlantError, ValueError):
    """A time outside what the plant can do (in the past, not on its clock)."""



class PlantInputError(PlantError, ValueError):
    """An input the plant cannot take (a push or a driven acceleration that is not finite)."""


@dataclasses.dataclass(frozen=True)
class ServoModel:
    """Second-order paddle servo: a = a_ff + wn^2 (p_sp - z) + 2 zeta wn (v_sp - v), limited.

    The servo's acceleration and stroke are limited by a second `PaddleLimiter` with the
    plant's limits (the motor cannot leave the stroke or exceed u_max); its clamps are counted
    apart from the command limiter's.

    Attributes:
        bandwidth_hz: natural frequency wn / (2 pi) [Hz].
        damping: damping ratio zeta [-].
        feedforward: add the setpoint's acceleration (then a feasible setpoint is followed
            exactly once the error is zero).

    """

    bandwidth_hz: float = 30.0
    damping: float = 0.9
    feedforward: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.bandwidth_hz) and self.bandwidth_hz > 0.0):
            raise PlantConfigError(f'ServoModel.bandwidth_hz = {self.bandwidth_hz} must be a '
                                   'positive number of Hz')
        if not (math.isfinite(self.damping) and self.damping > 0.0):
            raise PlantConfigError(f'ServoModel.damping = {self.damping} must be positive')


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """Encoders, their noise at the user edge, the sample rate and the velocity estimator.

    Attributes:
        rate_hz: sample rate; it must divide the physics rate [Hz].
        counts_per_rev: pendulum encoder resolution [counts/rev].
        angle_noise_deg: pendulum angle noise, 1 sigma, added before quantisation [deg].
        counts_per_meter: paddle (motor) encoder resolution [counts/m].
        paddle_noise_m: paddle position noise, 1 sigma, before quantisation [m].
        velocity_window: samples of the pendulum's VelocityEstimator fit.
        paddle_velocity_window: samples of the paddle's fit; shorter than the pendulum's,
            because the paddle's acceleration jumps (by up to 2 u_max) at the knots of the
            planner's motions and a long fit smears each jump.
        velocity_order: 1 (line) or 2 (quadratic) fit.
        exact_velocity: run VelocityEstimator.update sample by sample (10 us each) instead
            of its vectorised form (same fit, agrees to rounding).

    """

    rate_hz: float = 1000.0
    counts_per_rev: int = 2**16
    angle_noise_deg: float = 0.0
    counts_per_meter: int = 1_000_000
    paddle_noise_m: float = 0.0
    velocity_window: int = 40
    paddle_velocity_window: int = 10
    velocity_order: int = 2
    exact_velocity: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise PlantConfigError(f'SensorConfig.rate_hz = {self.rate_hz} must be positive')
        for name in ('angle_noise_deg', 'paddle_noise_m'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise PlantConfigError(f'SensorConfig.{name} = {value} must be finite and '
                                       '>= 0')

    def encoder(self) -> EncoderModel:
        """Return the pendulum encoder model, its noise converted to counts."""
        resolution = 2.0 * math.pi / self.counts_per_rev
        return EncoderModel(self.counts_per_rev,
                            noise_std_counts=math.radians(self.angle_noise_deg) / resolution)

    def paddle_encoder(self) -> LinearEncoderModel:
        """Return the paddle encoder model, its noise converted to counts."""
        return LinearEncoderModel(self.counts_per_meter,
                                  noise_std_counts=self.paddle_noise_m * self.counts_per_meter)



Interpolation = Literal['cubic', 'as_given']


@dataclasses.dataclass(frozen=True)
class PlantConfig:
    """How the plant is simulated.

    Attributes:
        physics_rate_hz: fixed RK4 step rate, at least 1000 [Hz].
        substeps: RK4 substeps per physics step.
        chunk_steps: most physics steps integrated by one CasADi call.
        jit: compile the RK4 step to C (gcc; about 5x faster integration).
        servo: None follows the limited setpoints exactly; a ServoModel follows them through
            a second-order servo.
        interpolation: 'cubic' samples every commanded trajectory by cubic Hermite of (z, z')
            (its knot accelerations dropped), which reproduces the planner's piecewise
            quadratic motions exactly; 'as_given' keeps quintic interpolation when
            accelerations are given.
        torque_noise_std: random pivot torque, constant over each physics step [N m].
        seed: seed of the torque and sensor noise generators (independent streams).
        sensors: encoders and sampling.
        ball: ball settings; None takes g, e_z, kappa and paddle_radius of the plant's
            parameters and a 60 mm ball.

    """

    physics_rate_hz: int = 1000
    substeps: int = 1
    chunk_steps: int = 250
    jit: bool = False
    servo: ServoModel | None = None
    interpolation: Interpolation = 'cubic'
    torque_noise_std: float = 0.0
    seed: int = 0
    sensors: SensorConfig = dataclasses.field(default_factory=SensorConfig)
    ball: BallConfig | None = None

    def __post_init__(self) -> None:
        if isinstance(self.physics_rate_hz, bool) or not isinstance(self.physics_rate_hz, int) \
                or self.physics_rate_hz < 1000:
            raise PlantConfigError(f'PlantConfig.physics_rate_hz = {self.physics_rate_hz!r} '
                                   'must be an integer of at least 1000 Hz')
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise PlantConfigError(f'PlantConfig.substeps = {self.substeps!r} must be an '
                                   'integer >= 1')
        if not isinstance(self.chunk_steps, int) or self.chunk_steps < 1:
            raise PlantConfigError(f'PlantConfig.chunk_steps = {self.chunk_steps!r} must be an '
                                   'integer >= 1')
        if self.interpolation not in ('cubic', 'as_given'):
            raise PlantConfigError(f'PlantConfig.interpolation = {self.interpolation!r}; '
                                   "choose 'cubic' or 'as_given'")
        if not (math.isfinite(self.torque_noise_std) and self.torque_noise_std >= 0.0):
            raise PlantConfigError(f'PlantConfig.torque_noise_std = {self.torque_noise_std} '
                                   'must be finite and >= 0 [N m]')
        ratio = self.physics_rate_hz / self.sensors.rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise PlantConfigError(f'sensor rate {self.sensors.rate_hz} Hz does not divide the '
                                   f'physics rate {self.physics_rate_hz} Hz; choose e.g. '
                                   f'{self.physics_rate_hz} or {self.physics_rate_hz / 2} Hz')
        if self.servo is not None and self.servo.bandwidth_hz > self.physics_rate_hz / 20.0:
            raise PlantConfigError(f'servo bandwidth {self.servo.bandwidth_hz} Hz is above '
                                   f'physics_rate_hz / 20 = {self.physics_rate_hz / 20.0} Hz, '
                                   'where the discrete servo stops being second order; lower '
                                   'it or raise the physics rate')

    @property
    def dt(self) -> float:
        """Return the physics step [s]."""
        return 1.0 / self.physics_rate_hz

    @property
    def sensor_every(self) -> int:
        """Return the physics steps per sensor sample."""
        return round(self.physics_rate_hz / self.sensors.rate_hz)
