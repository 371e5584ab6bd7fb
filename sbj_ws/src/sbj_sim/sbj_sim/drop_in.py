"""When a ball is dropped in: the one rule of the simulator node and the offline loop (pure)."""

from __future__ import annotations

from dataclasses import dataclass

#: The ball enters this long into its nominal flight from the previous impact, as a hand drops
#: it in: clear of the paddle, on the flight that meets the coming nominal impact [s].
RELEASE_AFTER_S = 0.1


@dataclass(frozen=True)
class Release:
    """A ball to put on its nominal flight at `time` [s] to meet the impact at impact_time."""

    time: float
    impact_time: float
    side: int
    amplitude: float


class BallDropIn:
    """Drops a ball in for the first scheduled impact from `from_impact` on while none is up."""

    def __init__(self, from_impact: int) -> None:
        if from_impact < 0:
            raise ValueError(f'from_impact must be 0 or more, got {from_impact}')
        self.from_impact = from_impact
        self.pending: Release | None = None

    def on_schedule(self, index: int, impact_time: float, side: int, amplitude: float,
                    flight_time: float, now: float, ball_in_play: bool) -> Release | None:
        """Plan the release for a newly scheduled impact, if one is due; return it."""
        if index < self.from_impact or ball_in_play or self.pending is not None:
            return None
        release = max(now, impact_time - flight_time + RELEASE_AFTER_S)
        if release >= impact_time:
            return None
        self.pending = Release(release, impact_time, side, amplitude)
        return self.pending

    def take_due(self, t: float) -> Release | None:
        """Return the pending release if it is due by t, and forget it."""
        if self.pending is None or self.pending.time > t:
            return None
        release, self.pending = self.pending, None
        return release
