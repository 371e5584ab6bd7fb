"""The amplitudes the tables cover, and quasi-static steps between them (the paper's V.B)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
import math

#: The paper's (30): 20, 21, ..., 28, 28.5, 29, 29.5, 30 degrees.
PAPER_AMPLITUDES_DEG: tuple[float, ...] = (
    *(float(a) for a in range(20, 29)), 28.5, 29.0, 29.5, 30.0)

#: Two amplitudes closer than this are the same table [rad] (0.001 deg).
SAME_AMPLITUDE_RAD = math.radians(1e-3)


def format_deg(amplitudes_rad: Iterable[float]) -> str:
    """Return amplitudes as a short degree list for messages."""
    return ', '.join(f'{math.degrees(a):g}' for a in amplitudes_rad)


@dataclass(frozen=True)
class AmplitudeLadder:
    """Sorted table amplitudes [rad]; a step moves a given number of rungs toward a target."""

    amplitudes: tuple[float, ...]

    def __post_init__(self) -> None:
        if not self.amplitudes:
            raise ValueError('an amplitude ladder needs at least one amplitude')
        if any(b - a < SAME_AMPLITUDE_RAD for a, b in zip(self.amplitudes,
                                                          self.amplitudes[1:], strict=False)):
            raise ValueError(f'amplitudes must increase strictly, got '
                             f'{format_deg(self.amplitudes)} deg')

    @classmethod
    def from_deg(cls, amplitudes_deg: Iterable[float]) -> AmplitudeLadder:
        """Return the ladder of amplitudes given in degrees, in any order."""
        return cls(tuple(sorted(math.radians(a) for a in amplitudes_deg)))

    def index(self, amplitude: float) -> int | None:
        """Return the rung of an amplitude, or None if no table covers it."""
        for i, a in enumerate(self.amplitudes):
            if abs(a - amplitude) < SAME_AMPLITUDE_RAD:
                return i
        return None

    def covers(self, amplitude: float) -> bool:
        """Say whether a table exists for this amplitude."""
        return self.index(amplitude) is not None

    def why_not(self, amplitude: float) -> str:
        """Return the reason an amplitude is refused, naming the valid values."""
        return (f'no table for {math.degrees(amplitude):g} deg; the tables cover '
                f'{format_deg(self.amplitudes)} deg')

    def step_toward(self, active: float, target: float, rungs: int = 1) -> float:
        """Return the amplitude `rungs` table steps from active toward target (never past)."""
        i, j = self.index(active), self.index(target)
        if i is None:
            raise ValueError(self.why_not(active))
        if j is None:
            raise ValueError(self.why_not(target))
        if rungs < 1:
            raise ValueError(f'a step needs at least one rung, got {rungs}')
        if j > i:
            return self.amplitudes[min(i + rungs, j)]
        if j < i:
            return self.amplitudes[max(i - rungs, j)]
        return self.amplitudes[i]
