"""The emulated drive's clock: SYNC arrivals placed on the master's period grid."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
from sbj_driver.emulator.sync_grid import SyncGrid

PERIOD = 1e-3


def master_sends(latenesses: list[float], skips: list[int], t0: float,
                 drift_ppm: float = 0.0) -> list[tuple[int, float]]:
    """Return (period index, bus time stamp) of what CanCycle sends: late by [0, T), skipping."""
    sent = []
    k = 0
    for lateness, skip in zip(latenesses, skips, strict=True):
        k += skip
        deadline = t0 + k * PERIOD
        sent.append((k, (deadline + lateness * PERIOD) * (1.0 + drift_ppm * 1e-6)))
        k += 1
    return sent


@settings(max_examples=200, deadline=None)
@given(data=st.data(), n=st.integers(2, 400))
def test_every_sync_lands_in_the_period_it_was_sent_for(data: st.DataObject, n: int) -> None:
    # A start-up of ten periods without a skip, one of them on time (the master's usual case:
    # its median lateness is a few percent of T), then any lateness up to 0.99 T, and skips.
    startup = data.draw(st.lists(st.floats(0.0, 0.99), min_size=10, max_size=10))
    startup[data.draw(st.integers(0, 9))] = 0.0
    latenesses = startup + data.draw(st.lists(st.floats(0.0, 0.99), min_size=n, max_size=n))
    skips = [0] * 10 + data.draw(st.lists(st.sampled_from([0, 0, 0, 0, 1, 3]), min_size=n,
                                          max_size=n))
    sent = master_sends(latenesses, skips, t0=1.8e9)
    grid = SyncGrid(PERIOD)
    grid.restart(sent[0][1], 7)
    slots = [7] + [grid.place(stamp) for _, stamp in sent[1:]]
    assert slots == [7 + k for k, _ in sent]


def test_a_late_first_sync_moves_the_grid_to_the_earlier_ones() -> None:
    grid = SyncGrid(PERIOD)
    grid.restart(0.0009, 0)  # the first SYNC 0.9 T late
    assert grid.place(0.0010) == 1  # the next one on time: it is not in slot 0 again
    assert grid.time_of(1) == pytest.approx(0.0010)
    assert grid.place(0.0026) == 2  # then 0.6 T late: still slot 2 (rounding would say 3)


@pytest.mark.parametrize('drift_ppm', [-200.0, 200.0])
def test_the_grid_follows_a_clock_drift(drift_ppm: float) -> None:
    # 200 ppm over 20 s: 4 ms, four periods of drift between the two clocks.
    n = 20_000
    sent = master_sends([0.3 + 0.2 * math.sin(k) for k in range(n)], [0] * n, t0=100.0,
                        drift_ppm=drift_ppm)
    grid = SyncGrid(PERIOD)
    grid.restart(sent[0][1], 0)
    assert [grid.place(stamp) for _, stamp in sent[1:]] == list(range(1, n))


def test_a_bad_period_is_refused() -> None:
    with pytest.raises(ValueError, match='period_s'):
        SyncGrid(0.0)
