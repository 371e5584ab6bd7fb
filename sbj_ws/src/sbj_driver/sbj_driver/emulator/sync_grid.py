"""The emulated drive's clock: each SYNC's arrival placed on the master's period grid.

A CSP drive interpolates on its own cycle, locked to the master's SYNC; it does not take every
arrival time at face value. The emulator needs the same: the index (slot) of the master's
period each SYNC belongs to, so that a target is reached at the end of its own period and a
skipped period is bridged, whatever the arrival jitter.

The master (sbj_driver's `CanCycle`) sends the SYNC of period k at its deadline plus a lateness
in [0, T): a wake-up later than a whole period skips the periods it missed. So with the grid
placed at the earliest arrivals, floor((arrival - anchor) / T) is the master's period. Rounding
to the nearest grid point instead (what a grid centred on the first arrival needs) assigns a
SYNC late by more than half a period to the next period, which made the emulated demand jump
back and forth by a period's motion (1 mm at 1 m/s) and the axis overshoot into its
following-error window on a loaded machine.

The grid is exact once it has seen an arrival on time (the master's median lateness is a few
percent of T); before, a SYNC earlier than all before it that follows a skipped period is put
one period early. The grid moves to any arrival earlier than it (the first SYNC may itself
have been late), and up when a whole window of arrivals was late (the bus time stamps are wall
clock, the master's deadlines a monotonic clock: the two may drift apart by some ppm).
"""

from __future__ import annotations

import math

from sbj_driver.errors import DriverConfigError

__all__ = ['SyncGrid']

_ROUNDING = 1e-3
"""Part of T an arrival may be before its grid point and still count for it: wall-clock time
stamps near 2e9 s resolve 0.24 us, and an on-time SYNC must not land a period early."""


class SyncGrid:
    """Places SYNC arrivals on the master's period grid.

    Args:
        period_s: the SYNC period T [s].
        window_slots: periods over which the earliest arrival is watched for drift.
        drift_fraction: a window whose earliest arrival was later than this part of T moves
            the grid up to it.

    """

    def __init__(self, period_s: float, *, window_slots: int = 1000,
                 drift_fraction: float = 0.25) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise DriverConfigError(f'period_s={period_s} must be positive')
        self.period_s = period_s
        self.window_slots = window_slots
        self.drift_fraction = drift_fraction
        self.anchor = math.nan
        """Wall time of slot 0 [s]; nan before the first `restart`."""
        self.last_slot = 0
        self._window_start = 0
        self._window_earliest = math.inf

    @property
    def started(self) -> bool:
        """Return whether the grid has an anchor."""
        return self.anchor == self.anchor

    def restart(self, now: float, slot: int) -> None:
        """Put the arrival at wall time `now` [s] in `slot` and the grid through it."""
        self.anchor = now - slot * self.period_s
        self.last_slot = slot
        self._window_start = slot
        self._window_earliest = math.inf

    def place(self, now: float) -> int:
        """Return the slot of a SYNC that arrived at wall time `now` [s] (after `restart`)."""
        period = self.period_s
        x = (now - self.anchor) / period
        slot = math.floor(x + _ROUNDING)
        if slot <= self.last_slot:
            slot = self.last_slot + 1  # the master never sends two SYNCs in one period
        if x < slot:
            # Earlier than the grid: the grid was late (it started at a late arrival).
            self.anchor = now - slot * period
            x = float(slot)
        self._window_earliest = min(self._window_earliest, x - slot)
        if slot - self._window_start >= self.window_slots:
            if self._window_earliest > self.drift_fraction:
                self.anchor += self._window_earliest * period
            self._window_start = slot
            self._window_earliest = math.inf
        self.last_slot = slot
        return slot

    def time_of(self, slot: int) -> float:
        """Return the wall time of a slot's start [s]."""
        return self.anchor + slot * self.period_s
