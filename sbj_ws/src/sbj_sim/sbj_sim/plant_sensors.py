"""The plant's sensors: the encoders read the true angle and paddle position, as the driver's do.

At every sensor sample (every `PlantConfig.sensor_every` physics steps) the pendulum and motor
encoder models of sbj_model.encoder quantise the true values, noise added at the user edge
(deg, m) and converted to counts, and `VelocityEstimator` estimates the rates from those
samples, as the driver does. Both are evaluated for a whole chunk at once (their vector forms
`measure_many` and `update_many`); each noise has its own generator, so the draws do not depend
on how the steps are chunked.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from sbj_model.encoder import EncoderModel, LinearEncoderModel, VelocityEstimator

from sbj_sim.plant_config import PlantConfig
from sbj_sim.plant_results import Measurements, empty_measurements

__all__ = ['PlantSensors', 'read_back']

FloatArray = NDArray[np.float64]


def read_back(encoder: EncoderModel | LinearEncoderModel, values: FloatArray,
              rng: np.random.Generator) -> FloatArray:
    """Return the values as the encoder reads them: noisy counts turned back into units."""
    read: FloatArray = encoder.quantizer.to_value_array(encoder.measure_many(values, rng))
    return read


class PlantSensors:
    """The pendulum and paddle encoders and their velocity estimators, on the plant's clock.

    Args:
        config: the plant's settings (its sensors and the physics rate).
        t0: the plant's time at step 0 [s]; sample k is taken at t0 + k / physics_rate_hz.
        angle_rng, paddle_rng: the generators of the two encoders' noise.

    """

    def __init__(self, config: PlantConfig, t0: float, angle_rng: np.random.Generator,
                 paddle_rng: np.random.Generator) -> None:
        sensors = config.sensors
        self._every = config.sensor_every
        self._t0 = t0
        self._rate = config.physics_rate_hz
        self._encoder = sensors.encoder()
        self._paddle_encoder = sensors.paddle_encoder()
        self._angle_rng = angle_rng
        self._paddle_rng = paddle_rng
        # The vector form takes evenly spaced samples as a block; exact_velocity turns it off.
        self._period_s = None if sensors.exact_velocity else 1.0 / sensors.rate_hz
        self._phi_velocity = VelocityEstimator(sensors.velocity_window, sensors.velocity_order,
                                               max_gap_s=None)
        self._z_velocity = VelocityEstimator(sensors.paddle_velocity_window,
                                             sensors.velocity_order, max_gap_s=None)
        if self._period_s is not None:  # the filters' taps now, not in the first advance
            self._phi_velocity.fir_taps(self._period_s)
            self._z_velocity.fir_taps(self._period_s)

    def measure(self, k0: int, states: FloatArray) -> Measurements:
        """Return the samples due in the steps k0 + 1 .. k0 + n, whose true states are given.

        states [n, 4] are the true states at the ends of those steps.
        """
        every = self._every
        first = -(-(k0 + 1) // every) * every  # first sample index > k0
        indices = np.arange(first, k0 + len(states) + 1, every)
        if indices.size == 0:
            return empty_measurements()
        true_states = states[indices - k0 - 1]
        t = self._t0 + indices / self._rate
        phi = read_back(self._encoder, true_states[:, 0], self._angle_rng)
        z_p = read_back(self._paddle_encoder, true_states[:, 2], self._paddle_rng)
        period = self._period_s
        return Measurements(t, phi, self._phi_velocity.update_many(t, phi, period_s=period),
                            z_p, self._z_velocity.update_many(t, z_p, period_s=period),
                            true_states.copy())
