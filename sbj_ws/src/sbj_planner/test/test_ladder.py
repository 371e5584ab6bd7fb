import math

import pytest
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG, AmplitudeLadder


def paper() -> AmplitudeLadder:
    return AmplitudeLadder.from_deg(PAPER_AMPLITUDES_DEG)


def test_paper_amplitudes_are_the_13_of_30():
    assert PAPER_AMPLITUDES_DEG == (20, 21, 22, 23, 24, 25, 26, 27, 28, 28.5, 29, 29.5, 30)


@pytest.mark.parametrize(('active', 'target', 'rungs', 'expected'), [
    (20, 25, 1, 21), (24, 25, 1, 25), (25, 20, 1, 24), (28, 30, 1, 28.5), (29.5, 28, 1, 29),
    (20, 25, 3, 23), (24, 25, 3, 25), (22, 22, 1, 22),
])
def test_one_rung_toward_the_target(active, target, rungs, expected):
    step = paper().step_toward(math.radians(active), math.radians(target), rungs)
    assert math.degrees(step) == pytest.approx(expected)


def test_uncovered_amplitude_names_the_valid_ones():
    ladder = paper()
    assert not ladder.covers(math.radians(23.7))
    assert ladder.why_not(math.radians(23.7)) == (
        'no table for 23.7 deg; the tables cover 20, 21, 22, 23, 24, 25, 26, 27, 28, 28.5, '
        '29, 29.5, 30 deg')


def test_ladder_must_increase():
    with pytest.raises(ValueError, match='increase strictly'):
        AmplitudeLadder((0.3, 0.3))
