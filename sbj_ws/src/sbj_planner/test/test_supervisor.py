"""The juggling supervisor without DDS: every mode change and every fallback branch."""

from __future__ import annotations

from collections.abc import Callable
import functools
import math

import numpy as np
import pytest
from sbj_model import juggling_constants, load_params, params_hash, transition_problem
from sbj_planner.alignment import Peak
from sbj_planner.cycle import PaddlePlan
from sbj_planner.deviation import LEFT, Deviation, StateSample
from sbj_planner.feedback import Feedback, FeedbackError
from sbj_planner.ladder import AmplitudeLadder
from sbj_planner.online import OnlinePlanner, OnlineSource
from sbj_planner.supervisor import (
    Action,
    AskTable,
    CommandPaddle,
    Event,
    EventKind,
    FallbackReason,
    JugglingSupervisor,
    Mode,
    Planned,
    PublishImpact,
    Source,
    SupervisorConfig,
    SupervisorError,
)
from sbj_planner.swing_up import Handover
from sbj_planner.table_store import TableEntry

PARAMS = load_params()
HASH = params_hash(PARAMS)
A20, A21, A22 = (math.radians(a) for a in (20.0, 21.0, 22.0))
LADDER = AmplitudeLadder((A20, A21, A22))


@functools.lru_cache(maxsize=8)
def nominal_of(amplitude: float) -> TableEntry:
    constants = juggling_constants(PARAMS, amplitude)
    solution = transition_problem(PARAMS, amplitude).solve(constants.state_after_left_strike)
    assert solution.success
    return TableEntry(t=solution.t, states=solution.states, controls=solution.controls,
                      indices=(-1, -1), relaxed=False, final_error=solution.final_error)


class Clock:
    """A wall clock the test moves: `advance_on_read` seconds pass at every second read."""

    def __init__(self, advance_on_read: float = 0.0) -> None:
        self.t = 0.0
        self.reads = 0
        self.advance_on_read = advance_on_read

    def __call__(self) -> float:
        self.reads += 1
        if self.reads % 2 == 0:
            self.t += self.advance_on_read
        return self.t


def make(config: SupervisorConfig | None = None, *, clock: Callable[[], float] | None = None,
         online: OnlineSource | None = None) -> JugglingSupervisor:
    # The tests feed samples only until the first peak: the state is lost only where asked.
    config = config or SupervisorConfig(state_timeout_s=10.0)
    return JugglingSupervisor(PARAMS, LADDER, A20, nominal_of, config,
                              online=online, params_hash=HASH, clock=clock or Clock())


def of(actions: list[Action], kind: type) -> list:
    return [a for a in actions if isinstance(a, kind)]


def events(actions: list[Action], kind: EventKind) -> list[Event]:
    return [a for a in of(actions, Event) if a.kind is kind]


def swing(supervisor: JugglingSupervisor, amplitude: float, t_end: float, *, t0: float = 0.0,
          rate_hz: float = 200.0, z_p: float = 0.1) -> list[Action]:
    """Feed samples of a free swing phi = amplitude cos(w t) from t0 to t_end."""
    w = 2.0 * math.pi / juggling_constants(PARAMS, A20).period
    actions: list[Action] = []
    for k in range(round(t0 * rate_hz), round(t_end * rate_hz)):
        t = k / rate_hz
        sample = StateSample(t, amplitude * math.cos(w * t), -amplitude * w * math.sin(w * t))
        actions += supervisor.on_sample(sample, z_p, t)
        actions += supervisor.on_tick(t)
    return actions


def aligned(config: SupervisorConfig | None = None) -> tuple[JugglingSupervisor, list[Action]]:
    supervisor = make(config)
    return supervisor, swing(supervisor, A20, 1.2)


def deviation_at(supervisor: JugglingSupervisor, index: int, dphi: float = 0.0,
                 dphid: float = 0.0) -> tuple[list[Action], AskTable]:
    impact = supervisor.impacts[index]
    actions = supervisor.on_deviation(index, Deviation(impact.time, impact.side,
                                                       impact.amplitude, dphi, dphid, 0.005),
                                      impact.time + 0.003)
    asks = of(actions, AskTable)
    assert len(asks) == 1
    return actions, asks[0]


def answer(supervisor: JugglingSupervisor, ask: AskTable, delay: float = 0.008,
           **kwargs: object) -> list[Action]:
    plan = supervisor.table_plan(nominal_of(ask.request.amplitude), ask.request)
    return supervisor.on_answer(ask.token, plan, '', ask.request.impact.time + delay,
                                **kwargs)  # type: ignore[arg-type]


def planned(actions: list[Action]) -> Planned:
    found = of(actions, Planned)
    assert len(found) == 1
    return found[0]


def test_a_peak_of_the_swing_starts_the_approach_to_the_first_strike() -> None:
    supervisor, actions = aligned()
    modes = [e.mode for e in events(actions, EventKind.MODE)]
    assert modes == [Mode.APPROACH]
    first = of(actions, PublishImpact)[0].impact
    half = juggling_constants(PARAMS, A20).flight_time
    # The peak at T/2 (phi = -20 deg, the right), the first strike a period later.
    assert first.index == 0 and first.side == -LEFT
    assert first.time == pytest.approx(3 * half, abs=2e-3)
    plan = of(actions, CommandPaddle)[0].plan
    assert plan.start > half and plan.end == pytest.approx(first.time + PARAMS.tau)
    assert not supervisor.wants_samples


def test_the_release_from_rest_is_no_peak() -> None:
    supervisor = make()
    # A release at rest at t = 0: phi' flips sign within a sample; no peak until T/2.
    actions = swing(supervisor, A20, 0.4)
    assert supervisor.mode is Mode.WAITING and not of(actions, PublishImpact)


def test_a_table_answer_in_time_is_used_and_juggling_begins() -> None:
    supervisor, _ = aligned()
    actions, ask = deviation_at(supervisor, 0, math.radians(0.1), math.radians(-1.0))
    assert ask.feedback is Feedback.NEAREST
    assert ask.deadline == pytest.approx(ask.request.impact.time + PARAMS.tau - 0.015)
    assert [e.mode for e in events(actions, EventKind.MODE)] == [Mode.JUGGLING]
    done = answer(supervisor, ask)
    assert planned(done).source is Source.TABLE and planned(done).reason is None
    assert of(done, PublishImpact)[0].impact.index == 1
    status = supervisor.status()
    assert (status.table_answers, status.fallbacks, status.impact_count) == (1, 0, 1)


@pytest.mark.parametrize(('branch', 'reason'), [
    ('late', FallbackReason.LATE_ANSWER),
    ('failed', FallbackReason.FAILED_ANSWER),
    ('lost', FallbackReason.MISSED_DEADLINE),
    ('no service', FallbackReason.NO_SERVICE),
    ('other amplitude', FallbackReason.BAD_ANSWER),
    ('other parameters', FallbackReason.BAD_ANSWER),
    ('does not join', FallbackReason.BAD_ANSWER),
])
def test_every_failed_answer_falls_back_to_the_nominal_motion(branch: str,
                                                              reason: FallbackReason) -> None:
    supervisor, _ = aligned()
    _, ask = deviation_at(supervisor, 0)
    impact_time = ask.request.impact.time
    if branch == 'late':
        actions = answer(supervisor, ask, delay=PARAMS.tau - 0.015 + 0.002)
    elif branch == 'failed':
        actions = supervisor.on_answer(ask.token, None, 'table server: still being built',
                                       impact_time + 0.008)
    elif branch == 'lost':
        assert supervisor.on_tick(ask.deadline - 1e-4) == []
        actions = supervisor.on_tick(ask.deadline + 1e-4)
        # A straggler after the fallback changes nothing.
        assert answer(supervisor, ask, delay=0.04) == []
    elif branch == 'no service':
        actions = supervisor.on_no_service(ask.token)
    elif branch == 'other amplitude':
        actions = answer(supervisor, ask, amplitude=A22)
    elif branch == 'other parameters':
        actions = answer(supervisor, ask, params_hash='0' * 64)
    else:
        good = supervisor.table_plan(nominal_of(A20), ask.request)
        shifted = PaddlePlan(good.t + 0.001, good.z, good.z_dot, good.z_ddot)
        actions = supervisor.on_answer(ask.token, shifted, '', impact_time + 0.008)
    fallbacks = events(actions, EventKind.FALLBACK)
    assert [e.reason for e in fallbacks] == [reason]
    assert planned(actions).source is Source.NOMINAL and planned(actions).reason is reason
    assert of(actions, CommandPaddle) and of(actions, PublishImpact)
    status = supervisor.status()
    assert status.fallbacks == 1 and status.last_fallback_reason.startswith(reason.value)
    if branch == 'other amplitude':
        assert 'another amplitude' in fallbacks[0].text


def test_a_missing_deviation_falls_back_once_the_wait_is_over() -> None:
    supervisor, _ = aligned()
    impact = supervisor.impacts[0]
    assert supervisor.on_tick(impact.time + 0.029) == []
    actions = supervisor.on_tick(impact.time + 0.031)
    assert [e.reason for e in events(actions, EventKind.FALLBACK)] == [
        FallbackReason.NO_DEVIATION]
    assert planned(actions).deviation is None
    # A deviation that comes after all is not answered twice.
    late = Deviation(impact.time, impact.side, impact.amplitude, 0.0, 0.0, 0.005)
    assert supervisor.on_deviation(0, late, impact.time + 0.04) == []


def test_dynamic_deadlines_take_effect_at_once() -> None:
    supervisor, _ = aligned()
    supervisor.deviation_wait_s = 0.005
    impact = supervisor.impacts[0]
    assert events(supervisor.on_tick(impact.time + 0.006), EventKind.FALLBACK)
    supervisor.answer_margin_s = 0.04
    _, ask = deviation_at(supervisor, 1)
    assert ask.deadline == pytest.approx(ask.request.impact.time + PARAMS.tau - 0.04)


def test_an_online_miss_asks_the_table_then_falls_back_to_nominal() -> None:
    planner = OnlinePlanner(PARAMS, [A20], jit=False, budget_s=0.0)
    supervisor = make(SupervisorConfig(feedback=Feedback.ONLINE, state_timeout_s=10.0),
                      online=OnlineSource(planner))
    swing(supervisor, A20, 1.2)
    actions, ask = deviation_at(supervisor, 0)
    assert ask.feedback is Feedback.INTERPOLATED
    assert [e.reason for e in events(actions, EventKind.FALLBACK)] == [
        FallbackReason.ONLINE_MISS]
    done = answer(supervisor, ask)
    assert planned(done).source is Source.TABLE
    assert planned(done).reason is FallbackReason.ONLINE_MISS
    _, ask = deviation_at(supervisor, 1)
    late = answer(supervisor, ask, delay=0.045)
    assert planned(late).source is Source.NOMINAL
    status = supervisor.status()
    assert (status.online_answers, status.online_misses, status.table_answers,
            status.fallbacks) == (0, 2, 1, 1)


def test_an_online_answer_in_time_is_used_without_the_table() -> None:
    planner = OnlinePlanner(PARAMS, [A20], jit=False, budget_s=60.0)
    planner.problem(A20)
    supervisor = make(SupervisorConfig(feedback=Feedback.ONLINE, state_timeout_s=10.0),
                      online=OnlineSource(planner))
    swing(supervisor, A20, 1.2)
    impact = supervisor.impacts[0]
    actions = supervisor.on_deviation(0, Deviation(impact.time, impact.side, impact.amplitude,
                                                   math.radians(0.2), 0.0, 0.005),
                                      impact.time + 0.003)
    assert not of(actions, AskTable)
    assert planned(actions).source is Source.ONLINE
    assert supervisor.status().online_answers == 1


def test_online_feedback_needs_its_planner() -> None:
    with pytest.raises(SupervisorError, match='online planner'):
        make(SupervisorConfig(feedback=Feedback.ONLINE))
    supervisor = make()
    assert 'restart the commander' in (supervisor.set_feedback(Feedback.ONLINE) or '')
    assert supervisor.set_feedback(Feedback.INTERPOLATED) is None
    with pytest.raises(FeedbackError, match='nearest, interpolated, online'):
        Feedback.parse('bilinear')


def test_amplitude_steps_accepted_refused_and_stepped_one_rung_at_a_time() -> None:
    supervisor = make(SupervisorConfig(step_interval=2, state_timeout_s=10.0))
    assert 'the tables cover 20, 21, 22 deg' in (supervisor.set_target(math.radians(25.0))
                                                 or '')
    assert supervisor.set_target(math.nan) is not None
    supervisor.set_tables((A20, A21))
    assert 'the tables cover 20, 21 deg' in (supervisor.set_target(A22) or '')
    supervisor.set_tables((A20, A21, A22))
    assert supervisor.set_target(A22) is None
    swing(supervisor, A20, 1.2)
    steps = []
    for index in range(6):
        actions, ask = deviation_at(supervisor, index)
        steps += events(actions, EventKind.AMPLITUDE_STEP)
        answer(supervisor, ask)
        assert ask.request.amplitude == supervisor.cycle.active_amplitude
    assert [e.impact_index for e in steps] == [1, 3]
    assert math.degrees(supervisor.cycle.active_amplitude) == pytest.approx(22.0)
    assert '21 -> 22 deg' in steps[1].text


def test_a_small_swing_is_swung_up_and_handed_over_to_juggling() -> None:
    supervisor = make()
    actions = swing(supervisor, math.radians(2.0), 1.2)
    assert supervisor.mode is Mode.SWING_UP and supervisor.wants_samples
    assert [e.mode for e in events(actions, EventKind.MODE)] == [Mode.SWING_UP]
    assert of(actions, CommandPaddle)
    # The hand-over at a peak of the target amplitude (what the swing-up controller gives).
    z_hold = juggling_constants(PARAMS, A20).state_after_left_strike[2]
    handover = Handover(Peak(40.0, LEFT, A20), z_hold, 40.01, 41.0)
    done = supervisor.hand_over(handover, 40.01)
    assert supervisor.mode is Mode.APPROACH
    assert of(done, PublishImpact)[0].impact.time == pytest.approx(
        40.0 + 2 * juggling_constants(PARAMS, A20).flight_time)


def test_an_approach_ready_too_late_waits_for_the_next_peak() -> None:
    # Planning takes a whole second of wall time here: the approach would start in the past.
    supervisor = make(clock=Clock(advance_on_read=1.0))
    actions = swing(supervisor, A20, 1.2)
    refused = events(actions, EventKind.APPROACH_REFUSED)
    assert refused and 'ready too late' in refused[0].text
    assert supervisor.mode is Mode.WAITING and not of(actions, PublishImpact)


def test_a_lost_state_stops_juggling_and_starts_over_when_it_is_back() -> None:
    supervisor, _ = aligned(SupervisorConfig(state_timeout_s=0.25))
    last = 1.2 - 1 / 200
    assert supervisor.on_tick(last + 0.2) == []
    lost = supervisor.on_tick(last + 0.3)
    assert [e.mode for e in events(lost, EventKind.MODE)] == [Mode.STATE_LOST]
    assert supervisor.impacts == {} and supervisor.wants_samples
    assert supervisor.on_tick(last + 0.4) == []
    back = swing(supervisor, A20, 3.0, t0=2.0)
    assert [e.mode for e in events(back, EventKind.MODE)][:2] == [Mode.WAITING, Mode.APPROACH]


def test_bad_settings_are_refused() -> None:
    with pytest.raises(SupervisorError, match='answer_margin_s'):
        SupervisorConfig(answer_margin_s=0.1)
    with pytest.raises(SupervisorError, match='step_interval'):
        SupervisorConfig(step_interval=0)
    assert make().on_sample(StateSample(0.0, math.nan, 0.0), 0.1, 0.0) == []
    assert np.isfinite(make().status().target_amplitude)
