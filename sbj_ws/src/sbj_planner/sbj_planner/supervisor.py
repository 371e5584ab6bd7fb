"""The juggling controller, written once: modes, deadlines and every fallback rule (pure).

The commander node, the offline closed loop (sbj_sim.closed_loop) and the studies drive the
same `JugglingSupervisor`; only where its inputs come from differs (DDS messages and a
service, or the simulated plant and a table source with a latency model).

Inputs, each with the time `now` [s] at which it happened on the robot's clock:
  on_sample     a measured pendulum sample and paddle height (needed while waiting for a
                peak and while swinging up; `wants_samples` says when)
  on_deviation  the deviation measured at a scheduled nominal impact
  on_answer     the table's answer to an `AskTable` (a transition, or why there is none)
  on_tick       the clock: deadlines of answers and deviations, a lost state
Outputs, returned by every input as a list, in the order to carry them out:
  CommandPaddle the paddle plan to send to the axis
  PublishImpact the next nominal impact (for the deviation measurement)
  AskTable      a table request with its deadline; answer it with on_answer(token, ...)
  Planned       which source the transition after an impact came from (for records)
  Event         a mode change, a fallback (with its reason), an amplitude step, an online
                miss, a refused approach: for the log and the status

Modes: WAITING for a peak of the measured swing; SWING_UP with the paddle alone when the
peak is below `swing_up_below`; APPROACH from a peak to the first strike (sbj_planner.
alignment); JUGGLING from the first measured impact on; STATE_LOST when no sample came for
`state_timeout_s` (no new plan: the axis runs out the plan it has and its limiter brakes it
to a hold; a fresh sample starts over from WAITING).

Fallbacks, in order: an online solve that misses its deadline asks the table for its
interpolated entry (`Feedback.table_mode`); a table answer that fails, does not fit the plan
(another amplitude, another parameter file, a trajectory that does not join) or comes after
`deadline` = transition start - answer_margin_s, and a deviation that does not come within
deviation_wait_s of the impact, give the nominal transition (22). Each is counted and named.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import enum
import math
import time

import numpy as np
from sbj_model import ModelParams, juggling_constants, striking_acceleration

from sbj_planner.alignment import Peak, PeakDetector, plan_approach
from sbj_planner.cycle import (
    CyclePlan,
    JugglingCycle,
    PaddlePlan,
    ScheduledImpact,
    TransitionRequest,
    strike_plan,
    transition_plan,
)
from sbj_planner.deviation import Deviation, StateSample
from sbj_planner.errors import PlannerError
from sbj_planner.feedback import Feedback
from sbj_planner.ladder import SAME_AMPLITUDE_RAD, AmplitudeLadder
from sbj_planner.online import OnlineSource
from sbj_planner.swing_up import Handover, SwingUpController, SwingUpError, SwingUpPhase
from sbj_planner.table_store import TableEntry

#: A plan must begin this long after it is issued: one that begins in the axis' past is cut.
HOLD_LEAD_S = 0.005
#: The approach must start at least this long after it is ready, or it waits for the next peak.
APPROACH_LEAD_S = 0.01
#: An answer's trajectory joins the plan if its ends lie this close to the schedule [s], [m].
JOIN_TIME_TOLERANCE_S = 1e-6
JOIN_STATE_TOLERANCE = 1e-5


class Mode(enum.Enum):
    """What the controller is doing; the value is the status topic's `mode`."""

    WAITING = 'waiting'
    SWING_UP = 'swing_up'
    APPROACH = 'approach'
    JUGGLING = 'juggling'
    STATE_LOST = 'state_lost'


class FallbackReason(enum.Enum):
    """Why a transition fell back to a lesser source; the value names it in the status."""

    ONLINE_MISS = 'online solve missed'
    NO_SERVICE = 'table service not available'
    FAILED_ANSWER = 'table answer failed'
    BAD_ANSWER = 'table answer does not fit'
    LATE_ANSWER = 'table answer late'
    MISSED_DEADLINE = 'table answer missed its deadline'
    NO_DEVIATION = 'no deviation measured at the impact'


class EventKind(enum.Enum):
    """What an Event reports."""

    MODE = 'mode'
    FALLBACK = 'fallback'
    AMPLITUDE_STEP = 'amplitude_step'
    APPROACH_REFUSED = 'approach_refused'
    SWING_UP_FAILED = 'swing_up_failed'


class SupervisorError(PlannerError, ValueError):
    """A setting the supervisor cannot work with."""


@dataclass(frozen=True)
class CommandPaddle:
    """Send this paddle plan to the axis."""

    plan: PaddlePlan


@dataclass(frozen=True)
class PublishImpact:
    """Announce the next nominal impact (the deviation is measured there)."""

    impact: ScheduledImpact


@dataclass(frozen=True)
class AskTable:
    """Ask the table for a transition; its answer must arrive by `deadline` [s]."""

    token: int
    request: TransitionRequest
    feedback: Feedback
    deadline: float


class Source(enum.Enum):
    """Where the transition after an impact came from."""

    ONLINE = 'online'
    TABLE = 'table'
    NOMINAL = 'nominal'


@dataclass(frozen=True)
class Planned:
    """The transition after an impact is decided (for records; nothing to send)."""

    request: TransitionRequest
    deviation: Deviation | None
    source: Source
    reason: FallbackReason | None


@dataclass(frozen=True)
class Event:
    """Something worth a log line and a status update.

    `reason` is set on FALLBACK events (the fallback that happened: ONLINE_MISS goes to the
    table, every other one to the nominal motion); `text` says it in a sentence.
    """

    kind: EventKind
    text: str
    impact_index: int | None = None
    reason: FallbackReason | None = None
    mode: Mode | None = None


Action = CommandPaddle | PublishImpact | AskTable | Planned | Event


@dataclass(frozen=True)
class SupervisorConfig:
    """Tunables of the controller (SI units).

    Attributes:
        feedback: the feedback mode (online needs an OnlineSource).
        answer_margin_s: a table answer must arrive this long before its transition starts.
        deviation_wait_s: how long after a nominal impact its deviation may come.
        swing_up_below: a first peak below this amplitude is swung up first [rad]; 0: never.
        peak_min_amplitude: smaller turning points are noise, not peaks [rad].
        state_timeout_s: no sample for this long: the state is lost (a shorter gap than a
            half-swing costs at most a fallback for the deviation it hides).
        step_interval, step_rungs, bias_gain: the amplitude steps and the integral action of
            sbj_planner.cycle.JugglingCycle.

    """

    feedback: Feedback = Feedback.NEAREST
    answer_margin_s: float = 0.015
    deviation_wait_s: float = 0.03
    swing_up_below: float = math.radians(18.0)
    peak_min_amplitude: float = math.radians(0.3)
    state_timeout_s: float = 1.0
    step_interval: int = 10
    step_rungs: int = 1
    bias_gain: float = 0.0

    def __post_init__(self) -> None:
        for name, low, high in (('answer_margin_s', 0.0, 0.045),
                                ('deviation_wait_s', 0.001, 0.045),
                                ('swing_up_below', 0.0, math.radians(30.0)),
                                ('peak_min_amplitude', 0.0, math.radians(10.0)),
                                ('state_timeout_s', 0.01, 10.0), ('bias_gain', 0.0, 1.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise SupervisorError(f'{name} must lie in [{low:g}, {high:g}], got {value}')
        if self.step_interval < 1 or self.step_rungs < 1:
            raise SupervisorError(f'step_interval and step_rungs must be at least 1, got '
                                  f'{self.step_interval}, {self.step_rungs}')


@dataclass
class Counts:
    """Where the transitions came from, for the status.

    JugglingCycle counts the fallbacks to nominal; `by_reason` says why each fallback happened.
    """

    table_answers: int = 0
    online_answers: int = 0
    online_misses: int = 0
    by_reason: dict[FallbackReason, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Status:
    """What the status topic shows."""

    mode: Mode
    feedback: Feedback
    active_amplitude: float
    target_amplitude: float
    impact_count: int
    fallbacks: int
    last_fallback_reason: str
    table_answers: int
    online_answers: int
    online_misses: int


@dataclass
class _Pending:
    token: int
    request: TransitionRequest
    deviation: Deviation | None
    deadline: float
    online_missed: bool


class JugglingSupervisor:
    """The juggling controller: feed it what happens, carry out what it returns."""

    def __init__(self, params: ModelParams, ladder: AmplitudeLadder, target_amplitude: float,
                 nominal_of: Callable[[float], TableEntry], config: SupervisorConfig, *,
                 online: OnlineSource | None = None, params_hash: str = '',
                 clock: Callable[[], float] = time.perf_counter) -> None:
        if config.feedback is Feedback.ONLINE and online is None:
            raise SupervisorError('feedback online needs an online planner '
                                  '(sbj_planner.online.OnlineSource)')
        self.params = params
        self.config = config
        self.feedback = config.feedback
        self.answer_margin_s = config.answer_margin_s
        self.deviation_wait_s = config.deviation_wait_s
        self.online = online
        self.params_hash = params_hash
        self.ladder = ladder
        self.table_ladder: AmplitudeLadder | None = None
        self._clock = clock
        self.cycle = JugglingCycle(
            params=params, ladder=ladder,
            constants_of=lambda a: juggling_constants(params, a), nominal_of=nominal_of,
            target_amplitude=target_amplitude, step_interval=config.step_interval,
            step_rungs=config.step_rungs, bias_gain=config.bias_gain)
        self.mode = Mode.WAITING
        self.counts = Counts()
        self.last_fallback_reason = ''
        self.swing_up: SwingUpController | None = None
        self.handover: Handover | None = None
        self.first_impact: ScheduledImpact | None = None
        self.peaks = PeakDetector(min_amplitude=config.peak_min_amplitude)
        self.impacts: dict[int, ScheduledImpact] = {}
        self.planned: set[int] = set()
        self.pending: _Pending | None = None
        self.last_sample_at: float | None = None
        self._tokens = 0
        self._u_strike = striking_acceleration(params)

    # --- what the drivers ask -------------------------------------------------------------

    @property
    def wants_samples(self) -> bool:
        """Say whether every state sample matters now (waiting or swinging up)."""
        return self.mode in (Mode.WAITING, Mode.SWING_UP, Mode.STATE_LOST)

    def status(self) -> Status:
        """Return what the status topic shows."""
        return Status(
            mode=self.mode, feedback=self.feedback,
            active_amplitude=self.cycle.active_amplitude,
            target_amplitude=self.cycle.target_amplitude,
            impact_count=self.cycle.impact_count, fallbacks=self.cycle.fallbacks,
            last_fallback_reason=self.last_fallback_reason,
            table_answers=self.counts.table_answers, online_answers=self.counts.online_answers,
            online_misses=self.counts.online_misses)

    def target_refusal(self, amplitude: float) -> str | None:
        """Return why a target amplitude would be refused (no ladder or table covers it)."""
        for ladder in (self.ladder, self.table_ladder):
            if ladder is not None and not (math.isfinite(amplitude) and ladder.covers(amplitude)):
                return ladder.why_not(amplitude)
        return None

    def set_target(self, amplitude: float) -> str | None:
        """Set the target amplitude; return why not if neither ladder nor tables cover it."""
        return self.target_refusal(amplitude) or self.cycle.set_target(amplitude)

    def set_tables(self, amplitudes: tuple[float, ...]) -> None:
        """Remember which amplitudes the table source holds (an empty tuple: unknown)."""
        self.table_ladder = AmplitudeLadder(tuple(sorted(amplitudes))) if amplitudes else None

    def feedback_refusal(self, feedback: Feedback) -> str | None:
        """Return why a feedback mode would be refused (online needs its planner at start)."""
        if feedback is Feedback.ONLINE and self.online is None:
            return ('online feedback compiles its solver at start: restart the commander with '
                    '-p feedback:=online')
        return None

    def set_feedback(self, feedback: Feedback) -> str | None:
        """Switch the feedback mode; return why not (online needs its planner at start)."""
        why = self.feedback_refusal(feedback)
        if why is None:
            self.feedback = feedback
        return why

    # --- inputs ---------------------------------------------------------------------------

    def on_sample(self, sample: StateSample, z_p: float, now: float) -> list[Action]:
        """Take one measured sample (t, phi, phi') and paddle height [m]."""
        if not all(math.isfinite(v) for v in (sample.t, sample.phi, sample.phi_dot, z_p)):
            return []
        self.last_sample_at = now
        actions: list[Action] = []
        if self.mode is Mode.STATE_LOST:
            actions += self._set_mode(Mode.WAITING, 'the state is back; waiting for a peak')
        if self.mode is Mode.SWING_UP:
            return actions + self._pump(sample, z_p, now)
        if self.mode is not Mode.WAITING:
            return actions
        peak = self.peaks.add(sample)
        if peak is None:
            return actions
        if abs(peak.phi) < self.config.swing_up_below:
            return actions + self._start_swing_up(z_p, now)
        return actions + self._align(peak, np.array([peak.phi, 0.0, z_p, 0.0]), now)

    def hand_over(self, handover: Handover, now: float) -> list[Action]:
        """Start juggling from a swing-up run outside the supervisor (a study's strategy)."""
        self.handover = handover
        return self._align(handover.peak, handover.peak_state, now)

    def on_deviation(self, index: int, deviation: Deviation, now: float) -> list[Action]:
        """Take the deviation measured at scheduled impact `index`."""
        impact = self.impacts.get(index)
        if (impact is None or index in self.planned
                or self.mode not in (Mode.APPROACH, Mode.JUGGLING)):
            return []
        actions = self._enter_juggling()
        self.planned.add(index)
        request, step = self._request(impact, deviation)
        actions += step
        deadline = self.cycle.transition_start(impact) - self.answer_margin_s
        if self.feedback is Feedback.ONLINE and self.online is not None:
            started = self._clock()
            entry = self.online.select(request)
            done = now + (self._clock() - started)
            if entry is not None and done <= deadline:
                self.counts.online_answers += 1
                return actions + self._execute(request, self.table_plan(entry, request),
                                               deviation, Source.ONLINE)
            why = ('it came after the deadline' if entry is not None else
                   'no answer' if self.online.last is None
                   else self.online.last.stats.outcome.value.replace('_', ' '))
            self.counts.online_misses += 1
            actions.append(self._fallback_event(
                request, FallbackReason.ONLINE_MISS, f'{why}; asking the table'))
        self._tokens += 1
        self.pending = _Pending(self._tokens, request, deviation, deadline,
                                online_missed=self.feedback is Feedback.ONLINE)
        return [*actions, AskTable(self._tokens, request, self.feedback.table_mode, deadline)]

    def on_answer(self, token: int, transition: PaddlePlan | None, failure: str, now: float,
                  *, amplitude: float | None = None, params_hash: str = '') -> list[Action]:
        """Take the table's answer to AskTable `token`: a transition, or the failure's reason.

        amplitude [rad] and params_hash, where the source reports them, must be the
        request's and this controller's; the transition must join the plan.
        """
        pending = self.pending
        if pending is None or pending.token != token:
            return []
        self.pending = None
        request, deviation = pending.request, pending.deviation
        if now > pending.deadline:
            return self._fall_back(request, deviation, FallbackReason.LATE_ANSWER,
                                   f'{1000.0 * (now - pending.deadline):.1f} ms late')
        if transition is None:
            return self._fall_back(request, deviation, FallbackReason.FAILED_ANSWER,
                                   failure or 'no answer')
        why = self._misfit(request, transition, amplitude, params_hash)
        if why is not None:
            return self._fall_back(request, deviation, FallbackReason.BAD_ANSWER, why)
        self.counts.table_answers += 1
        return self._execute(request, transition, deviation, Source.TABLE,
                             FallbackReason.ONLINE_MISS if pending.online_missed else None)

    def on_no_service(self, token: int) -> list[Action]:
        """Say that AskTable `token` could not be sent (no table service)."""
        pending = self.pending
        if pending is None or pending.token != token:
            return []
        self.pending = None
        return self._fall_back(pending.request, pending.deviation, FallbackReason.NO_SERVICE,
                               'not reachable')

    def on_tick(self, now: float) -> list[Action]:
        """Check the deadlines of answers and deviations, and whether the state still comes."""
        actions: list[Action] = []
        if (self.last_sample_at is not None and self.mode is not Mode.STATE_LOST
                and now - self.last_sample_at > self.config.state_timeout_s):
            self._forget_schedule()
            return self._set_mode(
                Mode.STATE_LOST, f'no joint state for {now - self.last_sample_at:.2f} s; the '
                'paddle runs out its plan and is braked to a hold; juggling starts over when the '
                'state is back')
        if self.mode not in (Mode.APPROACH, Mode.JUGGLING):
            return actions
        if self.pending is not None and now > self.pending.deadline:
            pending, self.pending = self.pending, None
            actions += self._fall_back(pending.request, pending.deviation,
                                       FallbackReason.MISSED_DEADLINE, 'no answer by the deadline')
        for index, impact in sorted(self.impacts.items()):
            if index not in self.planned and now > impact.time + self.deviation_wait_s:
                actions += self._enter_juggling()
                self.planned.add(index)
                request, step = self._request(impact, Deviation(
                    impact.time, impact.side, impact.amplitude, 0.0, 0.0, math.nan))
                actions += step
                actions += self._fall_back(request, None, FallbackReason.NO_DEVIATION,
                                           f'none within {self.deviation_wait_s:g} s')
        return actions

    # --- the modes ------------------------------------------------------------------------

    def _set_mode(self, mode: Mode, why: str) -> list[Action]:
        if mode is self.mode:
            return []
        self.mode = mode
        return [Event(EventKind.MODE, why, mode=mode)]

    def _start_swing_up(self, z_p: float, now: float) -> list[Action]:
        try:
            self.swing_up = SwingUpController(self.params, self.cycle.active_amplitude,
                                              'pumping')
            hold = self.swing_up.start(now + HOLD_LEAD_S, self.swing_up.z_hold)
        except SwingUpError as err:
            self.swing_up = None
            return [Event(EventKind.SWING_UP_FAILED, f'cannot swing up: {err}')]
        return [*self._set_mode(Mode.SWING_UP, f'swinging up to '
                                f'{math.degrees(self.cycle.active_amplitude):g} deg with the '
                                'paddle'),
                CommandPaddle(hold)]

    def _pump(self, sample: StateSample, z_p: float, now: float) -> list[Action]:
        assert self.swing_up is not None
        try:
            plan = self.swing_up.update(sample, z_p)
        except SwingUpError as err:
            return [Event(EventKind.SWING_UP_FAILED, f'swing-up stopped: {err}')]
        actions: list[Action] = [] if plan is None else [CommandPaddle(plan)]
        if self.swing_up.status is SwingUpPhase.TIMED_OUT:
            self.swing_up = None
            self.peaks = PeakDetector(min_amplitude=self.config.peak_min_amplitude)
            return [*actions, Event(EventKind.SWING_UP_FAILED, 'the swing-up timed out; '
                                    'starting over from the next peak'),
                    *self._set_mode(Mode.WAITING, 'waiting for a peak')]
        handover = self.swing_up.handover
        if self.swing_up.done and handover is not None:
            self.handover = handover
            actions += self._set_mode(Mode.WAITING, f'swung up: '
                                      f'{math.degrees(handover.amplitude):.2f} deg at '
                                      f'{handover.peak.t:.3f} s')
            actions += self._align(handover.peak, handover.peak_state, now)
        return actions

    def _align(self, peak: Peak, peak_state: np.ndarray, now: float) -> list[Action]:
        started = self._clock()
        try:
            approach = plan_approach(self.params, self.cycle.active_amplitude, peak, peak_state)
        except (PlannerError, ValueError) as err:
            return [Event(EventKind.APPROACH_REFUSED, f'no approach from the peak at '
                          f'{peak.t:.3f} s: {err}; waiting for the next peak')]
        ready = now + (self._clock() - started)
        if approach.transition.start < ready + APPROACH_LEAD_S:
            return [Event(EventKind.APPROACH_REFUSED, f'the approach from the peak at '
                          f'{peak.t:.3f} s was ready too late ({ready:.3f} s for a start at '
                          f'{approach.transition.start:.3f} s); waiting for the next peak')]
        first = self.cycle.first_impact(approach.first_impact.time, approach.first_impact.side)
        self.first_impact = first
        self.impacts.clear()
        self.planned.clear()
        self.pending = None
        self.impacts[first.index] = first
        return [*self._set_mode(Mode.APPROACH, f'aligned to the peak at {peak.t:.3f} s '
                                f'({math.degrees(peak.phi):.2f} deg); first impact '
                                f'{first.time:.3f} s, side {first.side}'),
                CommandPaddle(approach.paddle_plan(self.params, ready + HOLD_LEAD_S)),
                PublishImpact(first)]

    def _enter_juggling(self) -> list[Action]:
        if self.mode is Mode.APPROACH:
            return self._set_mode(Mode.JUGGLING, 'juggling')
        return []

    def _forget_schedule(self) -> None:
        self.impacts.clear()
        self.planned.clear()
        self.pending = None
        self.swing_up = None
        self.peaks = PeakDetector(min_amplitude=self.config.peak_min_amplitude)

    # --- one impact -----------------------------------------------------------------------

    def _request(self, impact: ScheduledImpact, deviation: Deviation
                 ) -> tuple[TransitionRequest, list[Action]]:
        before = self.cycle.active_amplitude
        request = self.cycle.request_for(impact, deviation)
        if self.cycle.active_amplitude == before:
            return request, []
        return request, [Event(EventKind.AMPLITUDE_STEP, f'amplitude '
                               f'{math.degrees(before):g} -> '
                               f'{math.degrees(self.cycle.active_amplitude):g} deg (target '
                               f'{math.degrees(self.cycle.target_amplitude):g} deg)',
                               impact_index=impact.index)]

    def table_plan(self, entry: TableEntry, request: TransitionRequest) -> PaddlePlan:
        """Return an entry (table or online) as the transition that answers a request."""
        return transition_plan(entry, self.cycle.transition_start(request.impact),
                               self._u_strike)

    def _misfit(self, request: TransitionRequest, transition: PaddlePlan,
                amplitude: float | None, params_hash: str) -> str | None:
        """Return why an answer does not fit the request and the plan, or None."""
        if amplitude is not None and abs(amplitude - request.amplitude) >= SAME_AMPLITUDE_RAD:
            return (f'answered for {math.degrees(amplitude):g} deg, asked for '
                    f'{math.degrees(request.amplitude):g} deg (is a table file under another '
                    "amplitude's name?)")
        if params_hash and self.params_hash and params_hash != self.params_hash:
            return (f'built for parameters {params_hash}, the commander plans with '
                    f'{self.params_hash}: start both with the same model_params_file')
        start = self.cycle.transition_start(request.impact)
        constants = juggling_constants(self.params, request.amplitude)
        t_next = request.impact.time + constants.flight_time
        strike = strike_plan(self.params, constants, t_next - self.params.tau,
                             t_next + self.params.tau, t_next)
        if (abs(transition.start - start) > JOIN_TIME_TOLERANCE_S
                or abs(transition.end - strike.start) > JOIN_TIME_TOLERANCE_S):
            return (f'the trajectory spans {transition.start:.6f} .. {transition.end:.6f} s, '
                    f'the plan needs {start:.6f} .. {strike.start:.6f} s')
        end_error = max(abs(transition.z[-1] - strike.z[0]),
                        abs(transition.z_dot[-1] - strike.z_dot[0]))
        if end_error > JOIN_STATE_TOLERANCE:
            return (f'the trajectory ends {end_error:.2g} away from the next strike (another '
                    'parameter file?)')
        params = self.params
        if (transition.z.min() < params.z_p_min - JOIN_STATE_TOLERANCE
                or transition.z.max() > params.z_p_max + JOIN_STATE_TOLERANCE
                or np.max(np.abs(transition.z_ddot[:-1])) > params.u_max + 1e-9):
            return 'the trajectory leaves the paddle limits'
        return None

    def _fallback_event(self, request: TransitionRequest, reason: FallbackReason,
                        detail: str) -> Event:
        text = f'{reason.value}: {detail}'
        self.last_fallback_reason = text
        self.counts.by_reason[reason] = self.counts.by_reason.get(reason, 0) + 1
        target = 'the table' if reason is FallbackReason.ONLINE_MISS else 'the nominal motion'
        return Event(EventKind.FALLBACK, f'impact {request.impact.index}: {target} ({text})',
                     impact_index=request.impact.index, reason=reason)

    def _fall_back(self, request: TransitionRequest, deviation: Deviation | None,
                   reason: FallbackReason, detail: str) -> list[Action]:
        event = self._fallback_event(request, reason, detail)
        return [event, *self._execute(request, None, deviation, Source.NOMINAL, reason)]

    def _execute(self, request: TransitionRequest, transition: PaddlePlan | None,
                 deviation: Deviation | None, source: Source,
                 reason: FallbackReason | None = None) -> list[Action]:
        plan: CyclePlan = self.cycle.plan(request, transition)
        self.impacts[plan.next_impact.index] = plan.next_impact
        for index in [i for i in self.impacts if i < plan.next_impact.index - 4]:
            del self.impacts[index]
            self.planned.discard(index)
        return [Planned(request, deviation, source, reason), CommandPaddle(plan.paddle),
                PublishImpact(plan.next_impact)]
