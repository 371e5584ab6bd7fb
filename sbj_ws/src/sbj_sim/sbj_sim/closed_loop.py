"""The offline closed loop: the graph's controller, in one process, against the simulated plant.

The same objects the nodes wrap, driven in simulated time: the deviation node's
DeviationTracker, the commander's JugglingSupervisor (sbj_planner.supervisor: modes,
swing-up, approach, requests, every fallback rule), the simulator's BallDropIn, and a table
source that answers like the table server after a latency drawn from a LatencyModel (and can
be late or lose answers). The controller sees what the graph sees: the newest encoder sample
of each publish period, a deviation once a sample after the impact is there, the table's
answer `latency` after the impact, and a deadline tick every publish period.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
import heapq
import math
import time
from typing import Any

import numpy as np
from sbj_model import ModelParams, juggling_constants, params_hash
from sbj_model.trajectory import PaddleTrajectory
from sbj_planner.cycle import INTERVAL_23, PaddlePlan, ScheduledImpact
from sbj_planner.deviation import (
    DeviationTracker,
    Measured,
    ScheduledDeviation,
    StateSample,
)
from sbj_planner.errors import PlannerError, SelectionError
from sbj_planner.feedback import FEEDBACK_NAMES, Feedback
from sbj_planner.online import DEFAULT_BUDGET_S
from sbj_planner.supervisor import (
    Action,
    AskTable,
    CommandPaddle,
    Event,
    EventKind,
    JugglingSupervisor,
    Mode,
    Planned,
    PublishImpact,
    Source,
    SupervisorConfig,
)
from sbj_planner.table_store import TableEntry, TableSet

from sbj_sim.ball import DropEvent, ImpactEvent, Phase
from sbj_sim.drop_in import BallDropIn
from sbj_sim.latency import LatencyModel
from sbj_sim.plant import Plant, PlantConfig, SampleBlock, SensorConfig

__all__ = ['FEEDBACK_MODES', 'ImpactRecord', 'LoopConfig', 'LoopError', 'LoopResult',
           'OfflineLoop', 'Push', 'TableSet', 'push_for_deviation', 'recovery_half_swings',
           'run']

#: The feedback modes a loop takes (sbj_planner.feedback).
FEEDBACK_MODES = FEEDBACK_NAMES

#: A push acts this long before the nominal impact whose deviation it is meant to cause [s]:
#: then the velocity estimate at the impact no longer spans the jump of the state.
PUSH_LEAD_S = 0.1
#: Without a swing-up the first peak must come within this long [s].
ALIGN_TIMEOUT_S = 10.0


class LoopError(PlannerError):
    """The offline loop could not do what its configuration asks (the message says why)."""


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
        feedback: 'nearest' (the paper's (29)), 'interpolated' (bilinear) or 'online'.
        ball: juggle a ball.
        latency: from a nominal impact to the table's answer (sbj_sim.latency); None: fixed
            latency_s.
        latency_s: the fixed latency when `latency` is None [s].
        publish_rate_hz: the rate at which the controller sees samples [Hz].
        encoder_noise_deg: pendulum encoder noise, 1 sigma [deg].
        seed: noise seed (the latency draws use it too).
        pushes: pushes of the pendulum; times from the first nominal impact.
        amplitude_steps: (time [s] from the first nominal impact, target amplitude [deg])
            changes, as `ros2 param set` would make them.
        step_interval: impacts between amplitude steps.
        start_amplitude_deg: pendulum amplitude at t = 0 (released at rest); default the
            juggling amplitude.
        ball_from_impact: the nominal impact the ball is dropped in for (the first ones
            after the start-up approach settle the swing), as sim_node's parameter.
        swing_up_from_deg: start near rest at this amplitude; the supervisor swings up with
            the paddle alone (below swing_up_below_deg), then juggles; summary
            ['swing_up_time_s'].
        swing_up_timeout_s: give up when not juggling after this long [s].
        bias_gain: integral action on the deviation (beyond the paper; 0 is the paper's
            feedback), see JugglingCycle.request_for.
        answer_margin_s, deviation_wait_s, swing_up_below_deg, online_budget_s: as the
            commander's parameters of the same names.
        charge_compute_time: let the controller's own computing (the approach, an online
            solve) take simulated time, as it takes real time in the graph. Off by default, so
            that a run depends on its seed alone; the online planner withholds an answer over
            its budget either way.

    """

    amplitude_deg: float = 20.0
    duration_s: float = 60.0
    feedback: str = 'nearest'
    ball: bool = True
    latency: LatencyModel | None = None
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
    answer_margin_s: float = 0.015
    deviation_wait_s: float = 0.03
    swing_up_below_deg: float = 18.0
    online_budget_s: float = DEFAULT_BUDGET_S
    charge_compute_time: bool = False

    def __post_init__(self) -> None:
        Feedback.parse(self.feedback)
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ValueError(f'duration_s must be positive, got {self.duration_s}')
        if not 0.0 <= self.latency_s < 0.045:
            raise ValueError(f'latency_s must lie in [0, 0.045) s (the transition starts tau = '
                             f'0.05 s after the impact), got {self.latency_s}')

    @property
    def latency_model(self) -> LatencyModel:
        """Return the latency model of the table's answers."""
        return self.latency if self.latency is not None else LatencyModel.fixed(self.latency_s)

    def supervisor_config(self) -> SupervisorConfig:
        """Return the supervisor's settings, as the commander derives them from parameters."""
        return SupervisorConfig(
            feedback=Feedback.parse(self.feedback), answer_margin_s=self.answer_margin_s,
            deviation_wait_s=self.deviation_wait_s,
            swing_up_below=math.radians(self.swing_up_below_deg),
            step_interval=self.step_interval, bias_gain=self.bias_gain)


@dataclasses.dataclass(frozen=True)
class ImpactRecord:
    """What happened at one nominal impact (SI units; the report's per-impact record).

    delta_phi and delta_phi_dot are NaN where no deviation was measured; source is where the
    transition came from (online, table, nominal) and fallback_reason why, if it fell back.
    """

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
    source: str = 'table'
    fallback_reason: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """Return the record as plain JSON-ready values."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class LoopResult:
    """The per-impact records, the supervisor's events and the summary of one run."""

    records: tuple[ImpactRecord, ...]
    summary: dict[str, Any]
    t: np.ndarray
    states: np.ndarray
    events: tuple[Event, ...] = ()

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


@dataclasses.dataclass(order=True)
class _Answer:
    due: float
    token: int
    entry: TableEntry | None = dataclasses.field(compare=False)
    failure: str = dataclasses.field(compare=False, default='')


class TableSource:
    """The table server offline: answers AskTable from a TableSet after a drawn latency."""

    def __init__(self, tables: TableSet, latency: LatencyModel, rng: np.random.Generator
                 ) -> None:
        self.tables = tables
        self.latency = latency
        self.rng = rng
        self.queue: list[_Answer] = []
        self.asked = 0
        self.lost = 0
        self.late = 0
        self.entries: dict[int, TableEntry] = {}

    def ask(self, ask: AskTable, now: float) -> None:
        """Queue the answer to a request, or lose it."""
        self.asked += 1
        latency = self.latency.draw(self.rng)
        if latency is None:
            self.lost += 1
            return
        request = ask.request
        try:
            entry: TableEntry | None = self.tables.table(request.amplitude).select(
                request.delta_phi, request.delta_phi_dot, request.side,
                interpolate=ask.feedback.interpolates)
            failure = ''
        except SelectionError as err:
            entry, failure = None, str(err)
        if entry is not None:
            self.entries[ask.token] = entry
        due = max(now, request.impact.time + latency)
        if due > ask.deadline:
            self.late += 1
        heapq.heappush(self.queue, _Answer(due, ask.token, entry, failure))

    def due(self, t: float) -> list[_Answer]:
        """Pop the answers due by t, in time order."""
        out = []
        while self.queue and self.queue[0].due <= t:
            out.append(heapq.heappop(self.queue))
        return out


class OfflineLoop:
    """One plant and the graph's controller in simulated time; `step` is one publish period."""

    def __init__(self, plant: Plant, planning: ModelParams, tables: TableSet,
                 supervisor: JugglingSupervisor, config: LoopConfig, *,
                 on_block: Callable[[SampleBlock], None] | None = None) -> None:
        self.plant = plant
        self.planning = planning
        self.tables = tables
        self.supervisor = supervisor
        self.config = config
        self.decimation = max(1, round(1.0 / (config.publish_rate_hz * plant.dt)))
        self.tracker = DeviationTracker()
        self.source = TableSource(tables, config.latency_model,
                                  np.random.default_rng([config.seed, 7]))
        self.drop_in = BallDropIn(config.ball_from_impact) if config.ball else None
        self.pending_pushes = sorted(config.pushes, key=lambda p: p.t)
        self.pending_steps = sorted(config.amplitude_steps)
        self.push_times: list[float] = []
        self.events: list[Event] = []
        self.planned: list[tuple[Planned, TableEntry | None]] = []
        self.times: list[np.ndarray] = []
        self.states: list[np.ndarray] = []
        self.ball_events: list[ImpactEvent | DropEvent] = []
        self.on_block = on_block
        self._sample_count = 0
        self._answering: int | None = None

    # --- the plant side ---------------------------------------------------------------

    def command(self, plan: PaddlePlan) -> None:
        """Send a plan to the axis; a plan that begins in the past is obeyed from now."""
        trajectory = PaddleTrajectory(plan.start, plan.t - plan.start, plan.z, plan.z_dot)
        if trajectory.begin_time_s < self.plant.t:
            trajectory = trajectory.from_time(self.plant.t)
        self.plant.command(trajectory)

    def _keep(self, block: SampleBlock) -> None:
        if self.on_block is not None:
            self.on_block(block)
        self.times.append(block.t)
        self.states.append(block.states)
        self.ball_events.extend(e for e in block.ball_events
                                if isinstance(e, ImpactEvent | DropEvent))

    def step(self) -> None:
        """Advance one publish period and feed the controller what the graph would see."""
        period = self.decimation * self.plant.dt
        periods = max(1.0, math.ceil((self._quiet_until() - self.plant.t) / period - 1e-9))
        target = self.plant.t + period * periods
        samples: list[tuple[StateSample, float]] = []
        release = None if self.drop_in is None else self.drop_in.take_due(target)
        if release is not None:
            samples += self._advance(max(self.plant.t, release.time))
            self.plant.launch_ball(release.impact_time, release.side, release.amplitude)
        samples += self._advance(target)
        for sample, z_p in samples:
            self._answers(sample.t)
            for answer in self.tracker.add(sample, sample.t):
                if isinstance(answer, Measured):
                    self.carry_out(self.supervisor.on_deviation(answer.index, answer.deviation,
                                                                sample.t))
            self.carry_out(self.supervisor.on_sample(sample, z_p, sample.t))
        self._answers(target)
        self._steps(target)
        self.tracker.tick(target)
        self.carry_out(self.supervisor.on_tick(target))

    def _quiet_until(self) -> float:
        """Return until when the controller needs neither a tick nor a sample at once.

        While juggling with nothing pending, the next thing that can happen is the deviation
        at the next scheduled impact: the plant may run to the first sample after it in one
        block (the samples, and so the results, are the same as period by period).
        """
        supervisor = self.supervisor
        if (supervisor.wants_samples or supervisor.pending is not None or self.source.queue
                or self.plant.t < 1.0):
            return self.plant.t
        times = [i.time for k, i in supervisor.impacts.items() if k not in supervisor.planned]
        if not times:
            return self.plant.t
        horizon = min(times)
        if self.drop_in is not None and self.drop_in.pending is not None:
            horizon = min(horizon, self.drop_in.pending.time)
        first = supervisor.first_impact
        if self.pending_steps and first is not None:
            horizon = min(horizon, first.time + self.pending_steps[0][0])
        return horizon

    def _advance(self, t: float) -> list[tuple[StateSample, float]]:
        block = self.plant.advance(t)
        self._keep(block)
        m = block.measurements
        out = []
        for i in range(len(m)):
            self._sample_count += 1
            if self._sample_count % self.decimation == 0:
                out.append((StateSample(float(m.t[i]), float(m.phi[i]), float(m.phi_dot[i])),
                            float(m.z_p[i])))
        return out

    def _answers(self, t: float) -> None:
        for answer in self.source.due(t):
            transition = None
            pending = self.supervisor.pending
            if answer.entry is not None and pending is not None and \
                    pending.token == answer.token:
                transition = self.supervisor.table_plan(answer.entry, pending.request)
            self._answering = answer.token
            self.carry_out(self.supervisor.on_answer(answer.token, transition, answer.failure,
                                                     answer.due))
            self._answering = None

    def _steps(self, t: float) -> None:
        first = self.supervisor.first_impact
        while first is not None and self.pending_steps and \
                first.time + self.pending_steps[0][0] <= t:
            reason = self.supervisor.set_target(math.radians(self.pending_steps.pop(0)[1]))
            if reason is not None:
                raise LoopError(reason)

    # --- the controller side ----------------------------------------------------------

    def carry_out(self, actions: list[Action]) -> None:
        """Do what the supervisor asks, as the commander node does over DDS."""
        for action in actions:
            if isinstance(action, CommandPaddle):
                self.command(action.plan)
            elif isinstance(action, PublishImpact):
                self._scheduled(action.impact)
            elif isinstance(action, AskTable):
                self.source.ask(action, self.plant.t)
            elif isinstance(action, Planned):
                self.planned.append((action, self._entry(action)))
            else:
                self.events.append(action)

    def _entry(self, planned: Planned) -> TableEntry | None:
        if planned.source is Source.ONLINE and self.supervisor.online is not None:
            last = self.supervisor.online.last
            return None if last is None else last.entry
        if planned.source is Source.TABLE and self._answering is not None:
            return self.source.entries.pop(self._answering, None)
        return None

    def _scheduled(self, impact: ScheduledImpact) -> None:
        self.tracker.schedule(ScheduledDeviation(impact.index, impact.time, impact.side,
                                                 impact.amplitude))
        if self.drop_in is not None:
            ball = self.plant.ball
            in_play = ball is not None and ball.phase is not Phase.DROPPED
            flight = juggling_constants(self.planning, impact.amplitude).flight_time
            self.drop_in.on_schedule(impact.index, impact.time, impact.side, impact.amplitude,
                                     flight, self.plant.t, in_play)
        first = self.supervisor.first_impact
        at = impact.time - PUSH_LEAD_S
        if (first is not None and self.pending_pushes
                and at >= first.time + self.pending_pushes[0].t and at >= self.plant.t):
            push = self.pending_pushes.pop(0)
            period = juggling_constants(self.planning, impact.amplitude).period
            dphi, dphid = push_for_deviation(period, PUSH_LEAD_S, push.delta_phi,
                                             push.delta_phi_dot)
            # The deviation is mirrored: on the RIGHT side the state moves the other way.
            self.plant.push(impact.side * dphi, impact.side * dphid, at=at)
            self.push_times.append(at)

    # --- runs -------------------------------------------------------------------------

    def run_until_juggling(self, timeout_s: float) -> None:
        """Step until the supervisor has aligned to a peak (mode approach or juggling)."""
        while self.supervisor.first_impact is None:
            if self.plant.t > timeout_s:
                raise LoopError(self._not_juggling(timeout_s))
            self.step()

    def _not_juggling(self, timeout_s: float) -> str:
        mode = self.supervisor.mode
        last = [e.text for e in self.events if e.kind is not EventKind.FALLBACK][-1:]
        if mode is Mode.SWING_UP:
            return (f'the swing-up did not reach {self.config.amplitude_deg:g} deg in '
                    f'{timeout_s:g} s' + (f' ({last[0]})' if last else ''))
        return (f'no juggling after {timeout_s:g} s (mode {mode.value}'
                + (f'; {last[0]}' if last else '; no pendulum peak: is it swinging?') + ')')

    def run_for(self, duration_s: float, progress: Callable[[float], None] | None = None
                ) -> None:
        """Step until duration_s after the first nominal impact (and the impact after it)."""
        first = self.supervisor.first_impact
        assert first is not None
        t_end = first.time + duration_s
        reported = 0.0
        while self.plant.t < t_end + 0.6:
            self.step()
            if progress is not None and self.plant.t - reported >= 1.0:
                reported = self.plant.t
                progress(min(1.0, (self.plant.t - first.time) / duration_s))

    def records(self, t_end: float) -> list[ImpactRecord]:
        """Return one record per impact whose transition was decided, up to t_end."""
        out = []
        for planned, entry in self.planned:
            request, deviation = planned.request, planned.deviation
            impact = request.impact
            if impact.time > t_end:
                continue
            out.append(ImpactRecord(
                index=impact.index, time=impact.time, side=impact.side,
                amplitude=impact.amplitude, target_amplitude=self.supervisor.cycle.
                target_amplitude,
                delta_phi=math.nan if deviation is None else deviation.delta_phi,
                delta_phi_dot=math.nan if deviation is None else deviation.delta_phi_dot,
                table_indices=(-1, -1) if entry is None else entry.indices,
                relaxed=False if entry is None else entry.relaxed,
                clamped=False if entry is None else entry.clamped, ball_impact_time=None,
                ball_impact_x=None, ball_dropped=False, source=planned.source.value,
                fallback_reason=None if planned.reason is None else planned.reason.value))
        return out


def _no_time() -> float:
    return 0.0


def make_supervisor(planning: ModelParams, tables: TableSet, config: LoopConfig
                    ) -> JugglingSupervisor:
    """Return the supervisor a commander with the config's parameters would run."""
    online = None
    supervisor_config = config.supervisor_config()
    if supervisor_config.feedback is Feedback.ONLINE:
        from sbj_planner.online import OnlinePlanner, OnlineSource

        planner = OnlinePlanner(planning, tables.ladder.amplitudes,
                                budget_s=config.online_budget_s)
        planner.prewarm()
        online = OnlineSource(planner)
    supervisor = JugglingSupervisor(planning, tables.ladder, math.radians(config.amplitude_deg),
                                    tables.nominal, supervisor_config, online=online,
                                    params_hash=params_hash(planning),
                                    clock=time.perf_counter if config.charge_compute_time
                                    else _no_time)
    supervisor.set_tables(tables.ladder.amplitudes)
    return supervisor


def run(planning: ModelParams, plant_params: ModelParams, tables: TableSet,
        config: LoopConfig, *, progress: Callable[[float], None] | None = None) -> LoopResult:
    """Run one closed loop and return its records and summary."""
    started = time.perf_counter()
    amplitude = math.radians(config.amplitude_deg)
    for _, target_deg in config.amplitude_steps:
        if not tables.ladder.covers(math.radians(target_deg)):
            raise LoopError(f'amplitude step to {target_deg:g} deg: '
                            f'{tables.ladder.why_not(math.radians(target_deg))}')
    supervisor = make_supervisor(planning, tables, config)
    start_deg = (config.swing_up_from_deg if config.swing_up_from_deg is not None
                 else config.start_amplitude_deg if config.start_amplitude_deg is not None
                 else config.amplitude_deg)
    plant_config = PlantConfig(
        seed=config.seed,
        sensors=SensorConfig(rate_hz=1000.0, angle_noise_deg=config.encoder_noise_deg))
    z_hold = juggling_constants(planning, amplitude).state_after_left_strike[2]
    plant = Plant(plant_params, plant_config,
                  initial_state=[math.radians(start_deg), 0.0, z_hold, 0.0])
    loop = OfflineLoop(plant, planning, tables, supervisor, config)
    # Until the approach, the paddle is told to hold still (never uncommanded).
    loop.command(PaddlePlan(np.array([0.0, 10.0]), np.full(2, z_hold), np.zeros(2),
                            np.zeros(2)))
    loop.run_until_juggling(config.swing_up_timeout_s if config.swing_up_from_deg is not None
                            else ALIGN_TIMEOUT_S)
    loop.run_for(config.duration_s, progress)
    first = supervisor.first_impact
    assert first is not None
    records = loop.records(first.time + config.duration_s)
    result = _finish(records, loop, config, first, time.perf_counter() - started)
    handover = supervisor.handover
    result.summary['swing_up_time_s'] = None if handover is None else handover.peak.t
    if supervisor.online is not None:
        timing = supervisor.online.planner.summary()
        result.summary['online'] = {'answers': supervisor.counts.online_answers,
                                    'misses': supervisor.counts.online_misses,
                                    'fallbacks': supervisor.counts.online_misses,
                                    'timing': dataclasses.asdict(timing)}
    return result


def _finish(records: list[ImpactRecord], loop: OfflineLoop, config: LoopConfig,
            first: ScheduledImpact, wall_s: float) -> LoopResult:
    events = loop.ball_events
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
    # Impact 0 ends the approach (planned from a free swing, not from a measured deviation):
    # the tracking statistics are those of the feedback, from impact 1 on.
    measured = [r for r in matched if math.isfinite(r.delta_phi) and r.index >= 1]
    dphi = np.degrees([r.delta_phi for r in measured])
    dphid = np.degrees([r.delta_phi_dot for r in measured])
    t = np.concatenate(loop.times)
    states = np.concatenate(loop.states)
    summary_plant = loop.plant.summary()
    simulated = float(t[-1] - t[0]) if t.size else 0.0
    supervisor = loop.supervisor
    reasons = {reason.value: count for reason, count in supervisor.counts.by_reason.items()}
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
        'final_amplitude_deg': math.degrees(supervisor.cycle.active_amplitude),
        'simulated_s': simulated,
        'wall_s': wall_s,
        'real_time_factor': simulated / wall_s if wall_s > 0 else math.inf,
        'feedback': config.feedback,
        'latency': config.latency_model.describe(),
        'fallbacks': supervisor.cycle.fallbacks,
        'fallback_reasons': reasons,
        'table_answers': supervisor.counts.table_answers,
        'table_requests': loop.source.asked,
        'table_answers_late': loop.source.late,
        'table_answers_lost': loop.source.lost,
        'modes': mode_sequence(loop.events),
        'push_times': loop.push_times,
        'recovery_half_swings': [recovery_half_swings(matched, t_push)
                                 for t_push in loop.push_times],
    }
    return LoopResult(tuple(matched), summary, t, states, tuple(loop.events))


def mode_sequence(events: Sequence[Event]) -> list[str]:
    """Return the modes the supervisor went through, in order (from its MODE events)."""
    return [e.mode.value for e in events if e.kind is EventKind.MODE and e.mode is not None]
