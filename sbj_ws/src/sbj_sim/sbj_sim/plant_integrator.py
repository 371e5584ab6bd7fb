"""The plant's integrator: the pendulum over a chunk of physics steps in one CasADi call.

Over each step the paddle moves with a constant acceleration u (its motion is piecewise
quadratic, whether it follows the limiter's setpoints exactly or through the servo), and a
pivot torque tau (the torque noise) is held. The pendulum is integrated by sbj_model's RK4 of
`torque_dynamics` from the paddle state at the start of the step, so z_p and the pendulum see
the same motion; a `mapaccum` of that step runs a whole chunk in one call, through buffers
bound once to numpy arrays.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
import functools
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from sbj_model import ModelParams
from sbj_model.model import STATE_SIZE, rk4_expression, torque_dynamics

from sbj_sim.plant_config import PlantConfig, PlantConfigError

__all__ = ['MappedCall', 'MappedCalls', 'PendulumIntegrator', 'pendulum_step']

FloatArray = NDArray[np.float64]

_MAX_CACHED_CHUNK_FUNCTIONS = 128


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
    except RuntimeError as err:  # how CasADi reports a failed JIT compilation
        raise PlantConfigError(f'cannot JIT-compile the plant step ({err}); install a C '
                               'compiler (gcc) or set PlantConfig.jit=False') from err


class MappedCall:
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


class MappedCalls:
    """The MappedCall for each chunk length, made on first use; the least recently used go."""

    def __init__(self, make: Callable[[int], MappedCall]) -> None:
        self._make = make
        self._calls: OrderedDict[int, MappedCall] = OrderedDict()

    def get(self, n: int) -> MappedCall:
        """Return the call for n steps."""
        call = self._calls.get(n)
        if call is not None:
            self._calls.move_to_end(n)
            return call
        call = self._calls[n] = self._make(n)
        if len(self._calls) > _MAX_CACHED_CHUNK_FUNCTIONS:
            self._calls.popitem(last=False)
        return call


class PendulumIntegrator:
    """The pendulum [phi, phi'] over chunks of steps, the paddle's motion and torque noise given.

    The torque noise (PlantConfig.torque_noise_std) is drawn from its own generator, one value
    a step, so its draws do not depend on how the steps are chunked.
    """

    def __init__(self, params: ModelParams, config: PlantConfig,
                 torque_rng: np.random.Generator) -> None:
        step = pendulum_step(params, config.dt, config.substeps, config.jit)
        self._chunks = MappedCalls(lambda n: MappedCall(step.mapaccum('sbj_plant_chunk', n),
                                                        [(2,), (n, 4)], (n, 2)))
        self._torque_noise_std = config.torque_noise_std
        self._torque_rng = torque_rng

    def torques(self, n: int) -> FloatArray:
        """Return the pivot torque of each of the next n steps [N m] (zero without noise)."""
        tau = np.zeros(n)
        if self._torque_noise_std > 0.0 and n:
            tau += self._torque_rng.normal(0.0, self._torque_noise_std, size=n)
        return tau

    def integrate(self, x: FloatArray, paddle: tuple[float, float],
                  positions: Sequence[float] | FloatArray,
                  velocities: Sequence[float] | FloatArray,
                  accelerations: Sequence[float] | FloatArray, torques: FloatArray
                  ) -> FloatArray:
        """Return [phi, phi'] at the end of each of n steps, shape [n, 2] (n >= 1).

        The array is the call's output buffer: copy it before the next call of the same n.

        x and paddle are the pendulum and paddle state at the start; positions, velocities
        [n] the paddle state at the end of each step, accelerations [n] its constant
        acceleration over it, torques [n] the pivot torque held over it.
        """
        n = len(accelerations)
        call = self._chunks.get(n)
        call.inputs[0][:] = x
        w = call.inputs[1]
        w[0, 0], w[0, 1] = paddle
        w[1:, 0] = positions[:-1]
        w[1:, 1] = velocities[:-1]
        w[:, 2] = accelerations
        w[:, 3] = torques
        call.evaluate()
        return call.output
