"""Ball flight, impacts on the moving concave paddle, drops, and the per-step cost."""

from __future__ import annotations

import dataclasses
import importlib
import math
import time

from hypothesis import example, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
import pytest
from sbj_sim.ball import (
    BallConfig,
    BallConfigError,
    BallSimulationError,
    BallSimulator,
    BallState,
    DropEvent,
    DropReason,
    HermitePaddle,
    ImpactEvent,
    PaddlePose,
    Phase,
    impact_velocity,
    nominal_ball_state,
    paddle_pose,
    surface_contact,
)

DT = 1e-3
STATIC = PaddlePose(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _model():
    sbj_model = pytest.importorskip('sbj_model')
    load = getattr(sbj_model, 'load_params', None) \
        or importlib.import_module('sbj_model.params').load_params
    constants = getattr(sbj_model, 'juggling_constants', None) \
        or importlib.import_module('sbj_model.juggling').juggling_constants
    return load(), constants


def _run(sim: BallSimulator, paddle, duration: float, dt: float = DT) -> list:
    events = []
    t = sim.t
    for _ in range(round(duration / dt)):
        events += sim.step(t, t + dt, paddle)
        t += dt
    return events


def _impacts(events: list) -> list[ImpactEvent]:
    return [e for e in events if isinstance(e, ImpactEvent)]


def test_ballistic_flight_is_exact() -> None:
    cfg = BallConfig()
    start = BallState(0.0, 0.3, 2.0, -0.7, 3.1)
    sim = BallSimulator(cfg, start)
    far = PaddlePose(0.0, -50.0, 0.0, 0.0, 0.0, 0.0)
    assert _run(sim, (far, far), 0.8) == []
    end = sim.state
    t = end.t
    assert t == pytest.approx(0.8)
    assert_allclose([end.x, end.y, end.vx, end.vy],
                    [0.3 - 0.7 * t, 2.0 + 3.1 * t - 0.5 * cfg.g * t * t, -0.7, 3.1 - cfg.g * t],
                    rtol=0.0, atol=1e-12)
    assert sim.phase is Phase.FLIGHT


@pytest.mark.parametrize('e_z', [0.7, 0.3])
def test_static_flat_paddle_reverses_normal_velocity_times_e(e_z: float) -> None:
    cfg = BallConfig(kappa=0.0, e_z=e_z, radius=0.03)
    sim = BallSimulator(cfg, BallState(0.0, 0.05, 0.5, 0.2, 0.0))
    impacts = _impacts(_run(sim, lambda t: STATIC, 0.45))
    assert len(impacts) == 1
    hit = impacts[0]
    # Centre reaches y = radius: 0.5 - g t^2 / 2 = 0.03.
    t_hit = math.sqrt(2.0 * (0.5 - 0.03) / cfg.g)
    assert hit.t == pytest.approx(t_hit, abs=1e-9)
    assert hit.normal_velocity_before == pytest.approx(-cfg.g * t_hit, rel=1e-9)
    assert hit.normal_velocity_after == pytest.approx(-e_z * hit.normal_velocity_before,
                                                      rel=1e-12)
    assert_allclose(hit.velocity_after, (0.2, e_z * cfg.g * t_hit), rtol=1e-9)
    assert hit.x_paddle == pytest.approx(0.05 + 0.2 * t_hit, abs=1e-9)
    assert hit.phase is Phase.CONTACT


def _moving_paddle(t: float) -> PaddlePose:
    # Translating and rotating: centre velocity (0.3, 0.8) m/s, tilt rate 0.5 rad/s.
    return PaddlePose(0.02 + 0.3 * t, -0.1 + 0.8 * t, 0.3, 0.8, 0.15 + 0.5 * t, 0.5)


@pytest.mark.parametrize('mu', [0.0, 0.4])
def test_moving_rotating_paddle_obeys_newton_along_the_local_normal(mu: float) -> None:
    cfg = BallConfig(kappa=0.3, e_z=0.7, mu=mu)
    sim = BallSimulator(cfg, BallState(0.0, 0.12, 0.4, 0.5, -3.0))
    hit = _impacts(_run(sim, _moving_paddle, 0.3))[0]
    pose = _moving_paddle(hit.t)
    before = BallState(hit.t, *hit.position, *hit.velocity_before)
    contact = surface_contact(cfg, before, pose)
    assert abs(contact.gap) < 1e-8
    assert abs(contact.x_paddle) > 0.05  # off centre: the rotation term matters
    # Independent surface point velocity: centre velocity + omega x (Q - C).
    qx, qy = contact.point
    surface = (pose.vx - pose.theta_dot * (qy - pose.y), pose.vy + pose.theta_dot * (qx - pose.x))
    assert_allclose(contact.surface_velocity, surface, rtol=1e-12)
    nx, ny = contact.normal
    # The normal is the parabola's: tilted by atan(2 kappa x') against the paddle axis.
    assert math.atan2(-nx, ny) == pytest.approx(pose.theta + math.atan(2 * cfg.kappa
                                                                        * contact.x_paddle))

    def relative(v: tuple[float, float]) -> tuple[float, float]:
        rx, ry = v[0] - surface[0], v[1] - surface[1]
        return rx * nx + ry * ny, ry * nx - rx * ny

    vn0, vt0 = relative(hit.velocity_before)
    vn1, vt1 = relative(hit.velocity_after)
    assert vn0 < 0.0
    assert vn1 == pytest.approx(-cfg.e_z * vn0, rel=1e-12)
    assert hit.normal_velocity_before == pytest.approx(vn0, rel=1e-12)
    if mu == 0.0:
        assert vt1 == pytest.approx(vt0, rel=1e-12)
    else:
        slip = min(mu * (1.0 + cfg.e_z) * -vn0, abs(vt0))
        assert abs(vt1) == pytest.approx(abs(vt0) - slip, rel=1e-12)
    # Without the rotation term the answer would differ measurably.
    no_spin = dataclasses.replace(contact, surface_velocity=(pose.vx, pose.vy))
    assert abs(impact_velocity(hit.velocity_before, no_spin, cfg.e_z)[0]
               - impact_velocity(hit.velocity_before, contact, cfg.e_z)[0]) > 1e-3


@pytest.mark.parametrize('speed', [10.0, 50.0])
@pytest.mark.parametrize('paddle_speed', [0.0, 1.0])
def test_no_tunnelling_with_a_1ms_step(speed: float, paddle_speed: float) -> None:
    cfg = BallConfig(kappa=0.09, e_z=0.7)

    def paddle(t: float) -> PaddlePose:
        return PaddlePose(0.0, paddle_speed * t, 0.0, paddle_speed, 0.05, 0.0)

    sim = BallSimulator(cfg, BallState(0.0, 0.01, 0.2337, 0.0, -speed))
    events = _run(sim, paddle, 0.03)
    impacts = _impacts(events)
    assert len(impacts) == 1
    assert len(events) == 1
    # Afterwards the ball is above the paddle and separating.
    c = surface_contact(cfg, sim.state, paddle(sim.t))
    assert c.gap > 0.0 and c.gap_rate > 0.0
    # Approach: ball speed plus paddle speed, projected on the (tilted) local normal.
    approach = (speed + cfg.g * impacts[0].t + paddle_speed) * math.cos(0.05)
    assert impacts[0].normal_velocity_before == pytest.approx(-approach, rel=1e-3)


@pytest.mark.parametrize('e_z', [0.7, 1e-3, 0.0])
def test_no_double_collision_after_an_impact(e_z: float) -> None:
    # The paddle strikes upward and pulls away at 2 g: after the impact the ball separates,
    # for e_z -> 0 only by a fraction of a micrometre per step at first. A penetration check
    # that leaves the ball on or inside the surface would collide again.
    cfg = BallConfig(kappa=0.09, e_z=e_z)

    def paddle(t: float) -> PaddlePose:
        return PaddlePose(0.0, 1.2 * t - 9.8 * t * t, 0.0, 1.2 - 19.6 * t, 0.0, 0.0)

    sim = BallSimulator(cfg, BallState(0.0, 0.01, 0.0312, 0.0, -0.5))
    events = _run(sim, paddle, 0.2)
    assert len(events) == 1
    hit = events[0]
    assert isinstance(hit, ImpactEvent)
    assert hit.normal_velocity_after == pytest.approx(-e_z * hit.normal_velocity_before,
                                                      abs=1e-12)
    assert sim.phase is Phase.FLIGHT


def test_resting_contact_is_reported_as_a_drop() -> None:
    # A nearly plastic ball on a paddle decelerating at only g/2 bounces ever lower and
    # faster (a Zeno sequence) and comes to rest on it: not juggling, outside the model.
    cfg = BallConfig(kappa=0.09, e_z=0.05)

    def paddle(t: float) -> PaddlePose:
        return PaddlePose(0.0, 0.8 * t - 2.45 * t * t, 0.0, 0.8 - 4.9 * t, 0.0, 0.0)

    sim = BallSimulator(cfg, BallState(0.0, 0.0, 0.0305, 0.0, 0.0))
    events = _run(sim, paddle, 0.4)
    assert isinstance(events[-1], DropEvent)
    assert events[-1].reason is DropReason.RESTING
    assert abs(events[-1].x_paddle) < 1e-9
    impacts = _impacts(events)
    assert len(impacts) > cfg.max_unseparated_impacts
    assert all(e.normal_velocity_before < 0.0 for e in impacts)


def test_grazing_pass_between_samples_is_found() -> None:
    # The paddle falls away at 3 g under a slowly sinking ball: the gap dips 0.1 um below zero
    # for 0.2 ms between two gap samples (0.25 ms apart) that are both positive; only the
    # sign change of the gap rate reveals the contact.
    cfg = BallConfig(kappa=0.0, radius=0.03)
    t_min, depth = 0.625e-3, 1e-7
    v = -2.0 * cfg.g * t_min  # relative acceleration 2 g
    d0 = -depth + v * v / (4.0 * cfg.g)

    def paddle(t: float) -> PaddlePose:
        return PaddlePose(0.0, -1.5 * cfg.g * t * t, 0.0, -3.0 * cfg.g * t, 0.0, 0.0)

    for k in range(5):  # the samples of the first step are all outside
        t = k * 0.25e-3
        gap = d0 + v * t + cfg.g * t * t
        assert gap > 0.0
    sim = BallSimulator(cfg, BallState(0.0, 0.0, 0.03 + d0, 0.0, v))
    impacts = _impacts(_run(sim, paddle, 0.003))
    assert len(impacts) == 1
    assert impacts[0].t == pytest.approx(t_min - math.sqrt(depth / cfg.g), abs=1e-9)


@pytest.mark.parametrize('x_start', [0.16, 0.3])
def test_ball_landing_beyond_the_rim_drops(x_start: float) -> None:
    cfg = BallConfig(kappa=0.09, paddle_radius=0.15)
    sim = BallSimulator(cfg, BallState(0.0, x_start, 0.4, 0.0, 0.0))
    events = _run(sim, lambda t: STATIC, 1.0)
    assert len(events) == 1
    drop = events[0]
    assert isinstance(drop, DropEvent)
    assert drop.reason is DropReason.OUTSIDE_RIM
    assert drop.x_paddle == pytest.approx(x_start, abs=1e-9)
    assert drop.y_paddle <= cfg.kappa * x_start ** 2 + cfg.radius + 1e-4
    assert drop.t < 0.4
    assert sim.phase is Phase.DROPPED
    assert _run(sim, lambda t: STATIC, 0.1) == []


@settings(max_examples=25, deadline=None)
@example(amp=0.046875, freq=16.0, tilt=0.28125, wobble=0.25, x0=0.078125, vx=0.5, vy=0.0,
         kappa=0.0, e_z=0.5)  # the rim swept 5.9 cm into a ball beside it (a 16 Hz wobble)
@given(amp=st.floats(0.0, 0.05), freq=st.floats(1.0, 20.0), tilt=st.floats(-0.3, 0.3),
       wobble=st.floats(0.0, 0.3), x0=st.floats(-0.12, 0.12), vx=st.floats(-1.0, 1.0),
       vy=st.floats(-12.0, 0.0), kappa=st.floats(0.0, 0.4), e_z=st.floats(0.3, 0.9))
def test_ball_never_ends_a_step_inside_a_moving_paddle(amp, freq, tilt, wobble, x0, vx, vy,
                                                       kappa, e_z) -> None:
    w = 2.0 * math.pi * freq
    # The far-field test skips the root search on the strength of max_relative_accel, so the
    # bound given must hold for the motion drawn (up to 800 m/s^2 here, forty times the robot's
    # paddle): the ball's g, the centre's two sines, the wobble's tangential and centripetal
    # terms at the rim, with a margin.
    rim = BallConfig().paddle_radius
    bound = (9.81 + amp * w**2 * (1.0 + 1.3**2)
             + rim * (wobble * (0.7 * w) ** 2 + (0.7 * w * wobble) ** 2))
    cfg = BallConfig(kappa=kappa, e_z=e_z, max_relative_accel=max(200.0, 1.5 * bound))

    def paddle(t: float) -> PaddlePose:
        return PaddlePose(amp * math.sin(w * t), amp * math.sin(1.3 * w * t),
                          amp * w * math.cos(w * t), 1.3 * amp * w * math.cos(1.3 * w * t),
                          tilt + wobble * math.sin(0.7 * w * t),
                          0.7 * w * wobble * math.cos(0.7 * w * t))

    sim = BallSimulator(cfg, BallState(0.0, x0, 0.25, vx, vy))
    t = 0.0
    over_the_paddle = False
    for _ in range(600):
        events = sim.step(t, t + DT, paddle)
        t += DT
        for event in events:
            if isinstance(event, ImpactEvent):
                assert event.normal_velocity_before < 0.0
                assert event.normal_velocity_after == pytest.approx(
                    -e_z * event.normal_velocity_before, rel=1e-9, abs=1e-12)
        if sim.phase is Phase.DROPPED:
            break
        c = surface_contact(cfg, sim.state, paddle(t))
        inside = abs(c.x_paddle) <= cfg.paddle_radius
        # Through the surface, never. A ball that was beside the paddle at the last step and
        # is now under its surface came in sideways: the rim swept into it (the paddle is a
        # surface without a rim wall, and such a sweep needs a paddle motion far beyond the
        # robot's; the explicit example above is one).
        if inside and over_the_paddle:
            assert c.gap > -10 * cfg.penetration_tol
        over_the_paddle = inside and c.gap > -10 * cfg.penetration_tol


def test_ball_below_the_floor_drops() -> None:
    cfg = BallConfig(floor_y=-1.0)
    far = PaddlePose(5.0, 2.0, 0.0, 0.0, 0.0, 0.0)
    sim = BallSimulator(cfg, BallState(0.0, 0.0, 0.0, 0.0, 0.0))
    events = _run(sim, (far, far), 1.0)
    assert [type(e) for e in events] == [DropEvent]
    assert events[0].reason is DropReason.FLOOR
    assert events[0].t == pytest.approx(math.sqrt(2.0 / cfg.g), abs=1e-12)
    assert events[0].position[1] == pytest.approx(-1.0)


def test_hermite_interpolation_matches_the_callable() -> None:
    cfg = BallConfig(kappa=0.09)

    def strike(t: float) -> PaddlePose:  # cubic in time: reproduced exactly by Hermite
        return PaddlePose(0.1 * t, 0.8 * t - 2.45 * t * t + 3.0 * t ** 3, 0.1,
                          0.8 - 4.9 * t + 9.0 * t * t, 0.1 + 0.2 * t * t, 0.4 * t)

    times = []
    for use_tuple in (False, True):
        sim = BallSimulator(cfg, BallState(-0.02, 0.02, 0.3, 0.05, -4.0))
        t, events = sim.t, []
        while t < 0.1:
            paddle = (strike(t), strike(t + DT)) if use_tuple else strike
            events += sim.step(t, t + DT, paddle)
            t += DT
        times.append(_impacts(events)[0].t)
    assert times[1] == pytest.approx(times[0], abs=1e-9)
    h = HermitePaddle(0.0, strike(0.0), 0.01, strike(0.01))
    assert h(0.004).y == pytest.approx(strike(0.004).y, abs=1e-15)
    assert h(0.004).theta_dot == pytest.approx(strike(0.004).theta_dot, abs=1e-13)


def test_paddle_pose_velocity_is_the_derivative_of_the_pose() -> None:
    params, _ = _model()
    phi, phi_dot, z, z_dot, h = 0.3, -0.7, 0.08, 1.1, 1e-6

    def at(s: float) -> PaddlePose:
        return paddle_pose(params, phi + phi_dot * s, phi_dot, z + z_dot * s, z_dot)

    p = at(0.0)
    assert_allclose([p.vx, p.vy, p.theta_dot],
                    [(at(h).x - at(-h).x) / (2 * h), (at(h).y - at(-h).y) / (2 * h),
                     params.c * phi_dot], rtol=1e-7)
    centre_x = params.l1 * math.sin(phi) - (params.z0 + z) * math.sin(params.c * phi)
    assert p.x == pytest.approx(centre_x)


def test_nominal_ball_state_meets_the_first_nominal_impact() -> None:
    params, juggling_constants = _model()
    amplitude = math.radians(20.0)
    jc = juggling_constants(params, amplitude)
    point = nominal_ball_state(params, amplitude, jc.flight_time, 0.0, radius=0.0, side=-1)
    assert_allclose((point.vx, point.vy), jc.ball_velocity_pivot_frame, rtol=1e-9)
    assert point.x == pytest.approx(-0.5 * jc.delta_x)
    state = nominal_ball_state(params, amplitude, jc.flight_time, 0.3, side=1)
    cfg = BallConfig.from_params(params)

    def strike(t: float) -> PaddlePose:
        return paddle_pose(params, amplitude, 0.0, params.z_p_impact
                           + jc.paddle_velocity_at_impact * t - 0.25 * params.g * t * t,
                           jc.paddle_velocity_at_impact - 0.5 * params.g * t)

    sim = BallSimulator(cfg, state)
    hit = _impacts(_run(sim, strike, 0.35))[0]
    assert hit.t == pytest.approx(0.0, abs=1e-9)
    assert hit.x_paddle == pytest.approx(0.0, abs=1e-9)
    # The paddle pushes the ball back along the normal it came in on (tilt error aside).
    assert math.hypot(*hit.velocity_after) == pytest.approx(jc.impact_speed, rel=0.01)


def test_far_step_costs_microseconds() -> None:
    sim = BallSimulator(BallConfig(), BallState(0.0, 0.0, 50.0, 0.1, 0.0))
    pose = PaddlePose(0.2, -0.6, 0.0, 0.0, 0.1, 0.0)
    n = 3000
    start = time.perf_counter()
    t = 0.0
    for _ in range(n):
        sim.step(t, t + DT, (pose, pose))
        t += DT
    per_step = (time.perf_counter() - start) / n
    assert per_step < 50e-6, f'{per_step * 1e6:.1f} us per far step'


def test_configuration_and_driving_errors_are_clear() -> None:
    with pytest.raises(BallConfigError, match='radius'):
        BallConfig(radius=-0.01)
    with pytest.raises(BallConfigError, match='valid ball config names'):
        BallConfig.from_params(BallConfig(), bogus=1.0)
    sim = BallSimulator(BallConfig(), BallState(0.0, 0.0, 1.0, 0.0, 0.0))
    with pytest.raises(BallSimulationError, match='contiguous'):
        sim.step(0.5, 0.6, (STATIC, STATIC))
    with pytest.raises(BallSimulationError, match='t1 > t0'):
        sim.step(0.0, 0.0, (STATIC, STATIC))
    inside = BallSimulator(BallConfig(), BallState(0.0, 0.0, 0.01, 0.0, 0.0))
    with pytest.raises(BallSimulationError, match='inside the paddle'):
        inside.step(0.0, DT, (STATIC, STATIC))
