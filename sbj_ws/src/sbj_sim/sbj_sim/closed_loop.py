"""The offline closed loop: the plant with the same controller components as the ROS graph.

The deviation at each nominal impact (sbj_planner.deviation), the table selection
(sbj_planner.tables), the trajectory composition and timing (sbj_planner.cycle) and the
start-up alignment (sbj_planner.alignment) are the objects the deviation node, the table server
and the commander wrap; here they run in one process against sbj_sim.plant, faster than real
time. The controller sees what the ROS graph sees: encoder samples decimated to the publish
rate, and its new trajectory takes effect `latency_s` after the nominal impact.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
import math
import time
from typing import Any

import numpy as np
from sbj_model import ModelParams, juggling_constants, striking_acceleration
from sbj_model.trajectory import PaddleTrajectory
from sbj_planner.alignment import PeakDetector, plan_approach
from sbj_planner.cycle import (
    INTERVAL_23,
    JugglingCycle,
    PaddlePlan,
    ScheduledImpact,
)
from sbj_planner.cycle import transition_plan as entry_plan
from sbj_planner.deviation import Deviation, Pending, SampleWindow, StateSample
from sbj_planner.ladder import AmplitudeLadder
from sbj_planner.swing_up import Handover, SwingUpController
from sbj_planner.table_store import AmplitudeTable, TableEntry

from sbj_sim.ball import DropEvent, ImpactEvent
from sbj_sim.plant import Plant, PlantConfig, SensorConfig

#: nearest: the paper's (29); interpolated: bilinear in the table; online: (27) solved from the
#: measured deviation within the strike window (sbj_planner.online), the table's interpolated
#: entry where the solve misses its deadline.
FEEDBACK_MODES = ('nearest', 'interpolated', 'online')

#: A push acts this long before the nominal impact whose deviation it is meant to cause [s]:
#: then the velocity estimate at the impact no longer spans the jump of the state.
PUSH_LEAD_S = 0.1


@dataclasses.dataclass(frozen=True)
class Push:
    """A push, given by the deviation it makes at the first nominal impact after t.

    delta_phi [rad] and delta_phi_dot [rad/s] are mirrored like every deviation. The paper's
    V.C reports the deviation a push caused, (3.9 deg, -53.5 deg/s), not the push; so the
    push is given by its effect. It acts PUSH_LEAD_S before that impact as the state change
    that the linearised free swing carries into that deviation (push_for_deviation).
    """

    t: float
    delta_phi: float
    delta_phi_dot: float


def push_for_deviation(period: float, lead_s: float, delta_phi: float,
                       delta_phi_dot: float) -> tuple[float, float]:
    """Return the state change lead_s before a peak that becomes (delta_phi, delta_phi_dot).

    Uses the linearised free swing of the given period: a deviation evolves by the rotation
    [[cos wh, sin wh / w], [-w sin wh, cos wh]] over h = lead_s.
    """
    w = 2.0 * math.pi / period
    c, s = math.cos(w * lead_s), math.sin(w * lead_s)
    # The inverse of the rotation: run it backwards.
    return (c * delta_phi - s / w * delta_phi_dot, w * s * delta_phi + c * delta_phi_dot)


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """One closed-loop run.

    Attributes:
        amplitude_deg: the juggling amplitude at start [deg].
        duration_s: simulated time after the first nominal impact [s].
        feedback: 'nearest' (the paper's (29)) or 'interpolated' (bilinear).
        ball: juggle a ball.
        latency_s: from a nominal impact to its new trajectory taking effect [s].
        publish_rate_hz: the rate at which the controller sees samples [Hz].
        encoder_noise_deg: pendulum encoder noise, 1 sigma [deg].
        seed: noise seed.
        pushes: pushes of the pendulum; times from the first nominal impact.
        amplitude_steps: (time [s] from the first nominal impact, target amplitude [deg])
            changes, as `ros2 param set` would make them.
        step_interval: impacts between amplitude steps.
        start_amplitude_deg: pendulum amplitude at t = 0 (released at rest); default the
            juggling amplitude.
        ball_from_impact: the nominal impact the ball is dropped in for (the first ones
            after the start-up approach settle the swing).
        swing_up_from_deg: start near rest at this amplitude and swing up to the juggling
            amplitude with the paddle alone (sbj_planner.swing_up, parametric pumping), then
            hand over to juggling without stopping; summary['swing_up_time_s'].
        swing_up_timeout_s: give up the swing-up after this long [s].
        bias_gain: integral action on the deviation (beyond the paper; 0 is the paper's
            feedback), see JugglingCycle.request_for.

    """

    amplitude_deg: float = 20.0
    duration_s: float = 60.0
    feedback: str = 'nearest'
    ball: bool = True
    latency_s: float = 0.008
    publish_rate_hz: float = 200.0
    encoder_noise_deg: float = 0.0
    seed: int = 0
    pushes: tuple[Push, ...] = ()
    amplitude_steps: tuple[tuple[float, float], ...] = ()
    step_interval: int = 10
    start_amplitude_deg: float | None = None
    bias_gain: float = 0.0
    ball_from_impact: int = 4
    swing_up_from_deg: float | None = None
    swing_up_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if self.feedback not in FEEDBACK_MODES:
            raise ValueError(f'feedback must be one of {", ".join(FEEDBACK_MODES)}, got '
                             f'{self.feedback!r}')
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ValueError(f'duration_s must be positive, got {self.duration_s}')
        if not 0.0 <= self.latency_s < 0.045:
            raise ValueError(f'latency_s must lie in [0, 0.045) s (the transition starts tau = '
                             f'0.05 s after the impact), got {self.latency_s}')


@dataclasses.dataclass(frozen=True)
class ImpactRecord:
    """What happened at one nominal impact (SI units; the report's per-impact record)."""

    index: int
    time: float
    side: int
    amplitude: float
    target_amplitude: float
    delta_phi: float
    delta_phi_dot: float
    table_indices: tuple[int, int]
    relaxed: bool
    clamped: bool
    ball_impact_time: float | None
    ball_impact_x: float | None
    ball_dropped: bool

    def as_dict(self) -> dict[str, Any]:
        """Return the record as plain JSON-ready values."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class LoopResult:
    """The per-impact records and the summary of one run."""

    records: tuple[ImpactRecord, ...]
    summary: dict[str, Any]
    t: np.ndarray
    states: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        """Return the report: {'summary': ..., 'impacts': [...]}."""
        return {'summary': self.summary, 'impacts': [r.as_dict() for r in self.records]}


def recovery_half_swings(records: Sequence[ImpactRecord], push_time: float) -> int | None:
    """Return the half-swings after a push until the deviation is back inside (23) for good."""
    after = [r for r in records if r.time > push_time]
    if not after:
        return None
    inside = [abs(r.delta_phi) <= INTERVAL_23[0] and abs(r.delta_phi_dot) <= INTERVAL_23[1]
              for r in after]
    if not inside[-1]:
        return None
    last_outside = max((i for i, ok in enumerate(inside) if not ok), default=-1)
    return last_outside + 1


class TableSet:
    """The controller's tables by amplitude, as the table server holds them."""

    def __init__(self, tables: dict[float, AmplitudeTable]) -> None:
        if not tables:
            raise ValueError('the closed loop needs at least one table')
        self.ladder = AmplitudeLadder(tuple(sorted(tables)))
        self._tables = [tables[a] for a in self.ladder.amplitudes]

    def table(self, amplitude: float) -> AmplitudeTable:
        """Return the table of an amplitude the ladder covers."""
        index = self.ladder.index(amplitude)
        if index is None:
            raise ValueError(self.ladder.why_not(amplitude))
        return self._tables[index]

    def nominal(self, amplitude: float) -> TableEntry:
        """Return the nominal transition of an amplitude."""
        return self.table(amplitude).nominal()


def run(planning: ModelParams, plant_params: ModelParams, tables: TableSet,
        config: LoopConfig, *, progress: Callable[[float], None] | None = None) -> LoopResult:
    """Run one closed loop and return its records and summary."""
    started = time.perf_counter()
    amplitude = math.radians(config.amplitude_deg)
    cycle = JugglingCycle(params=planning, ladder=tables.ladder,
                          constants_of=lambda a: juggling_constants(planning, a),
                          nominal_of=tables.nominal, target_amplitude=amplitude,
                          step_interval=config.step_interval, bias_gain=config.bias_gain)
    if config.swing_up_from_deg is not None:
        start_amp = math.radians(config.swing_up_from_deg)
    else:
        start_amp = math.radians(config.start_amplitude_deg if config.start_amplitude_deg
                                 is not None else config.amplitude_deg)
    plant_config = PlantConfig(
        seed=config.seed,
        sensors=SensorConfig(rate_hz=1000.0, angle_noise_deg=config.encoder_noise_deg))
    z_hold = juggling_constants(planning, amplitude).state_after_left_strike[2]
    plant = Plant(plant_params, plant_config, initial_state=[start_amp, 0.0, z_hold, 0.0])
    decimation = max(1, round(plant_config.physics_rate_hz / config.publish_rate_hz))
    window = SampleWindow(keep_s=2.0)
    peaks = PeakDetector(min_amplitude=math.radians(5.0))
    u_strike = striking_acceleration(planning)
    interpolate = config.feedback in ('interpolated', 'online')
    online = None
    if config.feedback == 'online':
        from sbj_planner.online import OnlinePlanner, OnlineSource

        planner = OnlinePlanner(planning, tables.ladder.amplitudes)
        planner.prewarm()
        online = OnlineSource(planner)
    sample_count = 0
    times: list[np.ndarray] = []
    states: list[np.ndarray] = []
    ball_events: list[ImpactEvent | DropEvent] = []
    steps = sorted(config.amplitude_steps)

    def feed(block: Any) -> None:
        nonlocal sample_count
        m = block.measurements
        for i in range(len(m)):
            if sample_count % decimation == 0:
                window.add(StateSample(float(m.t[i]), float(m.phi[i]), float(m.phi_dot[i])))
            sample_count += 1
        times.append(block.t)
        states.append(block.states)
        ball_events.extend(block.ball_events)

    def command(plan: PaddlePlan) -> None:
        plant.command(PaddleTrajectory(plan.start, plan.t - plan.start, plan.z, plan.z_dot))

    first: ScheduledImpact | None = None
    swing_up_time: float | None = None
    if config.swing_up_from_deg is not None:
        handover = _swing_up(plant, planning, amplitude, config, feed, command, decimation)
        swing_up_time = handover.peak.t
        approach = plan_approach(planning, amplitude, handover.peak, handover.peak_state)
        first = cycle.first_impact(approach.first_impact.time, approach.first_impact.side)
        command(approach.paddle_plan(planning, plant.t + plant.dt))
    else:
        # Until the approach, the paddle is told to hold still (never uncommanded).
        command(PaddlePlan(np.array([0.0, 10.0]), np.full(2, z_hold), np.zeros(2), np.zeros(2)))
    # Alignment: wait for a peak, then the approach to the first strike a period later.
    while first is None:
        if plant.t > 10.0:
            raise RuntimeError('no pendulum peak in the first 10 s; is it swinging?')
        block = plant.advance(plant.t + 0.01)
        feed(block)
        m = block.measurements
        for i in range(0, len(m), decimation):
            peak = peaks.add(StateSample(float(m.t[i]), float(m.phi[i]), float(m.phi_dot[i])))
            if peak is None:
                continue
            approach = plan_approach(planning, cycle.active_amplitude, peak,
                                     np.array([peak.phi, 0.0, float(m.z_p[i]), 0.0]))
            first = cycle.first_impact(approach.first_impact.time, approach.first_impact.side)
            command(approach.paddle_plan(planning, plant.t + plant.dt))
            break
    t_end = first.time + config.duration_s
    pending_pushes = sorted(config.pushes, key=lambda p: p.t)
    push_times: list[float] = []
    records: list[ImpactRecord] = []
    impact = first
    while impact.time <= t_end:
        if config.ball and impact.index == config.ball_from_impact:
            # As a hand drops it in: the ball enters 0.1 s into its nominal flight from the
            # previous impact, clear of the paddle, once the swing has settled.
            flight = juggling_constants(planning, impact.amplitude).flight_time
            feed(plant.advance(max(plant.t, impact.time - flight + 0.1)))
            plant.launch_ball(impact.time, impact.side, impact.amplitude)
        if pending_pushes and impact.time - PUSH_LEAD_S >= first.time + pending_pushes[0].t \
                and impact.time - PUSH_LEAD_S >= plant.t:
            push = pending_pushes.pop(0)
            period = juggling_constants(planning, impact.amplitude).period
            dphi, dphid = push_for_deviation(period, PUSH_LEAD_S, push.delta_phi,
                                             push.delta_phi_dot)
            # The deviation is mirrored: on the RIGHT side the state moves the other way.
            plant.push(impact.side * dphi, impact.side * dphid, at=impact.time - PUSH_LEAD_S)
            push_times.append(impact.time - PUSH_LEAD_S)
        while steps and first.time + steps[0][0] <= impact.time:
            reason = cycle.set_target(math.radians(steps.pop(0)[1]))
            if reason is not None:
                raise ValueError(reason)
        feed(plant.advance(impact.time + config.latency_s))
        result = window.deviation(impact.time, impact.side, impact.amplitude,
                                  max_gap_s=3.0 / config.publish_rate_hz)
        if isinstance(result, Pending):
            raise RuntimeError(f'impact {impact.index}: no deviation ({result.value})')
        request = cycle.request_for(impact, result)
        entry = tables.table(request.amplitude).select(request.delta_phi, request.delta_phi_dot,
                                                       request.side, interpolate=interpolate)
        if online is not None:
            entry = online.select(request, entry) or entry
        plan = cycle.plan(request, entry_plan(entry, cycle.transition_start(impact), u_strike))
        command(plan.paddle)
        records.append(_record(impact, result, cycle, entry))
        impact = plan.next_impact
        if progress is not None:
            progress((impact.time - first.time) / config.duration_s)
    feed(plant.advance(impact.time))
    result = _finish(records, ball_events, plant, config, cycle, first,
                     time.perf_counter() - started, np.concatenate(times),
                     np.concatenate(states), push_times)
    result.summary['swing_up_time_s'] = swing_up_time
    if online is not None:
        timing = online.planner.summary()
        result.summary['online'] = {'answers': online.answers, 'fallbacks': online.fallbacks,
                                    'timing': dataclasses.asdict(timing)}
    return result


def _swing_up(plant: Plant, planning: ModelParams, amplitude: float, config: LoopConfig,
              feed: Callable[[Any], None], command: Callable[[PaddlePlan], None],
              decimation: int) -> Handover:
    """Pump the swing with the paddle from near rest to the amplitude; return the hand-over.

    The controller gets the measured samples at the publish rate and its plans take effect
    as commanded; the plant advances one publish period at a time, shorter than the
    controller's planning latency, so every plan is commanded before it starts.
    """
    controller = SwingUpController(planning, amplitude, 'pumping')
    command(controller.start(plant.t, controller.z_hold))
    period = decimation * plant.dt
    while not controller.done:
        if plant.t > config.swing_up_timeout_s:
            raise RuntimeError(f'the swing-up from {config.swing_up_from_deg:g} deg did not '
                               f'reach {math.degrees(amplitude):g} deg in '
                               f'{config.swing_up_timeout_s:g} s ({controller.status.value})')
        block = plant.advance(plant.t + period)
        feed(block)
        m = block.measurements
        for i in range(0, len(m), decimation):
            plan = controller.update(StateSample(float(m.t[i]), float(m.phi[i]),
                                                 float(m.phi_dot[i])), float(m.z_p[i]))
            if plan is not None:
                command(plan)
    handover = controller.handover
    if handover is None:
        raise RuntimeError('the swing-up ended without a hand-over')
    return handover


def _record(impact: ScheduledImpact, deviation: Deviation, cycle: JugglingCycle,
            entry: TableEntry) -> ImpactRecord:
    return ImpactRecord(
        index=impact.index, time=impact.time, side=impact.side, amplitude=impact.amplitude,
        target_amplitude=cycle.target_amplitude, delta_phi=deviation.delta_phi,
        delta_phi_dot=deviation.delta_phi_dot, table_indices=entry.indices,
        relaxed=entry.relaxed, clamped=entry.clamped, ball_impact_time=None,
        ball_impact_x=None, ball_dropped=False)


def _finish(records: list[ImpactRecord], events: list[ImpactEvent | DropEvent], plant: Plant,
            config: LoopConfig, cycle: JugglingCycle, first: ScheduledImpact, wall_s: float,
            t: np.ndarray, states: np.ndarray, push_times: list[float]) -> LoopResult:
    impacts = [e for e in events if isinstance(e, ImpactEvent)]
    drops = [e for e in events if isinstance(e, DropEvent)]
    drop_time = drops[0].t if drops else math.inf
    matched = []
    for r in records:
        near = [e for e in impacts if abs(e.t - r.time) < 0.1]
        hit = min(near, key=lambda e: abs(e.t - r.time)) if near else None
        matched.append(dataclasses.replace(
            r, ball_impact_time=None if hit is None else hit.t,
            ball_impact_x=None if hit is None else hit.x_paddle,
            ball_dropped=config.ball and r.time >= drop_time))
    dphi = np.degrees([r.delta_phi for r in matched])
    dphid = np.degrees([r.delta_phi_dot for r in matched])
    summary_plant = plant.summary()
    simulated = float(t[-1] - t[0]) if t.size else 0.0
    summary: dict[str, Any] = {
        'impacts': len(matched),
        'delta_phi_mean_deg': float(np.mean(dphi)) if dphi.size else math.nan,
        'delta_phi_std_deg': float(np.std(dphi)) if dphi.size else math.nan,
        'delta_phi_dot_mean_deg_s': float(np.mean(dphid)) if dphid.size else math.nan,
        'delta_phi_dot_std_deg_s': float(np.std(dphid)) if dphid.size else math.nan,
        'drops': len(drops) if config.ball else None,
        'drop_time': drops[0].t if drops else None,
        'ball_impacts': len(impacts) if config.ball else None,
        'relaxed_entries_used': sum(r.relaxed for r in matched),
        'clamped_selections': sum(r.clamped for r in matched),
        'paddle_clamps': summary_plant.clamps,
        'first_impact_time': first.time,
        'final_amplitude_deg': math.degrees(cycle.active_amplitude),
        'simulated_s': simulated,
        'wall_s': wall_s,
        'real_time_factor': simulated / wall_s if wall_s > 0 else math.inf,
        'feedback': config.feedback,
        'push_times': push_times,
        'recovery_half_swings': [recovery_half_swings(matched, t_push)
                                 for t_push in push_times],
    }
    return LoopResult(tuple(matched), summary, t, states)
