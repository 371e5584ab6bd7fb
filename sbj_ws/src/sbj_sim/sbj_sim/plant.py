"""The simulated SBJ plant: the "true" robot that the controller is judged on.

Pure (numpy, casadi, sbj_model, sbj_sim.ball): no rclpy. SI units inside; degrees only where a
name says `_deg`. The state is s = [phi, phi', z_p, z_p'] as in sbj_model.

What happens in one physics step k, from t_k-1 to t_k = t0 + k / physics_rate_hz:

1. The paddle reference at t_k (a `TrajectoryBuffer` of `PaddleTrajectory`s, or none: stale)
   goes through `sbj_model.limits.PaddleLimiter`, the driver's limiter; it returns the setpoint
   (p_k, v_k) and the step acceleration a_k, clamped and counted by reason.
2. Exact following (default): the paddle state at t_k is that setpoint. With a `ServoModel` a
   second-order servo with bandwidth and damping follows the setpoints instead, through a
   second limiter (the motor's own limits). Either way z_p is piecewise quadratic and the
   acceleration over the step is constant, so the pendulum is integrated by RK4 with that u
   from the paddle state at t_k-1: z_p and the pendulum see the same motion.
3. The pivot torque (manual, the swing-up controller and random noise) is held over the step
   and enters as tau / M(phi, z_p), M the generalised inertia (`pivot_inertia`).
4. The ball (optional) is stepped with the paddle poses at both ends of the step.
5. At every sensor sample the encoders quantise the true angle and paddle position (noise at
   the user edge in deg and m) and velocities are estimated from those samples with
   `sbj_model.encoder.VelocityEstimator`, as the driver does.

Speed: `Plant.advance` does step 1 in a Python loop (the limiter is stateful), then one call of
a CasADi `mapaccum` over the whole chunk (step 2 and 3), then the ball, then the sensors
vectorised. Pushes, and the swing-up controller's torque updates, end a chunk.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator, Mapping, Sequence
import dataclasses
import difflib
import enum
import functools
import math
import os
import time
from typing import Any, Literal, NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from sbj_model import (
    FIELD_NAMES,
    ModelParams,
    NominalTrajectory,
    dynamics,
    energy_function,
    juggling_constants,
    load_params,
    paddle_kinematics,
    scaled,
)
from sbj_model.encoder import (
    EncoderModel,
    LinearEncoderModel,
    Quantizer,
    VelocityEstimator,
)
from sbj_model.errors import ParameterError
from sbj_model.limits import (
    LimiterState,
    LimiterStats,
    LimitReason,
    PaddleLimiter,
    PaddleLimits,
    is_recoverable,
)
from sbj_model.model import STATE_SIZE, rk4_expression
from sbj_model.trajectory import PaddleTrajectory, TrajectoryBuffer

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

__all__ = [
    'LIMIT_REASONS',
    'AppliedPush',
    'BlockVelocityEstimator',
    'Measurement',
    'Measurements',
    'Plant',
    'PlantConfig',
    'PlantConfigError',
    'PlantError',
    'PlantSummary',
    'PlantTimeError',
    'SampleBlock',
    'SensorConfig',
    'ServoModel',
    'SwingUpConfig',
    'SwingUpStatus',
    'measure_many',
    'nominal_paddle_trajectory',
    'parse_scale',
    'pendulum_step',
    'pivot_inertia',
    'plant_params',
    'pose_function',
    'reason_counts',
    'torque_dynamics',
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Single limiter reasons in reporting order (LimitReason is a Flag; a step may carry several).
LIMIT_REASONS: tuple[LimitReason, ...] = (
    LimitReason.POSITION,
    LimitReason.VELOCITY,
    LimitReason.ACCELERATION,
    LimitReason.NON_FINITE,
    LimitReason.STALE,
)
_NO_REASON = LimitReason.NONE
_TIME_TOL_STEPS = 1e-6  # a time within a millionth of a step of a boundary is on it
_MAX_CACHED_CHUNK_FUNCTIONS = 128


class PlantError(Exception):
    """Base of every error the plant raises on purpose."""


class PlantConfigError(PlantError, ValueError):
    """A plant setting is unusable; the message names it and says what to give instead."""


class PlantTimeError(PlantError, ValueError):
    """A time outside what the plant can do (in the past, not on its clock)."""


# --------------------------------------------------------------------------------------------
# Parameters of the "true" robot


def parse_scale(text: str) -> dict[str, float]:
    """Return per-parameter scale factors from text like 'm1=1.05,c_d=0.95'.

    Items are separated by commas, whitespace around names and numbers is ignored and an empty
    text gives no factors. Names are the fields of `sbj_model.ModelParams`; factors must be
    finite and not negative (0 is allowed: c_d=0 removes the damping).

    Raises:
        PlantConfigError: an empty item, an item without '=', an unknown or repeated name,
            or a factor that is not a finite non-negative number.

    """
    factors: dict[str, float] = {}
    if not text.strip():
        return factors
    items = text.split(',')
    for index, raw in enumerate(items, start=1):
        item = raw.strip()
        where = f'scale item {index} of {len(items)} in {text!r}'
        if not item:
            raise PlantConfigError(f'{where} is empty; remove the extra comma (write '
                                   "'name=factor,name=factor')")
        name, sep, value = (part.strip() for part in item.partition('='))
        if not sep:
            raise PlantConfigError(f'{where} ({item!r}) has no "="; write name=factor, e.g. '
                                   "'m1=1.05'")
        if name not in FIELD_NAMES:
            close = difflib.get_close_matches(name, FIELD_NAMES, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ''
            raise PlantConfigError(f"{where}: unknown parameter '{name}'{hint}; the valid "
                                   f'names are {", ".join(FIELD_NAMES)}')
        if name in factors:
            raise PlantConfigError(f"{where}: parameter '{name}' is scaled twice; give each "
                                   'name once')
        try:
            factor = float(value)
        except ValueError:
            raise PlantConfigError(f"{where}: factor {value!r} of '{name}' is not a number; "
                                   "write e.g. '1.05'") from None
        if not (math.isfinite(factor) and factor >= 0.0):
            raise PlantConfigError(f"{where}: factor {value!r} of '{name}' must be a finite "
                                   'number >= 0')
        factors[name] = factor
    return factors


def plant_params(params_file: str | os.PathLike[str] | None = None,
                 scale: str | Mapping[str, float] = '') -> ModelParams:
    """Return the true robot's parameters: a file (None: the nominal one) times scale factors.

    Raises:
        PlantConfigError: the scale text is malformed, or the scaled set is not valid.
        sbj_model.ParameterError: the file cannot be read or is not a valid parameter file.

    """
    params = load_params(params_file)
    factors = parse_scale(scale) if isinstance(scale, str) else dict(scale)
    if not factors:
        return params
    try:
        return scaled(params, **factors)
    except ParameterError as err:
        raise PlantConfigError(f'the scale factors {factors} give an invalid parameter set: '
                               f'{err}') from None


# --------------------------------------------------------------------------------------------
# The pivot torque input. TODO(lead): move to sbj_model (it has no torque input yet).


@functools.lru_cache(maxsize=64)
def pivot_inertia(params: ModelParams) -> ca.Function:
    """Return M(phi, z_p) [kg m^2]: the generalised inertia of phi, 2 E_kin at phi' = 1, z_p' = 0.

    The kinetic energy is a quadratic form in (phi', z_p'), so M is its phi'-phi' entry, the
    coefficient of phi'' in Lagrange's equation (3): a torque tau on phi adds tau / M to phi''.
    """
    # TODO(lead): move to sbj_model (juggling._energy_profile builds the same for a locked paddle).
    phi = ca.SX.sym('phi')
    z_p = ca.SX.sym('z_p')
    kinetic, _ = energy_function(params)(ca.vertcat(phi, 1.0, z_p, 0.0))
    return ca.Function('sbj_pivot_inertia', [phi, z_p], [2.0 * kinetic], ['phi', 'z_p'], ['M'])


@functools.lru_cache(maxsize=64)
def torque_dynamics(params: ModelParams) -> ca.Function:
    """Return f_s with a pivot torque: (s[4], u, tau [N m]) -> f_s(s, u) + [0, tau / M, 0, 0]."""
    # TODO(lead): move to sbj_model as the model's torque input.
    s = ca.SX.sym('s', STATE_SIZE)
    u = ca.SX.sym('u')
    tau = ca.SX.sym('tau')
    inertia = pivot_inertia(params)(s[0], s[2])
    s_dot = dynamics(params)(s, u) + ca.vertcat(0.0, tau / inertia, 0.0, 0.0)
    return ca.Function('sbj_torque_dynamics', [s, u, tau], [s_dot], ['s', 'u', 'tau'],
                       ['s_dot'])


@functools.lru_cache(maxsize=32)
def pendulum_step(params: ModelParams, dt: float, substeps: int = 1, jit: bool = False
                  ) -> ca.Function:
    """Return the plant's RK4 step (x = [phi, phi'], w = [z_p, z_p', u, tau]) -> x(t + dt).

    The paddle starts the step at (z_p, z_p') and moves with the constant acceleration u; the
    map is sbj_model's RK4 (`rk4_expression`, as in `integrator_step`) of `torque_dynamics`,
    which with tau = 0 is `integrator_step` exactly. jit compiles it to C (needs a C compiler).
    """
    if not (dt > 0.0 and substeps >= 1):
        raise PlantConfigError(f'pendulum_step needs dt > 0 and substeps >= 1, got {dt} s, '
                               f'{substeps}')
    f = torque_dynamics(params)
    s = ca.SX.sym('s', STATE_SIZE)
    inputs = ca.SX.sym('inputs', 2)
    augmented = ca.Function('sbj_plant_rhs', [s, inputs], [f(s, inputs[0], inputs[1])])
    x = ca.SX.sym('x', 2)
    w = ca.SX.sym('w', 4)
    s_next = rk4_expression(augmented, ca.vertcat(x, w[0], w[1]), w[2:4], float(dt),
                            int(substeps))
    options: dict[str, Any] = {}
    if jit:
        options = {'jit': True, 'compiler': 'shell',
                   'jit_options': {'flags': ['-O2'], 'verbose': False}}
    try:
        return ca.Function('sbj_plant_step', [x, w], [s_next[:2]], ['x', 'w'], ['x_next'],
                           options)
    except RuntimeError as err:
        raise PlantConfigError(f'cannot JIT-compile the plant step ({err}); install a C '
                               'compiler (gcc) or set PlantConfig.jit=False') from err


def pose_function(params: ModelParams) -> ca.Function:
    """Return s[4] -> [x, y, vx, vy, theta, theta'] of the paddle centre (paddle_kinematics)."""
    s = ca.SX.sym('s', STATE_SIZE)
    centre, velocity, _normal, theta, theta_dot = paddle_kinematics(params)(s)
    return ca.Function('sbj_paddle_pose', [s], [ca.vertcat(centre, velocity, theta, theta_dot)])


class _MappedCall:
    """A CasADi Function evaluated through a FunctionBuffer on fixed numpy arrays (no copies)."""

    def __init__(self, function: ca.Function, inputs: Sequence[tuple[int, ...]],
                 output: tuple[int, ...]) -> None:
        self.function = function
        self.inputs = [np.zeros(shape) for shape in inputs]
        self.output = np.zeros(output)
        buffer, evaluate = function.buffer()
        # The stubs ask for a size argument that the Python binding rejects (it takes the
        # size from the buffer).
        for index, array in enumerate(self.inputs):
            buffer.set_arg(index, memoryview(array.reshape(-1)))  # type: ignore[call-arg,arg-type]
        buffer.set_res(0, memoryview(self.output.reshape(-1)))  # type: ignore[call-arg,arg-type]
        self._buffer = buffer  # keeps the bound pointers alive with the arrays
        self.evaluate = evaluate


# --------------------------------------------------------------------------------------------
# Configuration values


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


@dataclasses.dataclass(frozen=True)
class SwingUpConfig:
    """Energy-pumping pivot controller: tau = k sign(phi') (E_target - E), |tau| <= limit.

    Attributes:
        gain: k [N m / J].
        torque_limit: saturation of the pivot torque [N m].
        period_s: the torque is computed from the state and held this long [s].
        tolerance_deg: the controller turns off at the first peak after the energy has
            reached that of the target amplitude minus this [deg].
        timeout_s: the controller gives up (and turns off) after this long [s].

    """

    gain: float = 20.0
    torque_limit: float = 3.0
    period_s: float = 0.01
    tolerance_deg: float = 0.02
    timeout_s: float = 120.0

    def __post_init__(self) -> None:
        for name in ('gain', 'torque_limit', 'period_s', 'tolerance_deg', 'timeout_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise PlantConfigError(f'SwingUpConfig.{name} = {value} must be positive')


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


# --------------------------------------------------------------------------------------------
# Results


class Measurement(NamedTuple):
    """One sensor sample: time [s], angle [rad], rate [rad/s], paddle [m], paddle speed [m/s]."""

    t: float
    phi: float
    phi_dot: float
    z_p: float
    z_p_dot: float


def _frozen(*arrays: np.ndarray) -> None:
    for array in arrays:
        array.setflags(write=False)


@dataclasses.dataclass(frozen=True, eq=False)
class Measurements:
    """Sensor samples of a span: measured values and the true state at the same instants.

    Attributes:
        t: sample times [s], shape [m].
        phi, phi_dot: encoder angle [rad] and its estimated rate [rad/s].
        z_p, z_p_dot: motor encoder position [m] and its estimated speed [m/s].
        true_states: the true state s at the sample times, shape [m, 4].

    """

    t: FloatArray
    phi: FloatArray
    phi_dot: FloatArray
    z_p: FloatArray
    z_p_dot: FloatArray
    true_states: FloatArray

    def __post_init__(self) -> None:
        _frozen(self.t, self.phi, self.phi_dot, self.z_p, self.z_p_dot, self.true_states)

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.t.size)

    def __iter__(self) -> Iterator[Measurement]:
        """Yield the samples as Measurement tuples."""
        for row in zip(self.t.tolist(), self.phi.tolist(), self.phi_dot.tolist(),
                       self.z_p.tolist(), self.z_p_dot.tolist(), strict=True):
            yield Measurement(*row)

    @classmethod
    def concatenate(cls, parts: Sequence[Measurements]) -> Measurements:
        """Return the samples of consecutive spans as one."""
        if not parts:
            return _empty_measurements()
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts])
                     for f in dataclasses.fields(cls)))


def _empty_measurements() -> Measurements:
    empty = np.zeros(0)
    return Measurements(empty, empty.copy(), empty.copy(), empty.copy(), empty.copy(),
                        np.zeros((0, STATE_SIZE)))


@dataclasses.dataclass(frozen=True)
class AppliedPush:
    """A push applied at a step boundary: time [s] and the changes of phi [rad], phi' [rad/s]."""

    t: float
    delta_phi: float
    delta_phi_dot: float


def reason_counts(reasons: ArrayLike) -> dict[str, int]:
    """Return how many steps carried each single LimitReason (lower-case names)."""
    values = np.asarray(reasons, dtype=np.int64)
    return {str(r.name).lower(): int(np.count_nonzero(values & r.value))
            for r in LIMIT_REASONS}


@dataclasses.dataclass(frozen=True, eq=False)
class SampleBlock:
    """What the plant did over a span of physics steps.

    Attributes:
        t: end time of every step [s], shape [n].
        states: true state at those times, shape [n, 4] (paddle: the limiter's setpoint, or
            the servo's position with a ServoModel).
        setpoints: limited setpoints (position [m], velocity [m/s], step acceleration
            [m/s^2]), shape [n, 3].
        torque: pivot torque over every step [N m], shape [n].
        reasons: LimitReason value of every step's setpoint (0: not clamped), shape [n].
        servo_reasons: LimitReason value of the servo's limiter (zeros without a servo).
        measurements: the sensor samples taken in the span.
        ball_events: impacts and drops in the span, in order.
        pushes: pushes applied in the span (at its start or inside it).

    """

    t: FloatArray
    states: FloatArray
    setpoints: FloatArray
    torque: FloatArray
    reasons: IntArray
    servo_reasons: IntArray
    measurements: Measurements
    ball_events: tuple[BallEvent, ...]
    pushes: tuple[AppliedPush, ...]

    def __post_init__(self) -> None:
        _frozen(self.t, self.states, self.setpoints, self.torque, self.reasons,
                self.servo_reasons)

    @property
    def n_steps(self) -> int:
        """Return the number of physics steps."""
        return int(self.t.size)

    @property
    def clamps(self) -> dict[str, int]:
        """Return the command limiter's clamps in the span by reason."""
        return reason_counts(self.reasons)

    @property
    def servo_clamps(self) -> dict[str, int]:
        """Return the servo limiter's clamps in the span by reason."""
        return reason_counts(self.servo_reasons)

    @property
    def impacts(self) -> tuple[ImpactEvent, ...]:
        """Return the ball impacts in the span."""
        return tuple(e for e in self.ball_events if isinstance(e, ImpactEvent))

    @classmethod
    def concatenate(cls, blocks: Sequence[SampleBlock]) -> SampleBlock:
        """Return consecutive blocks as one."""
        def cat(name: str, width: int | None, dtype: type) -> Any:
            parts = [getattr(b, name) for b in blocks]
            if parts:
                return np.concatenate(parts)
            return np.zeros((0,) if width is None else (0, width), dtype=dtype)

        return cls(cat('t', None, float), cat('states', STATE_SIZE, float),
                   cat('setpoints', 3, float), cat('torque', None, float),
                   cat('reasons', None, np.int64), cat('servo_reasons', None, np.int64),
                   Measurements.concatenate([b.measurements for b in blocks]),
                   tuple(e for b in blocks for e in b.ball_events),
                   tuple(p for b in blocks for p in b.pushes))


class SwingUpStatus(enum.Enum):
    """State of the pivot swing-up controller."""

    IDLE = 'idle'
    ACTIVE = 'active'
    DONE = 'done'
    TIMED_OUT = 'timed_out'


@dataclasses.dataclass(frozen=True)
class PlantSummary:
    """Running totals since the plant was made.

    Attributes:
        t: plant time [s].
        steps: physics steps taken.
        clamps: the command limiter's LimiterStats.as_dict(): cycles, clamped, and per reason.
        servo_clamps: the same for the servo's limiter (empty without a servo).
        pushes: pushes applied.
        ball_impacts, ball_drops: ball events (all balls launched).
        swing_up: the swing-up controller's status and the time it ended (None if not).

    """

    t: float
    steps: int
    clamps: dict[str, int]
    servo_clamps: dict[str, int]
    pushes: int
    ball_impacts: int
    ball_drops: int
    swing_up: SwingUpStatus
    swing_up_end_time: float | None


# --------------------------------------------------------------------------------------------
# Sensors. TODO(lead): move the vectorised measure and estimator forms to sbj_model.encoder.


def measure_many(quantizer: Quantizer, noise_std_counts: float, values: FloatArray,
                 rng: np.random.Generator | None) -> FloatArray:
    """Return values read back through noisy counts (vector form of EncoderModel.measure)."""
    # TODO(lead): move to sbj_model.encoder (EncoderModel.measure is per sample only).
    noisy = values
    if noise_std_counts != 0.0:
        if rng is None:
            raise PlantConfigError('sensor noise needs a random generator')
        noisy = values + rng.normal(0.0, noise_std_counts, size=values.shape) \
            * quantizer.resolution
    read: FloatArray = quantizer.to_value_array(quantizer.to_counts_array(noisy))
    return read


class BlockVelocityEstimator:
    """`VelocityEstimator` over blocks of evenly spaced samples.

    The fit of a full window of evenly spaced samples is linear in the positions, so it is a
    fixed FIR filter; its weights are read off a VelocityEstimator (one probe per tap), so this
    is the same estimator, evaluated for a whole block with numpy. The first window - 1 samples
    (the window filling) go through the VelocityEstimator itself. With exact=True every sample
    does.
    """

    # TODO(lead): move to sbj_model.encoder as VelocityEstimator.update_many.

    def __init__(self, window: int, order: int, period_s: float, *, exact: bool = False
                 ) -> None:
        self._estimator = VelocityEstimator(window, order, max_gap_s=None)
        self._exact = exact
        self._window = window
        self._count = 0
        self._history = np.zeros(0)
        taps = np.zeros(window)
        for i in range(window):
            probe = VelocityEstimator(window, order, max_gap_s=None)
            for k in range(window):
                probe.update(k * period_s, 1.0 if k == i else 0.0)
            taps[i] = probe.velocity
        self._taps = taps
        self._reversed_taps = taps[::-1].copy()

    def update_many(self, t: FloatArray, x: FloatArray) -> FloatArray:
        """Add samples in time order; return the velocity estimate at each."""
        m = int(t.size)
        out = np.empty(m)
        first = 0
        window = self._window
        if self._exact:
            first = m
        elif self._count < window - 1:
            first = min(m, window - 1 - self._count)
        update = self._estimator.update
        for i in range(first):
            out[i] = update(float(t[i]), float(x[i]))
        if first < m:
            values = np.concatenate([self._history, x])
            start = self._history.size + first - (window - 1)
            # sum_i w_i x_i over each window (the taps sum to zero: the fit's x - x_new form
            # differs by rounding only, about 1e-13 of the velocity).
            out[first:] = np.convolve(values[start:], self._reversed_taps, mode='valid')
        self._count += m
        self._history = np.concatenate([self._history, x])[-(window - 1):]
        return out


# --------------------------------------------------------------------------------------------
# The nominal juggling paddle motion (for benchmarks and kinematic tests)


def nominal_paddle_trajectory(nominal: NominalTrajectory, first_impact_time: float,
                              half_swings: int) -> PaddleTrajectory:
    """Return the nominal paddle motion from tau before the first impact over half_swings.

    Every half-swing repeats the nominal one (the swing back has the same z_p(t)): strike
    around the impact, then the optimised transition to tau before the next impact. The knots
    are those of the piecewise-quadratic motion, without accelerations (cubic Hermite, exact).
    """
    if half_swings < 1:
        raise PlantConfigError(f'half_swings = {half_swings} must be at least 1')
    tau = float(nominal.strike_left.t[-1])
    t_flight = nominal.constants.flight_time
    base = np.concatenate([[-tau, 0.0], nominal.t])  # -tau .. t_F - tau
    z, v, _ = nominal.paddle_reference(base)
    times = [base[:-1] + j * t_flight for j in range(half_swings)]
    times.append(np.array([base[-1] + (half_swings - 1) * t_flight, t_flight + tau
                           + (half_swings - 1) * t_flight]))
    z_end, v_end, _ = nominal.paddle_reference(np.array([t_flight + tau]))
    t_all = np.concatenate(times)
    z_all = np.concatenate([np.tile(z[:-1], half_swings), [z[-1], z_end[0]]])
    v_all = np.concatenate([np.tile(v[:-1], half_swings), [v[-1], v_end[0]]])
    start = first_impact_time + t_all[0]
    return PaddleTrajectory(start, t_all - t_all[0], z_all, v_all)


# --------------------------------------------------------------------------------------------
# The plant


@dataclasses.dataclass
class _SwingUp:
    config: SwingUpConfig
    target_energy: float
    stop_energy: float
    start_step: int
    period_steps: int
    torque: float = 0.0
    reached: bool = False  # the energy of the target amplitude (less the tolerance) was reached
    direction: float = 0.0  # sign of phi' at the last update


class Plant:
    """The simulated robot: pendulum, paddle, pivot torque, pushes, ball and sensors.

    Advance it with `advance(t_end)`; between calls command paddle trajectories, push, switch
    the pivot torque or launch the ball. Time is t0 + k / physics_rate_hz after k steps.
    """

    def __init__(self, params: ModelParams, config: PlantConfig | None = None, *,
                 initial_state: ArrayLike | None = None, t0: float = 0.0) -> None:
        self.params = params
        self.config = config = PlantConfig() if config is None else config
        if initial_state is None:
            state = np.array([0.0, 0.0, params.z_p_impact, 0.0])
        else:
            state = np.array(initial_state, dtype=float).reshape(-1)
            if state.shape != (STATE_SIZE,) or not np.all(np.isfinite(state)):
                raise PlantConfigError(f'initial_state must be 4 finite numbers [phi, phi\', '
                                       f'z_p, z_p\'], got {initial_state!r}')
        self.limits = PaddleLimits(params.z_p_min, params.z_p_max, params.v_max, params.u_max)
        paddle = LimiterState(float(state[2]), float(state[3]))
        if not is_recoverable(self.limits, paddle):
            raise PlantConfigError(f'the initial paddle state z_p = {state[2]} m, z_p\' = '
                                   f'{state[3]} m/s cannot stop inside the stroke '
                                   f'[{params.z_p_min}, {params.z_p_max}] m within |u| <= '
                                   f'{params.u_max} m/s^2; start it inside, slower')
        if not math.isfinite(t0):
            raise PlantConfigError(f't0 = {t0} must be finite')
        self._t0 = float(t0)
        self._rate = config.physics_rate_hz
        self._dt = config.dt
        self._k = 0
        self._x = state[:2].copy()  # pendulum [phi, phi']
        self._paddle = (float(state[2]), float(state[3]))
        self._limiter = PaddleLimiter(self.limits, paddle)
        self._limiter_start = self._paddle  # the setpoint at the start of the current chunk
        self._servo_limiter = (PaddleLimiter(self.limits, paddle)
                               if config.servo is not None else None)
        self._servo_gains = (0.0, 0.0)
        if config.servo is not None:
            wn = 2.0 * math.pi * config.servo.bandwidth_hz
            self._servo_gains = (wn * wn, 2.0 * config.servo.damping * wn)
        self._buffer = TrajectoryBuffer()
        self._pieces: list[tuple[float, PaddleTrajectory]] = []  # (serves from, trajectory)
        self._step_function = pendulum_step(params, self._dt, config.substeps, config.jit)
        self._pose_function = pose_function(params)
        self._integrators: OrderedDict[int, _MappedCall] = OrderedDict()
        self._posers: OrderedDict[int, _MappedCall] = OrderedDict()
        # Independent streams, so that the draws of one do not depend on how many the others
        # made (or on how the steps are chunked).
        torque_seed, angle_seed, paddle_seed = np.random.SeedSequence(config.seed).spawn(3)
        self._torque_rng = np.random.default_rng(torque_seed)
        self._angle_rng = np.random.default_rng(angle_seed)
        self._paddle_rng = np.random.default_rng(paddle_seed)
        self._manual_torque = 0.0
        self._swing_up: _SwingUp | None = None
        self._swing_up_status = SwingUpStatus.IDLE
        self._swing_up_end: float | None = None
        self._energy = energy_function(params)
        self._pushes_due: list[tuple[int, float, float]] = []  # (step index, dphi, dphi')
        self._pushes_applied: list[AppliedPush] = []  # since the last block
        self._push_count = 0
        self._ball: BallSimulator | None = None
        self._ball_impacts = 0
        self._ball_drops = 0
        sensors = config.sensors
        self._encoder = sensors.encoder()
        self._paddle_encoder = sensors.paddle_encoder()
        period = 1.0 / sensors.rate_hz
        self._phi_velocity = BlockVelocityEstimator(
            sensors.velocity_window, sensors.velocity_order, period,
            exact=sensors.exact_velocity)
        self._z_velocity = BlockVelocityEstimator(
            sensors.paddle_velocity_window, sensors.velocity_order, period,
            exact=sensors.exact_velocity)
        self._timings = dict.fromkeys(('setpoints', 'integrator', 'ball', 'sensors'), 0.0)

    # ---- clock and state

    @property
    def t(self) -> float:
        """Return the plant time [s] (always a step boundary)."""
        return self._time(self._k)

    @property
    def step_index(self) -> int:
        """Return the number of physics steps taken."""
        return self._k

    @property
    def dt(self) -> float:
        """Return the physics step [s]."""
        return self._dt

    @property
    def state(self) -> FloatArray:
        """Return the true state [phi, phi', z_p, z_p'] now (a copy)."""
        return np.array([self._x[0], self._x[1], self._paddle[0], self._paddle[1]])

    @property
    def limiter_stats(self) -> LimiterStats:
        """Return the command limiter's running statistics."""
        return self._limiter.stats

    @property
    def ball(self) -> BallSimulator | None:
        """Return the ball simulator, or None before launch_ball."""
        return self._ball

    @property
    def swing_up_status(self) -> SwingUpStatus:
        """Return the swing-up controller's status."""
        return self._swing_up_status

    @property
    def swing_up_end_time(self) -> float | None:
        """Return when the swing-up controller turned off [s], or None."""
        return self._swing_up_end

    def _time(self, k: int) -> float:
        return self._t0 + k / self._rate

    def _steps_until(self, t: float) -> int:
        """Return the number of steps from now to the last boundary at or before t."""
        steps = (t - self._t0) * self._rate - self._k
        return math.floor(steps + _TIME_TOL_STEPS)

    def energy(self, state: ArrayLike | None = None) -> float:
        """Return E_kin + E_pot [J] of the plant's model in a state (default: now)."""
        s = self.state if state is None else np.asarray(state, dtype=float)
        kinetic, potential = self._energy(s)
        return float(kinetic) + float(potential)

    def timings(self) -> dict[str, float]:
        """Return the wall time spent in each phase of advance() so far [s]."""
        return dict(self._timings)

    def summary(self) -> PlantSummary:
        """Return the running totals."""
        servo = {} if self._servo_limiter is None else self._servo_limiter.stats.as_dict()
        return PlantSummary(self.t, self._k, self._limiter.stats.as_dict(), servo,
                            self._push_count, self._ball_impacts, self._ball_drops,
                            self._swing_up_status, self._swing_up_end)

    # ---- inputs

    def command(self, trajectory: PaddleTrajectory) -> None:
        """Queue a paddle trajectory beginning at or after now (see TrajectoryBuffer.accept).

        With interpolation 'cubic' a trajectory with accelerations is rebuilt without them:
        PaddleTrajectory interpolates quintic when accelerations are given, which does not
        reproduce a piecewise-quadratic motion whose acceleration jumps at the knots.

        Raises:
            sbj_model.trajectory.TrajectoryRejectedError: it begins before now.

        """
        if self.config.interpolation == 'cubic' and trajectory.quintic:
            trajectory = PaddleTrajectory(trajectory.start_time_s, trajectory.t,
                                          trajectory.positions, trajectory.velocities)
        now = self.t
        self._buffer.accept(trajectory, now)
        # The same timeline for sampling whole chunks (TrajectoryBuffer has no sample_many):
        # a trajectory beginning at b serves from b until the next one begins.
        # TODO(lead): move to sbj_model.trajectory as TrajectoryBuffer.sample_many.
        begin = trajectory.begin_time_s
        pieces = [piece for piece in self._pieces if piece[0] < begin]
        serving = [i for i, piece in enumerate(pieces) if piece[0] <= now]
        self._pieces = [*pieces[serving[-1] if serving else 0:], (begin, trajectory)]

    def clear_trajectories(self) -> None:
        """Drop every queued trajectory: the limiter brakes the paddle to a hold."""
        self._buffer.clear()
        self._pieces = []

    def reference(self, times: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Return the commanded z_p [m], z_p' [m/s] at times [s]; NaN where none covers them.

        The vector form of TrajectoryBuffer.sample on the plant's buffer (equal to rounding).
        """
        t = np.asarray(times, dtype=float)
        z = np.full(t.shape, np.nan)
        v = np.full(t.shape, np.nan)
        pieces = self._pieces
        for j, (begin, trajectory) in enumerate(pieces):
            until = pieces[j + 1][0] if j + 1 < len(pieces) else math.inf
            served = (t >= begin) & (t < until) & (t <= trajectory.end_time_s)
            if served.any():
                z[served], v[served], _ = trajectory.sample_many(t[served])
        return z, v

    def push(self, delta_phi: float, delta_phi_dot: float, *, at: float | None = None) -> None:
        """Add (delta_phi [rad], delta_phi_dot [rad/s]) to the pendulum at a step boundary.

        Without `at` the push acts now (the plant is at a step boundary): the next step starts
        from the pushed state. With `at` [s] it acts at the first boundary at or after that
        time, after the state there has been recorded and sampled.
        """
        if not (math.isfinite(delta_phi) and math.isfinite(delta_phi_dot)):
            raise PlantConfigError(f'push ({delta_phi}, {delta_phi_dot}) is not finite')
        if at is None:
            self._apply_push(float(delta_phi), float(delta_phi_dot))
            return
        k = self._k + math.ceil((at - self._t0) * self._rate - self._k - _TIME_TOL_STEPS)
        if k < self._k:
            raise PlantTimeError(f'push at {at} s is before now ({self.t} s); give a time '
                                 'from now on, or no time to push now')
        if k == self._k:
            self._apply_push(float(delta_phi), float(delta_phi_dot))
            return
        self._pushes_due.append((k, float(delta_phi), float(delta_phi_dot)))
        self._pushes_due.sort(key=lambda item: item[0])

    def _apply_push(self, delta_phi: float, delta_phi_dot: float) -> None:
        self._x[0] += delta_phi
        self._x[1] += delta_phi_dot
        self._push_count += 1
        self._pushes_applied.append(AppliedPush(self.t, delta_phi, delta_phi_dot))

    def set_pivot_torque(self, torque: float) -> None:
        """Apply a constant pivot torque [N m] from now on (added to the swing-up's)."""
        if not math.isfinite(torque):
            raise PlantConfigError(f'pivot torque {torque} is not finite')
        self._manual_torque = float(torque)

    def start_swing_up(self, amplitude_rad: float, config: SwingUpConfig | None = None) -> None:
        """Pump the pendulum with the pivot motors to amplitude_rad [rad], then turn them off.

        tau = k sign(phi') (E_target - E), saturated, held for config.period_s; E_target is
        the potential energy at phi = amplitude with the paddle where it is now (it should be
        held still). The controller feeds back the true state: it stands for the pivot motors'
        own controller, which is not under test. Once E has reached the energy of amplitude -
        tolerance it turns off at the next peak of the swing (within one period_s after it),
        or at the timeout.
        """
        cfg = SwingUpConfig() if config is None else config
        if not 0.0 < amplitude_rad < 0.5 * math.pi:
            raise PlantConfigError(f'swing-up amplitude {math.degrees(amplitude_rad):.4g} deg '
                                   'must lie in (0, 90) deg')
        z = self._paddle[0]
        _, target = self._energy(np.array([amplitude_rad, 0.0, z, 0.0]))
        lower = amplitude_rad - math.radians(cfg.tolerance_deg)
        _, stop = self._energy(np.array([max(lower, 0.0), 0.0, z, 0.0]))
        period = max(1, round(cfg.period_s * self._rate))
        self._swing_up = _SwingUp(cfg, float(target), float(stop), self._k, period)
        self._swing_up_status = SwingUpStatus.ACTIVE
        self._swing_up_end = None

    def stop_swing_up(self) -> None:
        """Turn the swing-up controller off now."""
        if self._swing_up is not None:
            self._swing_up = None
            self._swing_up_status = SwingUpStatus.IDLE
            self._swing_up_end = self.t

    def launch_ball(self, first_impact_time: float, side: int, amplitude: float, *,
                    flight_time: float | None = None) -> BallState:
        """Put a ball on its nominal trajectory to meet the nominal impact at first_impact_time.

        side +1 is the impact at phi = +amplitude [rad]; flight_time defaults to t_F of the
        plant's parameters at that amplitude. The ball replaces any earlier one.
        """
        if not first_impact_time >= self.t:
            raise PlantTimeError(f'first impact at {first_impact_time} s is before now '
                                 f'({self.t} s); launch for a later impact')
        if flight_time is None:
            flight_time = juggling_constants(self.params, float(amplitude)).flight_time
        config = self.config.ball if self.config.ball is not None \
            else BallConfig.from_params(self.params)
        state = nominal_ball_state(self.params, float(amplitude), float(flight_time),
                                   first_impact_time - self.t, radius=config.radius, side=side,
                                   impact_time=first_impact_time)
        state = dataclasses.replace(state, t=self.t)
        self._ball = BallSimulator(config, state)
        return state

    def remove_ball(self) -> None:
        """Take the ball away (a hand catching it); its counts so far stay in the summary."""
        self._ball = None

    # ---- advancing

    def advance(self, t_end: float) -> SampleBlock:
        """Advance to the last step boundary at or before t_end [s]; return what happened.

        A t_end within a millionth of a step of a boundary counts as on it.

        Raises:
            PlantTimeError: t_end is before now.

        """
        if not math.isfinite(t_end):
            raise PlantTimeError(f't_end = {t_end} is not finite')
        n = self._steps_until(t_end)
        if n < 0:
            raise PlantTimeError(f't_end = {t_end} s is before now ({self.t} s)')
        return self.advance_steps(n)

    def advance_steps(self, n: int) -> SampleBlock:
        """Advance by n physics steps; return what happened."""
        if n < 0:
            raise PlantTimeError(f'cannot advance by {n} steps')
        blocks = [self._run_chunk(steps, torque)
                  for steps, torque in self._chunks(self._k + n)]
        if not blocks:
            blocks.append(self._run_chunk(0, 0.0))
        elif self._pushes_applied:
            # Pushes at the final boundary: report them with this block.
            blocks.append(self._run_chunk(0, 0.0))
        return blocks[0] if len(blocks) == 1 else SampleBlock.concatenate(blocks)

    def _chunks(self, target: int) -> Iterator[tuple[int, float]]:
        """Yield (steps, pivot torque) of the chunks up to step `target`, pushes applied between.

        A chunk ends at the next push, swing-up update or `chunk_steps`; the caller advances
        the plant by its steps before taking the next.
        """
        while True:
            self._apply_due_pushes()
            if self._k >= target:
                return
            torque = self._update_swing_up()
            steps = min(target - self._k, self.config.chunk_steps)
            if self._pushes_due:
                steps = min(steps, self._pushes_due[0][0] - self._k)
            if self._swing_up is not None:
                su = self._swing_up
                steps = min(steps, su.period_steps - (self._k - su.start_step) % su.period_steps)
            yield steps, torque

    def _apply_due_pushes(self) -> None:
        while self._pushes_due and self._pushes_due[0][0] <= self._k:
            _, delta_phi, delta_phi_dot = self._pushes_due.pop(0)
            self._apply_push(delta_phi, delta_phi_dot)

    def _update_swing_up(self) -> float:
        """Return the pivot torque for the steps from now (manual plus swing-up)."""
        su = self._swing_up
        if su is None:
            return self._manual_torque
        if (self._k - su.start_step) % su.period_steps == 0:
            energy = self.energy()
            direction = 1.0 if self._x[1] >= 0.0 else -1.0
            if su.reached and direction != su.direction:
                # The energy was reached and a peak has passed since the last update.
                self._finish_swing_up(SwingUpStatus.DONE)
                return self._manual_torque
            if (self._k - su.start_step) / self._rate >= su.config.timeout_s:
                self._finish_swing_up(SwingUpStatus.TIMED_OUT)
                return self._manual_torque
            su.reached = su.reached or energy >= su.stop_energy
            su.direction = direction
            limit = su.config.torque_limit
            su.torque = min(max(su.config.gain * direction * (su.target_energy - energy),
                                -limit), limit)
        return self._manual_torque + su.torque

    def _finish_swing_up(self, status: SwingUpStatus) -> None:
        self._swing_up = None
        self._swing_up_status = status
        self._swing_up_end = self.t

    def _mapped(self, cache: OrderedDict[int, _MappedCall], n: int, base: ca.Function,
                accumulate: bool) -> _MappedCall:
        call = cache.get(n)
        if call is not None:
            cache.move_to_end(n)
            return call
        if accumulate:
            call = _MappedCall(base.mapaccum('sbj_plant_chunk', n), [(2,), (n, 4)], (n, 2))
        else:
            call = _MappedCall(base.map(n), [(n, STATE_SIZE)], (n, 6))
        cache[n] = call
        if len(cache) > _MAX_CACHED_CHUNK_FUNCTIONS:
            cache.popitem(last=False)
        return call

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

    def _servo(self, pos: list[float], vel: list[float], acc: list[float]
               ) -> tuple[list[float], list[float], list[float], list[int]]:
        """Follow the setpoints with the servo; return its positions, velocities, accel."""
        assert self._servo_limiter is not None and self.config.servo is not None
        kp, kd = self._servo_gains
        ff = 1.0 if self.config.servo.feedforward else 0.0
        dt = self._dt
        step = self._servo_limiter.step
        n = len(pos)
        z, v = self._paddle
        p_sp, v_sp = self._limiter_start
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

    def _run_chunk(self, n: int, torque: float) -> SampleBlock:
        clock = time.perf_counter
        started = clock()
        k0 = self._k
        times = self._t0 + np.arange(k0 + 1, k0 + n + 1) / self._rate
        self._limiter_start = (self._limiter.state.position, self._limiter.state.velocity)
        pos, vel, acc, reasons = self._setpoints(times)
        setpoints = np.column_stack([pos, vel, acc]) if n else np.zeros((0, 3))
        servo_reasons: list[int] = [0] * n
        if self._servo_limiter is not None:
            pos, vel, acc, servo_reasons = self._servo(pos, vel, acc)
        self._timings['setpoints'] += clock() - started
        states, tau, events = self._integrate(times, pos, vel, acc, torque)
        after_ball = clock()
        measurements = self._measure(k0, n, states)
        pushes = tuple(self._pushes_applied)
        self._pushes_applied.clear()
        self._timings['sensors'] += clock() - after_ball
        return SampleBlock(times, states, setpoints, tau, np.asarray(reasons, dtype=np.int64),
                           np.asarray(servo_reasons, dtype=np.int64), measurements,
                           tuple(events), pushes)

    def _integrate(self, times: FloatArray, pos: Sequence[float] | FloatArray,
                   vel: Sequence[float] | FloatArray, acc: Sequence[float] | FloatArray,
                   torque: float) -> tuple[FloatArray, FloatArray, list[BallEvent]]:
        """Integrate the pendulum (and step the ball) over the steps ending at times."""
        clock = time.perf_counter
        started = clock()
        n = times.size
        states = np.empty((n, STATE_SIZE))
        tau = np.full(n, torque)
        if self.config.torque_noise_std > 0.0 and n:
            tau += self._torque_rng.normal(0.0, self.config.torque_noise_std, size=n)
        if n:
            call = self._mapped(self._integrators, n, self._step_function, True)
            call.inputs[0][:] = self._x
            w = call.inputs[1]
            w[0, 0], w[0, 1] = self._paddle
            w[1:, 0] = pos[:-1]
            w[1:, 1] = vel[:-1]
            w[:, 2] = acc
            w[:, 3] = tau
            call.evaluate()
            states[:, :2] = call.output
            states[:, 2] = pos
            states[:, 3] = vel
        after_integrator = clock()

        events: list[BallEvent] = []
        ball = self._ball
        if n and ball is not None and ball.phase is not Phase.DROPPED:
            events = self._step_ball(ball, times, states)

        if n:
            self._x = states[-1, :2].copy()
            self._paddle = (float(states[-1, 2]), float(states[-1, 3]))
        self._k += n
        timings = self._timings
        timings['integrator'] += after_integrator - started
        timings['ball'] += clock() - after_integrator
        return states, tau, events

    def advance_driven(self, acceleration: float, n: int = 1) -> None:
        """Advance n physics steps with the paddle driven from outside at a constant acceleration.

        For a world whose paddle another model moves (the drive emulator's axis): from the
        paddle's state now it moves at `acceleration` [m/s^2] for n steps. The command
        limiter, servo and sensor model are bypassed (nothing is commanded or measured, which
        makes a step several times cheaper than `advance_steps`); pushes, the pivot torque and
        the ball act as in `advance_steps`. The motion is not limited here: it must be one
        the robot can make.

        Raises:
            PlantTimeError: n is negative.
            ValueError: acceleration is not finite.

        """
        if n < 0:
            raise PlantTimeError(f'cannot advance by {n} steps')
        if not math.isfinite(acceleration):
            raise ValueError(f'acceleration={acceleration} is not finite')
        for steps, torque in self._chunks(self._k + n):
            z0, v0 = self._paddle
            k = np.arange(1, steps + 1)
            elapsed = k / self._rate
            times = self._t0 + (self._k + k) / self._rate
            self._integrate(times, z0 + (v0 + 0.5 * acceleration * elapsed) * elapsed,
                            v0 + acceleration * elapsed, np.full(steps, acceleration), torque)
        self._pushes_applied.clear()
        driven = LimiterState(*self._paddle)
        if is_recoverable(self.limits, driven):
            # A later command starts from where the paddle was driven to (setpoint and motor).
            self._limiter.reset(driven)
            self._limiter_start = self._paddle
            if self._servo_limiter is not None:
                self._servo_limiter.reset(driven)

    def _step_ball(self, ball: BallSimulator, times: FloatArray, states: FloatArray
                   ) -> list[BallEvent]:
        n = times.size
        call = self._mapped(self._posers, n + 1, self._pose_function, False)
        s = call.inputs[0]
        s[0] = self.state
        s[1:] = states
        call.evaluate()
        poses = [PaddlePose(*row) for row in call.output.tolist()]
        t_list = [self.t, *times.tolist()]
        events: list[BallEvent] = []
        step = ball.step
        for i in range(n):
            found = step(t_list[i], t_list[i + 1], (poses[i], poses[i + 1]))
            if found:
                events.extend(found)
                if ball.phase is Phase.DROPPED:
                    break
        self._ball_impacts += sum(isinstance(e, ImpactEvent) for e in events)
        self._ball_drops += sum(isinstance(e, DropEvent) for e in events)
        return events

    def _measure(self, k0: int, n: int, states: FloatArray) -> Measurements:
        every = self.config.sensor_every
        first = -(-(k0 + 1) // every) * every  # first sample index > k0
        indices = np.arange(first, k0 + n + 1, every)
        if indices.size == 0:
            return _empty_measurements()
        true_states = states[indices - k0 - 1]
        t = self._t0 + indices / self._rate
        phi = measure_many(self._encoder.quantizer, self._encoder.noise_std_counts,
                           true_states[:, 0], self._angle_rng)
        z_p = measure_many(self._paddle_encoder.quantizer,
                           self._paddle_encoder.noise_std_counts, true_states[:, 2],
                           self._paddle_rng)
        return Measurements(t, phi, self._phi_velocity.update_many(t, phi), z_p,
                            self._z_velocity.update_many(t, z_p), true_states.copy())
