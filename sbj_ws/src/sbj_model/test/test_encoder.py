"""Encoder quantisation and the velocity estimator shared by the simulator and the driver."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from sbj_model.encoder import (
    EncoderError,
    EncoderModel,
    LinearEncoderModel,
    NonIncreasingTimeError,
    Quantizer,
    VelocityEstimator,
)

ENCODER = EncoderModel()


def test_defaults() -> None:
    assert ENCODER.counts_per_rev == 2**16
    assert math.degrees(ENCODER.resolution_rad) == pytest.approx(0.0054932, rel=1e-5)
    assert LinearEncoderModel().resolution_m == 1e-6


@settings(max_examples=300, deadline=None)
@given(st.floats(-20.0, 20.0), st.integers(-2**20, 2**20), st.sampled_from([2**12, 2**16, 10000]))
def test_round_trip_within_half_a_count(phi: float, offset: int, counts_per_rev: int) -> None:
    encoder = EncoderModel(counts_per_rev, offset)
    counts = encoder.angle_to_counts(phi)
    assert abs(encoder.counts_to_angle(counts) - phi) <= 0.5 * encoder.resolution_rad * (1 + 1e-9)
    assert encoder.angle_to_counts(encoder.counts_to_angle(counts)) == counts


@settings(max_examples=300, deadline=None)
@given(st.floats(-0.5, 0.5), st.integers(-1000, 1000))
def test_linear_round_trip_within_half_a_count(z: float, offset: int) -> None:
    encoder = LinearEncoderModel(zero_offset_counts=offset)
    counts = encoder.position_to_counts(z)
    assert abs(encoder.counts_to_position(counts) - z) <= 0.5e-6 * (1 + 1e-9)


def test_quantisation_is_nearest_count_with_halves_up() -> None:
    quantizer = Quantizer(0.5, zero_offset_counts=10)
    assert [quantizer.to_counts(x) for x in (-0.26, -0.25, -0.24, 0.0, 0.24, 0.25)] == [
        9, 10, 10, 10, 10, 11]
    assert quantizer.to_value(12) == 1.0
    assert quantizer.quantize(0.74) == 0.5


def test_array_versions_agree_with_scalars() -> None:
    phi = np.random.default_rng(0).uniform(-1.0, 1.0, 1000)
    encoder = EncoderModel(zero_offset_counts=123)
    counts = encoder.quantizer.to_counts_array(phi)
    assert counts.tolist() == [encoder.angle_to_counts(x) for x in phi]
    assert np.array_equal(encoder.quantizer.to_value_array(counts),
                          [encoder.counts_to_angle(c) for c in counts.tolist()])
    with pytest.raises(EncoderError, match='non-finite'):
        encoder.quantizer.to_counts_array([0.0, math.nan])


def test_noise_needs_a_generator_and_has_its_spread() -> None:
    noisy = EncoderModel(noise_std_counts=3.0)
    with pytest.raises(EncoderError, match=r'rng=np\.random\.default_rng'):
        noisy.measure(0.1)
    rng = np.random.default_rng(5)
    errors = [noisy.measure(0.1, rng) - 0.1 / noisy.resolution_rad for _ in range(20000)]
    assert np.std(errors) == pytest.approx(math.sqrt(9.0 + 1.0 / 12.0), rel=0.03)
    assert ENCODER.measure(0.1) == ENCODER.angle_to_counts(0.1)


@pytest.mark.parametrize(
    ('build', 'match'),
    [
        (lambda: EncoderModel(0), 'counts_per_rev=0 must be a positive integer'),
        (lambda: EncoderModel(2.5), 'counts_per_rev=2.5'),  # type: ignore[arg-type]
        (lambda: EncoderModel(True), 'counts_per_rev=True'),
        (lambda: EncoderModel(noise_std_counts=-1.0), 'noise_std_counts=-1.0'),
        (lambda: LinearEncoderModel(-5), 'counts_per_meter=-5'),
        (lambda: Quantizer(0.0), 'resolution=0.0'),
        (lambda: ENCODER.angle_to_counts(math.inf), 'cannot quantise inf'),
        (lambda: VelocityEstimator(order=3), 'order=3'),
        (lambda: VelocityEstimator(window=2, order=2), 'window=2 must be an integer'),
        (lambda: VelocityEstimator(max_gap_s=0.0), 'max_gap_s=0.0'),
    ],
)
def test_invalid_settings_raise(build: object, match: str) -> None:
    assert callable(build)
    with pytest.raises(EncoderError, match=match):
        build()


@pytest.mark.parametrize('order', [1, 2])
def test_exact_on_a_ramp_after_warm_up(order: int) -> None:
    estimator = VelocityEstimator(window=10, order=order)
    assert estimator.update(0.0, 0.3) == 0.0
    for k in range(1, 30):
        t = k * 1e-3 + (0.3e-3 if k % 3 == 0 else 0.0)  # jittered times
        velocity = estimator.update(t, 0.3 - 1.7 * t)
        assert velocity == pytest.approx(-1.7, rel=1e-9)
        assert estimator.ready == (k >= 9)


def test_order_2_is_exact_on_a_parabola() -> None:
    estimator = VelocityEstimator(window=8, order=2)
    for k in range(20):
        t = 2.0 + k * 2e-3
        velocity = estimator.update(t, 0.1 + 0.5 * t - 3.0 * t * t)
        if k >= 2:
            assert velocity == pytest.approx(0.5 - 6.0 * t, rel=1e-7)


def swing_errors(order: int, window: int, drop_every: int = 0) -> tuple[float, float, float]:
    """Return RMS [deg/s], max [deg/s] and lag [ms] of the estimate on the quantised swing."""
    amplitude, omega, dt = math.radians(20.0), 2.0 * math.pi / 1.875, 1e-3
    estimator = VelocityEstimator(window, order)
    errors, accelerations = [], []
    for k in range(10000):
        if drop_every and k % drop_every == 0:
            continue
        t = k * dt
        phi = amplitude * math.sin(omega * t)
        velocity = estimator.update(t, ENCODER.counts_to_angle(ENCODER.angle_to_counts(phi)))
        if t >= 1.0:
            errors.append(velocity - amplitude * omega * math.cos(omega * t))
            accelerations.append(-amplitude * omega * omega * math.sin(omega * t))
    e, a = np.array(errors), np.array(accelerations)
    # v_est(t) ~ v(t - lag) = v(t) - a(t) lag: the lag is the least-squares fit of -e on a.
    lag = -float(e @ a) / float(a @ a)
    return math.degrees(math.sqrt(float(np.mean(e**2)))), math.degrees(np.abs(e).max()), lag * 1e3


def test_swing_velocity_error_and_lag() -> None:
    # Measured: 0.119 deg/s RMS, 0.384 deg/s max, 0.037 ms lag (20 deg, T = 1.875 s, 1 kHz,
    # 2^16 counts/rev, the defaults: quadratic over 40 samples).
    rms, worst, lag_ms = swing_errors(order=2, window=40)
    assert rms < 0.15
    assert worst < 0.5
    assert abs(lag_ms) < 0.1


def test_line_fit_lags_by_half_the_window() -> None:
    # Measured: 19.46 ms lag and 3.13 deg/s RMS: why the default is the quadratic.
    rms, _, lag_ms = swing_errors(order=1, window=40)
    assert lag_ms == pytest.approx(19.5, abs=0.5)
    assert rms > 2.5


def test_dropped_samples_are_taken_in_stride() -> None:
    # Every 7th sample lost: measured 0.130 deg/s RMS, 0.366 deg/s max, 0.056 ms lag.
    rms, worst, lag_ms = swing_errors(order=2, window=40, drop_every=7)
    assert rms < 0.15 and worst < 0.6 and abs(lag_ms) < 0.1


def test_long_gap_restarts_the_window() -> None:
    estimator = VelocityEstimator(window=5, order=1, max_gap_s=0.01)
    for k in range(10):
        estimator.update(k * 1e-3, 2.0 * k * 1e-3)
    assert estimator.ready
    assert estimator.update(1.0, 5.0) == 0.0  # a lone sample after the gap
    assert not estimator.ready
    assert estimator.update(1.001, 5.003) == pytest.approx(3.0)


def test_non_increasing_time_and_non_finite_samples_raise() -> None:
    estimator = VelocityEstimator()
    estimator.update(1.0, 0.0)
    with pytest.raises(NonIncreasingTimeError, match='not after the previous'):
        estimator.update(1.0, 0.0)
    with pytest.raises(NonIncreasingTimeError):
        estimator.update(0.5, 0.0)
    with pytest.raises(EncoderError, match='not finite'):
        estimator.update(2.0, math.nan)
    estimator.reset()
    assert estimator.velocity == 0.0 and not estimator.ready
    estimator.update(0.5, 0.0)
    assert issubclass(NonIncreasingTimeError, ValueError)


@pytest.mark.parametrize('model', [EncoderModel(2**16, noise_std_counts=3.0),
                                   LinearEncoderModel(1_000_000, noise_std_counts=0.5),
                                   EncoderModel(2**12)])
def test_measure_many_is_measure_at_every_value(model: EncoderModel | LinearEncoderModel
                                                ) -> None:
    values = np.linspace(-0.4, 0.4, 500)
    rng = np.random.default_rng(8)
    scalar = [model.measure(float(x), rng) for x in values]
    vector = model.measure_many(values, np.random.default_rng(8))
    assert vector.dtype == np.int64
    assert vector.tolist() == scalar


def test_measure_many_with_noise_needs_a_generator() -> None:
    with pytest.raises(EncoderError, match='needs a random generator'):
        EncoderModel(noise_std_counts=1.0).measure_many([0.0, 0.1])
    with pytest.raises(EncoderError, match='must be finite'):
        ENCODER.measure_many([0.0, math.inf])


def _swing(period: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    t = 5.0 + np.arange(n) * period
    return t, np.sin(3.0 * t) + 1e-4 * np.random.default_rng(9).normal(size=n)


@pytest.mark.parametrize(('window', 'order'), [(40, 2), (10, 2), (5, 1)])
def test_update_many_is_update_sample_by_sample(window: int, order: int) -> None:
    period = 2e-3
    t, x = _swing(period, 300)
    reference = VelocityEstimator(window, order, max_gap_s=None)
    expected = np.array([reference.update(ti, xi) for ti, xi in zip(t, x, strict=True)])
    block = VelocityEstimator(window, order, max_gap_s=None)
    # Blocks of one sample, blocks inside the filling window and blocks across it.
    spans = ((0, 1), (1, 3), (3, 17), (17, 18), (18, 120), (120, 300))
    got = np.concatenate([block.update_many(t[a:b], x[a:b], period_s=period) for a, b in spans])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10)
    # Its state is that of the sample-by-sample estimator: both go on alike.
    assert block.ready and block.velocity == got[-1]
    assert block.update(t[-1] + period, x[-1]) == pytest.approx(
        reference.update(t[-1] + period, x[-1]), abs=1e-10)
    # Without a period every sample goes through update: the same numbers exactly.
    exact = VelocityEstimator(window, order, max_gap_s=None)
    np.testing.assert_array_equal(exact.update_many(t, x), expected)


def test_update_many_takes_uneven_samples_and_gaps_one_by_one() -> None:
    t, x = _swing(1e-3, 200)
    uneven = np.delete(t, [60, 61, 130]), np.delete(x, [60, 61, 130])  # dropped samples
    reference = VelocityEstimator(20, 2, max_gap_s=None)
    expected = [reference.update(ti, xi) for ti, xi in zip(*uneven, strict=True)]
    block = VelocityEstimator(20, 2, max_gap_s=None)
    got = block.update_many(*uneven, period_s=1e-3)
    np.testing.assert_array_equal(got, expected)  # the fit of the actual times
    # After an even block, a short and a long block each with a sample dropped (both checks).
    reference = VelocityEstimator(20, 2, max_gap_s=None)
    expected = [reference.update(ti, xi) for ti, xi in zip(*uneven, strict=True)]
    block = VelocityEstimator(20, 2, max_gap_s=None)
    spans = ((0, 50), (50, 70), (70, 120), (120, uneven[0].size))  # drops at 60, 61 and 130
    got = np.concatenate([block.update_many(uneven[0][a:b], uneven[1][a:b], period_s=1e-3)
                          for a, b in spans])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(got[50:70], expected[50:70])  # through update, exactly
    np.testing.assert_array_equal(got[120:], expected[120:])
    # A gap beyond max_gap_s restarts the window, as in update.
    gapped = np.concatenate([t[:50], t[50:] + 1.0])
    with_gaps = VelocityEstimator(20, 2, max_gap_s=0.05)
    by_one = VelocityEstimator(20, 2, max_gap_s=0.05)
    expected = [by_one.update(ti, xi) for ti, xi in zip(gapped, x, strict=True)]
    np.testing.assert_allclose(with_gaps.update_many(gapped, x, period_s=1e-3), expected,
                               rtol=0, atol=1e-10)
    assert expected[50] == 0.0  # the lone sample after the gap


def test_update_many_rejects_bad_input() -> None:
    estimator = VelocityEstimator(5, 1)
    with pytest.raises(EncoderError, match='3 times for 2 positions'):
        estimator.update_many([0.0, 1e-3, 2e-3], [0.0, 0.0])
    with pytest.raises(EncoderError, match='period_s'):
        estimator.update_many([0.0], [0.0], period_s=0.0)
    with pytest.raises(NonIncreasingTimeError):
        estimator.update_many([0.0, 1e-3, 1e-3], [0.0, 0.0, 0.0], period_s=1e-3)
    with pytest.raises(EncoderError, match='not finite'):
        VelocityEstimator(3, 1).update_many(np.arange(8) * 1e-3, [0.0] * 7 + [math.nan],
                                            period_s=1e-3)
