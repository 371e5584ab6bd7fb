"""The paddle limiter: invariants over any input sequence, tracking, braking, reporting."""

from __future__ import annotations

import math

from hypothesis import assume, given, settings
from hypothesis import strategies as st
import pytest
from sbj_model.limits import (
    LimitedSetpoint,
    LimiterError,
    LimiterState,
    LimiterStats,
    LimitReason,
    PaddleLimiter,
    PaddleLimits,
    UnrecoverableStateError,
    brake_to_hold,
    is_recoverable,
    limit_step,
)

LIMITS = PaddleLimits()
# Float slack of the checks: a few ulps on velocities and positions.
ACC_RTOL = 1e-9
POS_ATOL = 1e-12


def check_step(
    limits: PaddleLimits, before: LimiterState, out: LimitedSetpoint, dt: float
) -> None:
    """Assert every limit and the discrete kinematics for one step."""
    p0, v0 = before.position, before.velocity
    assert limits.z_min <= out.position <= limits.z_max
    assert abs(out.velocity) <= limits.v_max
    assert abs(out.velocity - v0) <= limits.a_max * dt * (1.0 + ACC_RTOL)
    assert out.acceleration == pytest.approx((out.velocity - v0) / dt, rel=1e-12, abs=1e-9)
    assert abs(out.position - (p0 + 0.5 * (v0 + out.velocity) * dt)) <= POS_ATOL
    assert is_recoverable(limits, out.state)
    # The piecewise-quadratic motion inside the step bulges past a wall by < 0.05 a dt^2.
    if v0 * out.velocity < 0.0:
        apex = p0 + math.copysign(v0 * v0 / (2.0 * abs(out.acceleration)), v0)
        bulge = 0.05 * limits.a_max * dt * dt
        assert limits.z_min - bulge <= apex <= limits.z_max + bulge


@st.composite
def limits_strategy(draw: st.DrawFn) -> PaddleLimits:
    z_min = draw(st.floats(-0.5, 0.5))
    stroke = draw(st.floats(1e-3, 1.0))
    return PaddleLimits(
        z_min=z_min,
        z_max=z_min + stroke,
        v_max=draw(st.floats(0.01, 10.0)),
        a_max=draw(st.floats(0.1, 100.0)),
    )


@st.composite
def state_strategy(draw: st.DrawFn, limits: PaddleLimits) -> LimiterState:
    """Draw a state inside the limits from which the axis can still stop in the stroke."""
    p = draw(st.floats(limits.z_min, limits.z_max))
    v = draw(st.floats(-limits.v_max, limits.v_max))
    room = limits.z_max - p if v > 0.0 else p - limits.z_min
    v_stop = math.sqrt(2.0 * limits.a_max * room)
    return LimiterState(p, math.copysign(min(abs(v), v_stop * (1.0 - 1e-12)), v))


def target_strategy(limits: PaddleLimits) -> st.SearchStrategy[float | None]:
    span = limits.z_max - limits.z_min
    return st.one_of(
        st.none(),
        st.floats(allow_nan=True, allow_infinity=True),
        st.floats(limits.z_min - span, limits.z_max + span),
        st.sampled_from([limits.z_min, limits.z_max, -1e300, 1e300, math.nan, -math.inf]),
    )


velocity_strategy = st.one_of(
    st.none(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-20.0, 20.0),
)
dt_strategy = st.floats(1e-4, 5e-3)


@st.composite
def scenario(draw: st.DrawFn, random_limits: bool) -> tuple[PaddleLimits, LimiterState, list[
        tuple[float | None, float | None, float]]]:
    limits = draw(limits_strategy()) if random_limits else LIMITS
    state = draw(state_strategy(limits))
    # Targets are held for a random number of cycles, so the axis gets up to speed too.
    commands = draw(st.lists(
        st.tuples(target_strategy(limits), velocity_strategy, dt_strategy,
                  st.integers(1, 60)),
        min_size=1, max_size=12,
    ))
    steps = [(z, v, dt) for z, v, dt, repeat in commands for _ in range(repeat)]
    return limits, state, steps


def run_checked(limits: PaddleLimits, state: LimiterState,
                steps: list[tuple[float | None, float | None, float]]) -> None:
    for target, target_velocity, dt in steps:
        out = limit_step(limits, state, target, dt, target_velocity)
        check_step(limits, state, out, dt)
        if target is None:
            assert out.reason == LimitReason.STALE
        elif not math.isfinite(target) or (
            target_velocity is not None and not math.isfinite(target_velocity)
        ):
            assert out.reason == LimitReason.NON_FINITE
        elif not limits.z_min <= target <= limits.z_max:
            assert LimitReason.POSITION in out.reason
        state = out.state


@settings(max_examples=300, deadline=None)
@given(scenario(random_limits=False))
def test_no_input_sequence_breaks_a_limit(
    case: tuple[PaddleLimits, LimiterState, list[tuple[float | None, float | None, float]]],
) -> None:
    run_checked(*case)


@settings(max_examples=300, deadline=None)
@given(scenario(random_limits=True))
def test_no_input_sequence_breaks_any_limits(
    case: tuple[PaddleLimits, LimiterState, list[tuple[float | None, float | None, float]]],
) -> None:
    run_checked(*case)


@settings(max_examples=300, deadline=None)
@given(st.data(), st.floats(1e-4, 5e-3), st.booleans())
def test_constant_target_is_reached_and_held(
    data: st.DataObject, dt: float, random_limits: bool
) -> None:
    limits = data.draw(limits_strategy()) if random_limits else LIMITS
    state = data.draw(state_strategy(limits))
    z_min, z_max = limits.z_min, limits.z_max
    target = data.draw(st.one_of(
        st.floats(z_min, z_max),
        st.sampled_from([z_min, z_max, math.nextafter(z_max, 0.0), math.nextafter(z_min, 1.0)]),
    ))
    a, v_max = limits.a_max, limits.v_max
    stroke = z_max - z_min
    # Time-optimal rest-to-rest travel over the whole stroke, after stopping first.
    if math.sqrt(a * stroke) <= v_max:
        travel = 2.0 * math.sqrt(stroke / a)
    else:
        travel = stroke / v_max + v_max / a
    n_bound = math.ceil((abs(state.velocity) / a + travel) / dt) + 8
    assume(n_bound <= 4000)  # keeps CI fast; the default limits always pass this
    history = []
    for _ in range(n_bound + 20):
        out = limit_step(limits, state, target, dt)
        check_step(limits, state, out, dt)
        history.append(out)
        state = out.state
    tail = history[n_bound:]
    assert all(abs(s.position - target) <= 1e-12 and s.velocity == 0.0 for s in tail)


def sine(t: float) -> tuple[float, float]:
    omega = 2.0 * math.pi / 1.875
    return 0.09 - 0.06 * math.cos(omega * t), 0.06 * omega * math.sin(omega * t)


@pytest.mark.parametrize('dt', [1e-3, 5e-3, 1e-4])
def test_feasible_sine_is_tracked_without_clamps(dt: float) -> None:
    limiter = PaddleLimiter(LIMITS, LimiterState(*sine(0.0)))
    worst = 0.0
    for k in range(1, round(3.75 / dt)):
        z, v = sine(k * dt)
        out = limiter.step(z, dt, v)
        worst = max(worst, abs(out.position - z))
    assert limiter.stats.clamped == 0
    # Tracking error is the trapezoid's jerk * dt^3 / 12 (the law is deadbeat): ~1e-10 m at 1 ms.
    assert worst < 2e-7 * (dt / 5e-3) ** 3 + 1e-12


def test_sine_with_varying_dt_is_tracked() -> None:
    limiter = PaddleLimiter(LIMITS, LimiterState(*sine(0.0)))
    t = 0.0
    for k in range(3000):
        dt = 1e-3 * (0.5 + (k * 7919 % 13) / 13.0)
        t += dt
        z, v = sine(t)
        out = limiter.step(z, dt, v)
        assert abs(out.position - z) < 1e-8
    assert limiter.stats.clamped == 0


@pytest.mark.parametrize('dt', [1e-3, 5e-3])
def test_step_target_is_reached_time_optimally(dt: float) -> None:
    limiter = PaddleLimiter(LIMITS, LimiterState(0.0))
    history = [limiter.step(0.15, dt) for _ in range(round(0.4 / dt))]
    # The two-step landing passes the target by at most a_max dt^2 / 16 (module doc).
    assert max(s.position for s in history) <= 0.15 + LIMITS.a_max * dt * dt / 16.0
    settled = next(i for i, s in enumerate(history) if s.position == 0.15 and s.velocity == 0.0)
    # Bang-bang over 0.15 m at 20 m/s^2 (peak speed 1.7 m/s < v_max) takes 0.173 s.
    assert settled * dt <= 2.0 * math.sqrt(0.15 / LIMITS.a_max) + 5 * dt
    assert all(s.position == 0.15 and s.velocity == 0.0 for s in history[settled:])
    assert limiter.stats.count(LimitReason.ACCELERATION) > 0


def test_target_beyond_the_wall_stops_at_the_wall() -> None:
    dt = 1e-3
    limits = PaddleLimits(v_max=1.0)
    limiter = PaddleLimiter(limits, LimiterState(0.0))
    history = [limiter.step(0.5, dt) for _ in range(400)]
    assert max(s.velocity for s in history) == limits.v_max
    assert all(s.position <= limits.z_max for s in history)
    assert history[-1].state == LimiterState(limits.z_max, 0.0)
    assert limiter.stats.count(LimitReason.POSITION) == 400


def test_full_speed_toward_a_wall_stops_before_it() -> None:
    dt = 1e-3
    v0 = 2.5
    state = LimiterState(LIMITS.z_max - v0 * v0 / (2.0 * LIMITS.a_max), v0)
    for _ in range(200):
        out = limit_step(LIMITS, state, 1e9, dt, 3.0)
        check_step(LIMITS, state, out, dt)
        state = out.state
    assert state == LimiterState(LIMITS.z_max, 0.0)


def test_full_speed_one_mm_from_the_wall_is_unrecoverable() -> None:
    state = LimiterState(LIMITS.z_max - 1e-3, LIMITS.v_max)
    assert not is_recoverable(LIMITS, state)
    with pytest.raises(UnrecoverableStateError, match='cannot stop inside'):
        limit_step(LIMITS, state, 0.1, 1e-3)
    with pytest.raises(UnrecoverableStateError):
        PaddleLimiter(LIMITS, state)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_target_holds_still(bad: float) -> None:
    state = LimiterState(0.07)
    for _ in range(10):
        out = limit_step(LIMITS, state, bad, 1e-3)
        assert out.reason == LimitReason.NON_FINITE and out.clamped
        assert out.state == state
    out = limit_step(LIMITS, state, 0.07, 1e-3, bad)
    assert out.reason == LimitReason.NON_FINITE and out.state == state


@pytest.mark.parametrize('v0', [2.5, -2.5, 0.7, 1e-4])
@pytest.mark.parametrize('dt', [1e-3, 2.5e-3])
def test_stale_brakes_at_a_max_and_holds(v0: float, dt: float) -> None:
    start = 0.01 if v0 > 0.0 else 0.17
    state = LimiterState(start, v0)
    brake_time = abs(v0) / LIMITS.a_max + dt
    for k in range(1, 400):
        out = brake_to_hold(LIMITS, state, dt)
        assert out.reason == LimitReason.STALE
        check_step(LIMITS, state, out, dt)
        if k * dt > brake_time:
            assert out.velocity == 0.0 and out.position == state.position
        state = out.state
    assert abs(state.position - start) <= v0 * v0 / (2.0 * LIMITS.a_max) + abs(v0) * dt


def test_stale_at_the_wall_stops_within_one_extra_cycle() -> None:
    dt = 1e-3
    v0 = 0.6 * LIMITS.a_max * dt  # the last braking step before the wall
    state = LimiterState(LIMITS.z_max - v0 * v0 / (2.0 * LIMITS.a_max), v0)
    history = []
    for _ in range(5):
        out = brake_to_hold(LIMITS, state, dt)
        check_step(LIMITS, state, out, dt)
        history.append(out)
        state = out.state
    assert history[1].velocity == 0.0 and history[-1].state == history[1].state


@pytest.mark.parametrize('dt', [0.0, -1e-3, math.nan, math.inf, 1e-12, 1e4])
def test_bad_dt_raises(dt: float) -> None:
    with pytest.raises(LimiterError, match='dt='):
        limit_step(LIMITS, LimiterState(0.1), 0.1, dt)


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'z_min': 0.2}, 'below z_max'),
        ({'v_max': 0.0}, 'v_max'),
        ({'a_max': -1.0}, 'a_max'),
        ({'z_max': math.nan}, 'not finite'),
    ],
)
def test_invalid_limits_raise(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(LimiterError, match=match):
        PaddleLimits(**kwargs)


def test_non_finite_state_raises() -> None:
    with pytest.raises(LimiterError, match='not finite'):
        LimiterState(math.nan)
    assert issubclass(LimiterError, ValueError)


def test_stats_count_each_reason() -> None:
    stats = LimiterStats()
    stats.add(LimitedSetpoint(0.1, 0.0, 0.0))
    stats.add(LimitedSetpoint(0.1, 0.0, 0.0, LimitReason.POSITION | LimitReason.ACCELERATION))
    stats.add(LimitedSetpoint(0.1, 0.0, 0.0, LimitReason.STALE))
    assert (stats.cycles, stats.clamped) == (3, 2)
    assert stats.count(LimitReason.POSITION) == 1
    assert stats.count(LimitReason.ACCELERATION) == 1
    assert stats.count(LimitReason.VELOCITY) == 0
    assert stats.as_dict() == {
        'cycles': 3, 'clamped': 2, 'position': 1, 'velocity': 0, 'acceleration': 1,
        'non_finite': 0, 'stale': 1,
    }
    assert stats.summary() == '3 cycles, 2 clamped (position 1, acceleration 1, stale 1)'


def test_limiter_keeps_state_and_resets() -> None:
    limiter = PaddleLimiter(LIMITS, LimiterState(0.05))
    out = limiter.step(0.06, 1e-3)
    assert limiter.state == out.state
    limiter.reset(LimiterState(0.1))
    assert limiter.state == LimiterState(0.1) and limiter.stats.cycles == 1
    with pytest.raises(UnrecoverableStateError):
        limiter.reset(LimiterState(0.3))


def test_target_velocity_beyond_v_max_is_clamped() -> None:
    limiter = PaddleLimiter(PaddleLimits(z_max=10.0), LimiterState(0.0, 3.0))
    z = 0.0
    for _ in range(100):
        z += 5.0 * 1e-3
        out = limiter.step(z, 1e-3, 5.0)
        assert LimitReason.VELOCITY in out.reason
        assert out.velocity == 3.0
