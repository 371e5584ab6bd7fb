"""How late the table's answer reaches the controller in the offline loop (pure).

The offline loop stands in for the graph's transport: an answer reaches the supervisor
`latency` after its nominal impact, drawn from a model: fixed, normal, lognormal, or the
latencies measured in a bag (`ros2 run sbj_analysis analyze BAG` writes them to
latency_s.txt, one per line, the nominal impact to the arrival of the trajectory). On top of
any of them a `late_fraction` of answers comes `late_s` after the impact (past every
deadline) and a `loss_fraction` never comes, so the supervisor's fallbacks are exercised the
way a loaded machine exercises them in the graph.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

KINDS = ('fixed', 'normal', 'lognormal', 'empirical')
#: A late answer comes this long after its impact: after the transition began (tau = 50 ms).
DEFAULT_LATE_S = 0.06


class LatencyError(ValueError):
    """A latency model that cannot be drawn from; the message says what to give instead."""


@dataclass(frozen=True)
class LatencyModel:
    """Impact-to-answer latency [s].

    Attributes:
        kind: fixed (value_s), normal (mean value_s, standard deviation spread_s; drawn values
            below zero are zero), lognormal (median value_s, log standard deviation spread_s),
            empirical (uniformly one of samples_s).
        late_fraction: share of answers that come late_s after the impact instead.
        loss_fraction: share of answers that never come.

    """

    kind: str = 'fixed'
    value_s: float = 0.008
    spread_s: float = 0.0
    samples_s: tuple[float, ...] = ()
    late_fraction: float = 0.0
    late_s: float = DEFAULT_LATE_S
    loss_fraction: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise LatencyError(f'latency kind must be one of {", ".join(KINDS)}, got '
                               f'{self.kind!r}')
        for name in ('value_s', 'spread_s', 'late_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise LatencyError(f'{name} must lie in [0, 1] s, got {value}')
        for name in ('late_fraction', 'loss_fraction'):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise LatencyError(f'{name} must lie in [0, 1], got {value}')
        if self.late_fraction + self.loss_fraction > 1.0:
            raise LatencyError('late_fraction + loss_fraction must not exceed 1')
        if self.kind == 'empirical' and not self.samples_s:
            raise LatencyError('an empirical latency model needs at least one sample')
        if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in self.samples_s):
            raise LatencyError('empirical latencies must lie in [0, 1] s')

    @classmethod
    def fixed(cls, latency_s: float) -> LatencyModel:
        """Return a model whose every answer comes latency_s after its impact."""
        return cls('fixed', value_s=latency_s)

    @classmethod
    def from_file(cls, path: Path, **extra: float) -> LatencyModel:
        """Return the empirical model of a file of latencies [s], one a line (# comments)."""
        try:
            lines = Path(path).read_text().splitlines()
        except OSError as err:
            raise LatencyError(f'cannot read latencies from {path}: {err.strerror}') from None
        values = []
        for number, line in enumerate(lines, start=1):
            text = line.split('#', 1)[0].strip()
            if not text:
                continue
            try:
                values.append(float(text))
            except ValueError:
                raise LatencyError(f'{path}:{number}: {text!r} is not a latency in seconds')\
                    from None
        if not values:
            raise LatencyError(f'{path} holds no latency; write one [s] a line (ros2 run '
                               'sbj_analysis analyze BAG writes latency_s.txt)')
        return cls('empirical', samples_s=tuple(values), **extra)

    @classmethod
    def parse(cls, spec: str, **extra: float) -> LatencyModel:
        """Return the model of a command-line spec.

        'fixed:MS', 'normal:MEAN_MS,STD_MS', 'lognormal:MEDIAN_MS,SIGMA' or 'file:PATH'.
        """
        kind, _, rest = spec.partition(':')
        if kind == 'file':
            return cls.from_file(Path(rest), **extra)
        try:
            numbers = [float(v) for v in rest.split(',')] if rest else []
        except ValueError:
            numbers = []
        shapes = {'fixed': 1, 'normal': 2, 'lognormal': 2}
        if kind not in shapes or len(numbers) != shapes[kind]:
            raise LatencyError(f'latency {spec!r}: give fixed:MS, normal:MEAN_MS,STD_MS, '
                               'lognormal:MEDIAN_MS,SIGMA or file:PATH')
        if kind == 'lognormal':
            return cls(kind, value_s=numbers[0] / 1000.0, spread_s=numbers[1],
                       **extra)  # type: ignore[arg-type]
        return cls(kind, value_s=numbers[0] / 1000.0,
                   spread_s=numbers[1] / 1000.0 if len(numbers) > 1 else 0.0,
                   **extra)  # type: ignore[arg-type]

    def draw(self, rng: np.random.Generator) -> float | None:
        """Return one answer's latency [s], or None for an answer that never comes."""
        u = float(rng.random())
        if u < self.loss_fraction:
            return None
        if u < self.loss_fraction + self.late_fraction:
            return self.late_s
        if self.kind == 'fixed':
            return self.value_s
        if self.kind == 'normal':
            return max(0.0, float(rng.normal(self.value_s, self.spread_s)))
        if self.kind == 'lognormal':
            return float(self.value_s * math.exp(rng.normal(0.0, self.spread_s)))
        return float(self.samples_s[int(rng.integers(len(self.samples_s)))])

    def describe(self) -> str:
        """Return the model in a few words, for reports."""
        base = {'fixed': f'fixed {1000 * self.value_s:g} ms',
                'normal': f'normal {1000 * self.value_s:g} +- {1000 * self.spread_s:g} ms',
                'lognormal': f'lognormal median {1000 * self.value_s:g} ms, sigma '
                             f'{self.spread_s:g}',
                'empirical': f'{len(self.samples_s)} measured latencies'}[self.kind]
        if self.late_fraction:
            base += f', {100 * self.late_fraction:g} % late'
        if self.loss_fraction:
            base += f', {100 * self.loss_fraction:g} % lost'
        return base
