"""Paddle trajectory interpolation and the buffer that composes successive trajectories."""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.polynomial import Polynomial
from numpy.testing import assert_allclose
import pytest
from sbj_model.trajectory import (
    NotCoveredError,
    PaddleSetpoint,
    PaddleTrajectory,
    TrajectoryBuffer,
    TrajectoryError,
    TrajectoryRejectedError,
)

START = 1000.0


def from_polynomial(poly: Polynomial, t: np.ndarray, *, quintic: bool) -> PaddleTrajectory:
    d1, d2 = poly.deriv(1), poly.deriv(2)
    return PaddleTrajectory(START, t, poly(t), d1(t), d2(t) if quintic else None)


@pytest.mark.parametrize(('degree', 'quintic'), [(5, True), (3, False)])
@pytest.mark.parametrize('seed', range(5))
def test_polynomial_of_the_order_is_reproduced(degree: int, quintic: bool, seed: int) -> None:
    rng = np.random.default_rng(seed)
    poly = Polynomial(rng.normal(0.0, 1.0, degree + 1))
    t = np.sort(rng.uniform(0.0, 2.0, 6))
    t[0] = 0.0
    trajectory = from_polynomial(poly, t, quintic=quintic)
    tq = np.linspace(t[0], t[-1], 997)
    z, dz, ddz = trajectory.sample_many(tq + START)
    assert_allclose(z, poly(tq), rtol=1e-9, atol=1e-9)
    assert_allclose(dz, poly.deriv(1)(tq), rtol=1e-9, atol=1e-8)
    assert_allclose(ddz, poly.deriv(2)(tq), rtol=1e-9, atol=1e-7)
    for tk in tq[::50]:
        point = trajectory.sample(tk + START)
        assert point is not None
        assert_allclose(point, (poly(tk), poly.deriv(1)(tk), poly.deriv(2)(tk)),
                        rtol=1e-9, atol=1e-7)


def test_cubic_does_not_reproduce_a_quintic() -> None:
    poly = Polynomial([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    t = np.linspace(0.0, 1.0, 4)
    quintic = from_polynomial(poly, t, quintic=True)
    cubic = from_polynomial(poly, t, quintic=False)
    tq = START + 0.5
    assert quintic.sample(tq) == pytest.approx(tuple(
        f(0.5) for f in (poly, poly.deriv(1), poly.deriv(2))), rel=1e-9)
    point = cubic.sample(tq)
    assert point is not None and abs(point.position - poly(0.5)) > 1e-4


@pytest.mark.parametrize('quintic', [True, False])
def test_knots_are_exact(quintic: bool) -> None:
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.01, 0.2, 9)) - 0.01
    z, v, a = rng.uniform(0.0, 0.18, 9), rng.normal(0.0, 1.0, 9), rng.normal(0.0, 20.0, 9)
    trajectory = PaddleTrajectory(START, t, z, v, a if quintic else None)
    for k, tk in enumerate(t):
        point = trajectory.sample(START + tk)
        assert point is not None
        assert point.position == pytest.approx(z[k], rel=1e-12, abs=1e-14)
        assert point.velocity == pytest.approx(v[k], rel=1e-9, abs=1e-12)
        if quintic:
            assert point.acceleration == pytest.approx(a[k], rel=1e-7, abs=1e-9)


def test_quintic_is_c2_and_cubic_c1() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 6)
    z, v, a = rng.uniform(0.0, 0.18, 6), rng.normal(0.0, 1.0, 6), rng.normal(0.0, 20.0, 6)
    eps = 1e-9
    for accelerations, smooth in ((a, 3), (None, 2)):
        trajectory = PaddleTrajectory(START, t, z, v, accelerations)
        for tk in t[1:-1]:
            left = trajectory.sample_many([START + tk - eps])
            right = trajectory.sample_many([START + tk + eps])
            for k, tol in zip(range(smooth), (1e-7, 1e-5, 1e-3), strict=False):
                assert left[k][0] == pytest.approx(right[k][0], abs=tol)
        if accelerations is None:
            jumps = [abs(trajectory.sample_many([START + tk - eps])[2][0]
                         - trajectory.sample_many([START + tk + eps])[2][0]) for tk in t[1:-1]]
            assert max(jumps) > 1.0


def test_coverage_and_the_outside_signal() -> None:
    trajectory = PaddleTrajectory.from_points(START, [0.1, 0.5], [0.0, 0.1], [0.0, 0.0])
    assert trajectory.begin_time_s == START + 0.1
    assert trajectory.end_time_s == START + 0.5
    assert trajectory.covers(START + 0.1) and trajectory.covers(START + 0.5)
    assert not trajectory.covers(START + 0.05)
    assert trajectory.sample(START + 0.09) is None
    assert trajectory.sample(START + 0.5000001) is None
    assert trajectory.sample(math.nan) is None
    assert trajectory.sample(START + 0.5) == pytest.approx((0.1, 0.0, -0.6 / 0.4**2))
    with pytest.raises(NotCoveredError, match=r'index 1\) is outside'):
        trajectory.sample_many([START + 0.2, START + 0.6])
    with pytest.raises(NotCoveredError):
        trajectory.sample_many([math.nan])


def test_sample_many_agrees_with_sample_and_keeps_shape() -> None:
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 0.9, 10)
    trajectory = PaddleTrajectory(START, t, rng.uniform(0, 0.18, 10), rng.normal(size=10),
                                  rng.normal(size=10))
    tq = START + rng.uniform(0.0, 0.9, (4, 5))
    z, dz, ddz = trajectory.sample_many(tq)
    assert z.shape == (4, 5)
    for index in np.ndindex(tq.shape):
        assert trajectory.sample(float(tq[index])) == (z[index], dz[index], ddz[index])


def test_sample_returns_a_named_setpoint() -> None:
    trajectory = PaddleTrajectory.from_points(0.0, [0.0, 1.0], [0.0, 1.0], [1.0, 1.0])
    point = trajectory.sample(0.25)
    assert isinstance(point, PaddleSetpoint)
    assert point == pytest.approx((0.25, 1.0, 0.0))


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'t': [0.0]}, r'at least 2 points'),
        ({'t': [0.0, 0.1, 0.1]}, r't\[2\] = 0.1 s is not after t\[1\]'),
        ({'t': [0.0, 0.2, 0.1]}, r't\[2\] = 0.1 s is not after'),
        ({'t': [-0.1, 0.1, 0.2]}, r't\[0\] = -0.1 s is negative'),
        ({'positions': [0.0, math.nan, 0.0]}, r'positions\[1\] = nan is not finite'),
        ({'velocities': [0.0, 0.0, math.inf]}, r'velocities\[2\] = inf is not finite'),
        ({'accelerations': [0.0, 0.0]}, r'accelerations has 2 values for 3 times'),
        ({'positions': [[0.0, 0.0, 0.0]]}, r'positions must be one-dimensional'),
        ({'start_time_s': math.inf}, r'start_time_s=inf is not finite'),
        ({'t': ['a', 'b', 'c']}, r't must be a sequence of numbers'),
    ],
)
def test_invalid_trajectories_raise(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {
        'start_time_s': 0.0,
        't': [0.0, 0.1, 0.2],
        'positions': [0.0, 0.01, 0.02],
        'velocities': [0.0, 0.1, 0.0],
        'accelerations': None,
    }
    args.update(kwargs)
    if kwargs.get('t') == [0.0]:
        args.update(positions=[0.0], velocities=[0.0])
    with pytest.raises(TrajectoryError, match=match):
        PaddleTrajectory(**args)  # type: ignore[arg-type]


def test_arrays_are_copied_and_read_only() -> None:
    z = np.array([0.0, 0.1])
    trajectory = PaddleTrajectory(0.0, np.array([0.0, 1.0]), z, np.zeros(2))
    z[1] = 5.0
    assert trajectory.positions[1] == 0.1
    with pytest.raises(ValueError, match='read-only'):
        trajectory.positions[0] = 1.0
    assert not trajectory.quintic


def test_sample_is_cheap_enough_for_1_khz() -> None:
    t = np.linspace(0.0, 1.0, 201)
    trajectory = PaddleTrajectory(START, t, 0.09 + 0.05 * np.sin(t), 0.05 * np.cos(t),
                                  -0.05 * np.sin(t))
    times = (START + np.linspace(0.0, 1.0, 20000)).tolist()
    begin = time.perf_counter()
    for tk in times:
        trajectory.sample(tk)
    per_call = (time.perf_counter() - begin) / len(times)
    # About 1 us on the development machine; the bound only catches a gross regression.
    assert per_call < 50e-6


def segment(begin: float, duration: float, z0: float, z1: float) -> PaddleTrajectory:
    """Return a rest-to-rest trajectory from z0 to z1 beginning at `begin`."""
    return PaddleTrajectory.from_points(begin, [0.0, duration], [z0, z1], [0.0, 0.0],
                                        [0.0, 0.0])


def test_buffer_new_trajectory_replaces_the_old_from_its_begin() -> None:
    buffer = TrajectoryBuffer()
    assert buffer.sample(0.0) is None and buffer.end_time_s is None
    old = segment(0.0, 2.0, 0.0, 0.1)
    buffer.accept(old, now_s=0.0)
    new = segment(1.0, 2.0, 0.05, 0.15)
    buffer.accept(new, now_s=0.5)
    assert buffer.sample(0.999) == old.sample(0.999)
    assert buffer.sample(1.0) == new.sample(1.0)
    assert buffer.sample(2.5) == new.sample(2.5)
    assert buffer.sample(3.0001) is None
    assert buffer.end_time_s == 3.0
    assert buffer.covers(2.9) and not buffer.covers(3.1)


def test_buffer_a_gap_has_no_setpoint() -> None:
    buffer = TrajectoryBuffer()
    buffer.accept(segment(0.0, 1.0, 0.0, 0.1), now_s=0.0)
    buffer.accept(segment(2.0, 1.0, 0.1, 0.0), now_s=0.5)
    assert buffer.sample(0.5) is not None
    assert buffer.sample(1.5) is None and not buffer.covers(1.5)
    assert buffer.sample(2.5) is not None


def test_buffer_earlier_begin_drops_queued_trajectories() -> None:
    buffer = TrajectoryBuffer()
    first = segment(0.0, 10.0, 0.0, 0.1)
    later = segment(5.0, 1.0, 0.1, 0.0)
    buffer.accept(first, now_s=0.0)
    buffer.accept(later, now_s=1.0)
    sooner = segment(3.0, 1.0, 0.02, 0.05)
    buffer.accept(sooner, now_s=2.0)
    assert buffer.sample(2.9) == first.sample(2.9)
    assert buffer.sample(3.5) == sooner.sample(3.5)
    assert buffer.sample(5.5) is None  # `later` began after `sooner`: replaced
    assert len(buffer) == 2


def test_buffer_drops_pieces_in_the_past() -> None:
    buffer = TrajectoryBuffer()
    for k in range(10):
        buffer.accept(segment(float(k), 1.0, 0.0, 0.1), now_s=float(k))
    assert len(buffer) == 1
    buffer.clear()
    assert len(buffer) == 0 and buffer.sample(9.5) is None


def test_buffer_rejects_a_trajectory_that_begins_before_now() -> None:
    buffer = TrajectoryBuffer()
    with pytest.raises(TrajectoryRejectedError, match='before now'):
        buffer.accept(segment(0.0, 1.0, 0.0, 0.1), now_s=0.001)
    buffer.accept(segment(0.001, 1.0, 0.0, 0.1), now_s=0.001)
    assert buffer.covers(0.001)


def test_buffer_sample_many_is_sample_at_every_time() -> None:
    buffer = TrajectoryBuffer()
    rng = np.random.default_rng(5)
    # Overlapping, replacing and gapped pieces; NaN where `sample` says None.
    for begin, length in ((0.0, 1.0), (0.5, 0.7), (1.5, 0.4), (1.6, 0.2), (2.5, 0.3)):
        t = np.linspace(0.0, length, 9)
        buffer.accept(PaddleTrajectory(begin, t, rng.uniform(0.05, 0.15, 9),
                                       rng.uniform(-0.5, 0.5, 9)), 0.0)
    times = np.append(np.arange(-0.1, 3.0, 1e-3), math.nan)
    z, dz, ddz = buffer.sample_many(times)
    assert z.shape == dz.shape == ddz.shape == times.shape
    uncovered = 0
    for i, t_abs in enumerate(times.tolist()):
        expected = buffer.sample(t_abs)
        if expected is None:
            uncovered += 1
            assert math.isnan(z[i]) and math.isnan(dz[i]) and math.isnan(ddz[i]), t_abs
        else:
            assert z[i] == pytest.approx(expected.position, abs=1e-15)
            assert dz[i] == pytest.approx(expected.velocity, abs=1e-13)
            assert ddz[i] == pytest.approx(expected.acceleration, abs=1e-10)
    assert uncovered > 100  # before 0, the gaps 1.2-1.5 and 2.0-2.5, after 2.8, and NaN
    empty = TrajectoryBuffer().sample_many([0.0, 1.0])
    assert all(np.all(np.isnan(values)) for values in empty)
