"""The paddle swing-up controller on the planning model (pure: no plant, no ROS)."""

from __future__ import annotations

from collections.abc import Iterator
import dataclasses
import math

import numpy as np
import pytest
from sbj_model import integrator_step, juggling_constants, load_params, scaled
from sbj_planner.alignment import plan_approach
from sbj_planner.cycle import PaddlePlan
from sbj_planner.deviation import StateSample
from sbj_planner.swing_up import (
    Strategy,
    SwingUpConfig,
    SwingUpController,
    SwingUpError,
    SwingUpPhase,
    check_plan,
    plan_state,
)

PARAMS = load_params()
TARGET = math.radians(20.0)
COUNTS_PER_RAD = 2**16 / (2.0 * math.pi)


@pytest.fixture(scope='module')
def step() -> object:
    return integrator_step(PARAMS, 1e-3)


@dataclasses.dataclass
class Run:
    controller: SwingUpController
    plans: list[tuple[float, PaddlePlan]]
    t_end: float


def swing(step: object, controller: SwingUpController, phi0_deg: float, duration_s: float,
          *, true_phi_dot0: float = 0.0, stop_when_done: bool = True) -> Run:
    """Run the controller on the model: 1 kHz RK4, the paddle following its plans exactly.

    The controller sees the angle quantised to 2^16 counts/rev at 200 Hz (phi' unused).
    """
    z0 = controller.z_hold
    plan = controller.start(0.0, z0)
    plans = [(0.0, plan)]
    pending: list[PaddlePlan] = []
    s = np.array([math.radians(phi0_deg), true_phi_dot0, z0, 0.0])
    k = 0
    while k < round(duration_s * 1000):
        t0, t1 = k * 1e-3, (k + 1) * 1e-3
        while pending and pending[0].start <= t0 + 1e-9:
            plan = pending.pop(0)
        _, _, u = plan_state(plan, 0.5 * (t0 + t1))
        s = np.asarray(step(s, u), dtype=float).ravel()  # type: ignore[operator]
        z, v, _ = plan_state(plan, t1)
        s[2], s[3] = z, v
        k += 1
        if k % 5 == 0:
            phi = round(s[0] * COUNTS_PER_RAD) / COUNTS_PER_RAD
            new = controller.update(StateSample(t1, phi, 0.0), z)
            if new is not None:
                plans.append((t1, new))
                pending.append(new)
            if stop_when_done and controller.done:
                break
    return Run(controller, plans, k * 1e-3)


def amplitudes_deg(controller: SwingUpController) -> np.ndarray:
    return np.degrees([abs(p.phi) for p in controller.peaks])


def test_pumping_grows_every_half_swing_within_the_limits(step: object) -> None:
    run = swing(step, SwingUpController(PARAMS, TARGET, 'pumping'), 3.0, 6.0)
    amps = amplitudes_deg(run.controller)
    ratios = amps[2:] / amps[1:-1]
    assert amps.size >= 6
    # 7.0 % a half-swing on the plant (docs/benchmarks.md); the first half-swing starts from
    # the hold at the hand-over height, not from the bottom of the stroke.
    assert np.all(ratios > 1.065), ratios
    for (t_sample, plan), (_, previous) in zip(run.plans[1:], run.plans, strict=False):
        assert plan.start >= t_sample + run.controller.config.latency_s - 1e-9
        z, v, _ = plan_state(previous, plan.start)
        assert z == pytest.approx(plan.z[0], abs=1e-9)
        assert v == pytest.approx(plan.z_dot[0], abs=1e-9)
        # Every plan covers the half-swing after the next peak too.
        assert plan.end > t_sample + 2.0
        checked = check_plan(PARAMS, plan)
        assert checked.z_min >= PARAMS.z_p_min + 0.001 - 1e-9
        assert checked.u_max <= 0.98 * PARAMS.u_max + 1e-9
    # The knots sit on the 1 ms grid, where a 1 kHz limiter follows them exactly.
    knots = np.concatenate([plan.t for _, plan in run.plans])
    assert np.allclose(knots * 1000.0, np.round(knots * 1000.0), atol=1e-6)


def test_pumping_is_robust_to_a_five_percent_model_error() -> None:
    true = scaled(PARAMS, m1=1.05, m2=0.95, m3=1.05, c_d=0.95)
    run = swing(integrator_step(true, 1e-3), SwingUpController(PARAMS, TARGET), 3.0, 5.0)
    amps = amplitudes_deg(run.controller)
    assert np.all(amps[2:] / amps[1:-1] > 1.065)


def test_hand_over_holds_the_paddle_at_rest_for_plan_approach(step: object) -> None:
    controller = SwingUpController(PARAMS, TARGET, Strategy.PUMPING)
    run = swing(step, controller, 18.0, 8.0)
    assert controller.done and controller.status is SwingUpPhase.DONE
    handover = controller.handover
    assert handover is not None
    assert controller.finished_at == handover.peak.t
    assert TARGET - math.radians(0.3) <= handover.amplitude <= TARGET
    # From the final peak on, the last plan holds the paddle at rest at z_hold...
    plan = run.plans[-1][1]
    constants = juggling_constants(PARAMS, TARGET)
    for t in np.linspace(handover.peak.t, handover.peak.t + 2.0 * constants.flight_time, 50):
        z, v, u = plan_state(plan, float(t))
        assert (z, v, u) == pytest.approx((handover.z_hold, 0.0, 0.0), abs=1e-9)
    assert handover.hold_until >= handover.peak.t + 2.0 * constants.flight_time
    assert handover.z_hold == pytest.approx(float(constants.state_after_left_strike[2]))
    # ... which is what the start-up approach to the first strike assumes.
    approach = plan_approach(PARAMS, TARGET, handover.peak, handover.peak_state)
    assert approach.transition.z[0] == pytest.approx(handover.z_hold)
    assert approach.first_impact.time == pytest.approx(
        handover.peak.t + 2.0 * constants.flight_time)
    assert max(abs(e) for e in approach.predicted_error) < math.radians(0.5)
    # Done: no more plans.
    assert controller.update(StateSample(run.t_end + 0.005, 0.0, 0.0), handover.z_hold) is None


def test_optimal_strategy_pumps_at_least_as_well_as_its_guess(step: object) -> None:
    controller = SwingUpController(PARAMS, TARGET, 'optimal')
    run = swing(step, controller, 3.0, 4.0)
    amps = amplitudes_deg(controller)
    stats = controller.stats
    assert stats.ocp_solves >= 3 and stats.ocp_failures == 0
    assert np.all(amps[2:] / amps[1:-1] > 1.065)
    for _, plan in run.plans:
        check_plan(PARAMS, plan)


def test_without_a_swing_it_waits_with_the_paddle_covered_then_times_out() -> None:
    config = SwingUpConfig(hold_after_s=2.0, max_duration_s=6.0)
    controller = SwingUpController(PARAMS, TARGET, config=config)
    plan = controller.start(0.0, 0.1)
    assert controller.status is SwingUpPhase.WAITING
    for k in range(1, 1500):
        t = k * 0.005
        new = controller.update(StateSample(t, 1e-4 * math.sin(3.4 * t), 0.0), 0.1)
        if new is not None:
            assert new.start >= t
            plan = new
        assert plan.end >= t + 0.5
        if controller.status is SwingUpPhase.TIMED_OUT:
            break
    assert controller.status is SwingUpPhase.TIMED_OUT and not controller.done
    assert plan_state(plan, plan.end) == pytest.approx((0.1, 0.0, 0.0))


def bang_bang(z0: float, z1: float, a: float, t0: float = 0.0) -> PaddlePlan:
    half = math.sqrt(abs(z1 - z0) / a)
    sign = math.copysign(a, z1 - z0)
    mid = 0.5 * (z0 + z1)
    return PaddlePlan(np.array([t0, t0 + half, t0 + 2.0 * half]), np.array([z0, mid, z1]),
                      np.array([0.0, sign * half, 0.0]), np.array([sign, -sign, 0.0]))


def test_check_plan_reports_the_extremes_of_a_move() -> None:
    checked = check_plan(PARAMS, bang_bang(0.01, 0.17, 19.0))
    assert checked.z_min == pytest.approx(0.01)
    assert checked.z_max == pytest.approx(0.17)
    assert checked.v_max == pytest.approx(math.sqrt(0.16 * 19.0))
    assert checked.u_max == pytest.approx(19.0)
    assert checked.travel == pytest.approx(0.16)


@pytest.mark.parametrize(('plan', 'words'), [
    (bang_bang(0.01, 0.17, 19.8), 'planning limit'),
    (bang_bang(0.0005, 0.1, 19.0), 'leaves the stroke'),
    # Both knots inside, but it turns between them at 0.1794 m: past the stroke.
    (PaddlePlan(np.array([0.0, 0.04]), np.array([0.175, 0.1766]), np.array([0.4, -0.32]),
                np.array([-18.0, 0.0])), 'leaves the stroke'),
    (PaddlePlan(np.array([0.0, 0.1]), np.array([0.09, 0.0905]), np.array([0.0, 0.0]),
                np.array([0.0, 0.0])), 'do not join'),
])
def test_check_plan_refuses_a_plan_that_breaks_a_limit(plan: PaddlePlan, words: str) -> None:
    with pytest.raises(SwingUpError, match=words):
        check_plan(PARAMS, plan)


def test_check_plan_refuses_a_speed_above_v_max() -> None:
    fast = dataclasses.replace(PARAMS, v_max=1.0)
    with pytest.raises(SwingUpError, match='exceeds v_max'):
        check_plan(fast, bang_bang(0.01, 0.17, 19.0))


def invalid_uses() -> Iterator[tuple[str, object]]:
    yield 'unknown strategy', lambda: SwingUpController(PARAMS, TARGET, 'bang')
    yield 'target amplitude', lambda: SwingUpController(PARAMS, math.radians(95.0))
    yield 'handover_z', lambda: SwingUpController(PARAMS, TARGET,
                                                  config=SwingUpConfig(handover_z=0.5))
    yield 'latency_s', lambda: SwingUpConfig(latency_s=-0.01)
    yield 'time_grid_s', lambda: SwingUpConfig(time_grid_s=0.5)
    yield 'solver', lambda: SwingUpConfig(solver='snopt')
    yield 'update\\(\\) before start', lambda: SwingUpController(PARAMS, TARGET).update(
        StateSample(0.0, 0.0, 0.0), 0.1)
    yield 'inside', lambda: SwingUpController(PARAMS, TARGET).start(0.0, 0.0)


@pytest.mark.parametrize(('words', 'use'), list(invalid_uses()))
def test_invalid_use_raises_an_explicit_error(words: str, use: object) -> None:
    with pytest.raises(SwingUpError, match=words):
        use()  # type: ignore[operator]


def test_start_twice_is_refused() -> None:
    controller = SwingUpController(PARAMS, TARGET)
    controller.start(0.0, 0.1)
    with pytest.raises(SwingUpError, match='twice'):
        controller.start(1.0, 0.1)
