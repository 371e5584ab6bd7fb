import math

import pytest
from sbj_planner.deviation import (
    LEFT,
    RIGHT,
    Deviation,
    Pending,
    SampleWindow,
    StateSample,
    mirrored_deviation,
    state_at,
)


def swing(t: float, amplitude: float = 0.35, omega: float = 2 * math.pi / 1.875) -> StateSample:
    return StateSample(t, amplitude * math.cos(omega * t),
                       -amplitude * omega * math.sin(omega * t))


@pytest.mark.parametrize(('phi', 'phi_dot', 'side', 'expected'), [
    (0.36, 0.01, LEFT, (0.01, 0.01)),
    (-0.36, -0.01, RIGHT, (0.01, 0.01)),
    (-0.34, 0.02, RIGHT, (-0.01, -0.02)),
])
def test_mirroring_makes_larger_amplitude_positive(phi, phi_dot, side, expected):
    assert mirrored_deviation(phi, phi_dot, side, 0.35) == pytest.approx(expected)


def test_bad_side_is_refused():
    with pytest.raises(ValueError, match='side must be'):
        mirrored_deviation(0.1, 0.0, 0, 0.35)


def test_hermite_interpolation_is_accurate_at_1khz():
    before, after = swing(0.4), swing(0.401)
    phi, phi_dot = state_at(before, after, 0.4004)
    exact = swing(0.4004)
    assert phi == pytest.approx(exact.phi, abs=1e-10)
    assert phi_dot == pytest.approx(exact.phi_dot, abs=1e-5)


def test_deviation_at_the_peak_of_a_larger_swing():
    window = SampleWindow()
    for k in range(2000):
        window.add(swing(k * 0.001, amplitude=0.36))
    result = window.deviation(1.875, LEFT, 0.35, max_gap_s=0.02)
    assert isinstance(result, Deviation)
    assert result.delta_phi == pytest.approx(0.01, abs=1e-9)
    assert result.delta_phi_dot == pytest.approx(0.0, abs=2e-3)
    assert result.sample_gap == pytest.approx(0.001)


def test_pending_until_a_sample_after_the_impact():
    window = SampleWindow()
    for k in range(100):
        window.add(swing(k * 0.005))
    assert window.deviation(0.6, LEFT, 0.35, 0.02) is Pending.NO_SAMPLE_AFTER
    window.add(swing(0.62))
    assert window.deviation(0.6, LEFT, 0.35, 0.02) is Pending.GAP_TOO_WIDE
    assert isinstance(window.deviation(0.6, LEFT, 0.35, 0.13), Deviation)


def test_dropped_samples_within_the_gap_still_interpolate():
    window = SampleWindow()
    for k in range(500):
        if k % 7 != 3:
            window.add(swing(k * 0.002))
    result = window.deviation(0.9375, RIGHT, 0.35, 0.02)
    assert isinstance(result, Deviation)
    assert result.delta_phi == pytest.approx(0.0, abs=1e-8)


def test_out_of_order_and_non_finite_samples_are_rejected_and_counted():
    window = SampleWindow()
    assert window.add(StateSample(1.0, 0.1, 0.0))
    assert not window.add(StateSample(0.5, 0.1, 0.0))
    assert not window.add(StateSample(1.5, math.nan, 0.0))
    assert window.rejected == 2


def test_old_samples_are_dropped():
    window = SampleWindow(keep_s=0.5)
    for k in range(2000):
        window.add(swing(k * 0.001))
    assert window.deviation(0.5, LEFT, 0.35, 0.02) is Pending.NO_SAMPLE_BEFORE
