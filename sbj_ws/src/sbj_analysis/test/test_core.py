"""The pure pieces: interpolation, comparison, push detection, peaks, drops, segments, JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from sbj_analysis.deviation import (
    ImpactDeviation,
    compare_with_node,
    interpolate_pendulum,
    recompute_deviations,
)
from sbj_analysis.errors import IdentificationError
from sbj_analysis.identification import held_segments
from sbj_analysis.metrics import (
    ball_drops,
    detect_pushes,
    measured_peaks,
    percentiles,
    service_latencies,
)
from sbj_analysis.report import clean
from sbj_analysis.topics import (
    BALL_DROPPED,
    BALL_FLIGHT,
    BallSeries,
    JointStates,
    NodeDeviation,
    PushRecord,
    ScheduledImpact,
    TrajectorySegment,
)


def states_of(t: np.ndarray, phi: np.ndarray, phi_dot: np.ndarray,
              z_p: np.ndarray | None = None) -> JointStates:
    z = np.full(t.size, 0.1) if z_p is None else z_p
    return JointStates(t, phi, phi_dot, z, np.zeros(t.size))


def test_hermite_interpolation_is_exact_for_cubics() -> None:
    t = np.linspace(0.0, 1.0, 11)
    states = states_of(t, 2 * t**3 - t**2 + 0.5, 6 * t**2 - 2 * t)
    phi, phi_dot, gap = interpolate_pendulum(states, 0.437)  # type: ignore[misc]
    assert phi == pytest.approx(2 * 0.437**3 - 0.437**2 + 0.5, abs=1e-14)
    assert gap == pytest.approx(0.1)
    assert phi_dot == pytest.approx(np.interp(0.437, t, 6 * t**2 - 2 * t))
    assert interpolate_pendulum(states, 1.5) == 'no joint state after the impact time'


@pytest.mark.parametrize(('side', 'phi', 'phi_dot', 'expected'), [
    (1, 0.36, 0.02, (0.01, 0.02)),
    (-1, -0.36, 0.02, (0.01, -0.02)),
])
def test_deviation_is_mirrored(side: int, phi: float, phi_dot: float,
                               expected: tuple[float, float]) -> None:
    t = np.array([0.0, 1.0])
    states = states_of(t, np.array([phi, phi]), np.array([phi_dot, phi_dot]))
    found, missing = recompute_deviations(states, [ScheduledImpact(3, 0.0, side, 0.35, 0.0)])
    assert not missing
    assert (found[0].delta_phi, found[0].delta_phi_dot) == pytest.approx(expected)


def test_wide_gap_is_not_interpolated() -> None:
    states = states_of(np.array([0.0, 0.1]), np.zeros(2), np.zeros(2))
    found, missing = recompute_deviations(states, [ScheduledImpact(0, 0.05, 1, 0.3, 0.0)])
    assert not found and 'apart' in missing[0].reason


def test_comparison_tolerance() -> None:
    mine = [ImpactDeviation(i, float(i), 1, 0.35, 0.001 * i, 0.0, 0.005) for i in range(4)]
    node = [NodeDeviation(i, float(i), 1, 0.35, 0.001 * i + (1e-3 if i == 2 else 0.0), 0.0,
                          0.005, float(i)) for i in range(1, 5)]
    comparison = compare_with_node(mine, node)
    assert comparison.exceeding == 1
    assert comparison.only_recomputed == [0] and comparison.only_node == [4]
    assert comparison.max_abs_delta_phi == pytest.approx(1e-3)


def _devs(values: list[tuple[float, float]]) -> list[ImpactDeviation]:
    return [ImpactDeviation(i, 1.0 * i, 1, 0.35, math.radians(a), math.radians(b), 0.005)
            for i, (a, b) in enumerate(values)]


def test_push_from_record_and_from_jump() -> None:
    values = [(0.1, 0.5)] * 4 + [(2.0, -20.0), (0.8, -5.0), (0.1, 1.0)] + [(0.0, 0.0)] * 4
    (push,) = detect_pushes(_devs(values))
    assert push.source == 'deviation jump' and push.onset_index == 4
    assert push.half_swings == 2 and push.settled_fully
    assert push.excluded == (4, 5)
    (recorded,) = detect_pushes(_devs(values), [PushRecord(3.5, 0.0, -0.3)])
    assert recorded.source == 'record' and recorded.time == 3.5 and recorded.half_swings == 2
    drift = [(0.1, 2.5), (0.1, 3.2), (0.1, 2.9)] + [(0.0, 0.0)] * 3
    assert detect_pushes(_devs(drift)) == []  # just outside (23), no jump: no push
    never = [(0.0, 0.0)] * 3 + [(3.0, -30.0)] * 3
    (stuck,) = detect_pushes(_devs(never))
    assert stuck.half_swings is None and stuck.recovered_index is None


def test_measured_peaks_of_a_cosine() -> None:
    t = np.arange(0.0, 5.0, 0.005)
    omega = math.pi / 0.9375
    phi = math.radians(20.0) * np.cos(omega * (t - 0.3))
    peaks = measured_peaks(states_of(t, phi, -math.radians(20.0) * omega *
                                     np.sin(omega * (t - 0.3))))
    assert len(peaks) >= 4
    for peak in peaks:
        assert math.degrees(peak.amplitude) == pytest.approx(20.0, abs=1e-3)
        assert ((peak.time - 0.3) / 0.9375) % 1.0 == pytest.approx(0.0, abs=2e-3) or \
            ((peak.time - 0.3) / 0.9375) % 1.0 == pytest.approx(1.0, abs=2e-3)


def test_drops_latency_and_percentiles() -> None:
    phase = np.array([BALL_FLIGHT, BALL_FLIGHT, BALL_DROPPED, BALL_DROPPED, BALL_FLIGHT,
                      BALL_DROPPED])
    ball = BallSeries(np.arange(6.0), np.zeros(6), np.zeros(6), phase,
                      np.array([4, 5, 5, 5, 0, 1]))
    drops, at_start = ball_drops(ball)
    assert [(d.time, d.impacts) for d in drops] == [(2.0, 5), (5.0, 1)] and not at_start

    impacts = [ScheduledImpact(i, float(i), 1, 0.35, 0.0) for i in range(3)]
    segments = [TrajectorySegment(t, t, np.array([t, t + 1]), np.zeros(2), np.zeros(2),
                                  np.zeros(2)) for t in (0.01, 1.02)]
    found, unanswered = service_latencies(impacts, segments)
    assert [round(x.latency, 6) for x in found] == [0.01, 0.02] and unanswered == []
    stats = percentiles([0.01, 0.02, 0.03])
    assert stats['p50'] == pytest.approx(0.02) and stats['max'] == pytest.approx(0.03)
    assert percentiles([])['count'] == 0


def test_held_segments_split_where_the_paddle_moves() -> None:
    t = np.arange(0.0, 12.0, 0.005)
    phi = 0.3 * np.cos(3.3 * t)
    z = np.where(t < 5.0, 0.02, np.where(t < 6.0, 0.02 + 0.07 * (t - 5.0), 0.09))
    segments, notes = held_segments(states_of(t, phi, -0.99 * np.sin(3.3 * t), z), 'bag')
    assert [round(s.z_p, 3) for s in segments] == [0.02, 0.09]
    assert notes
    with pytest.raises(IdentificationError, match='paddle_joint'):
        held_segments(states_of(t, phi, phi, np.full(t.size, math.nan)), 'bag')


def test_clean_makes_valid_json() -> None:
    data = clean({'a': math.nan, 'b': np.float64(1.5), 'c': np.arange(3), 'd': np.bool_(True),
                  'e': (1, math.inf)})
    assert json.loads(json.dumps(data, allow_nan=False)) == {'a': None, 'b': 1.5,
                                                             'c': [0, 1, 2], 'd': True,
                                                             'e': [1, None]}
