"""The mirrored deviation at each nominal impact, recomputed from the recorded joint states.

Independent of the deviation node (no sbj_planner import): the same documented method, written
again here, so a difference between the two comes only from which samples each of them saw.
phi is interpolated with the cubic Hermite polynomial through the two samples around the
impact (angle and rate), phi' linearly; the deviation is mirrored on the RIGHT side
(docs/architecture.md): delta_phi = side * phi - amplitude, delta_phi_dot = side * phi'.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sbj_analysis.topics import JointStates, NodeDeviation, ScheduledImpact

#: The interval (23) of the paper: |delta_phi| <= 0.5 deg, |delta_phi_dot| <= 3 deg/s.
INTERVAL_DELTA_PHI = math.radians(0.5)
INTERVAL_DELTA_PHI_DOT = math.radians(3.0)

#: Default agreement tolerance with the deviation node: 1 % of the half-widths of (23).
TOLERANCE_DELTA_PHI = 0.01 * INTERVAL_DELTA_PHI
TOLERANCE_DELTA_PHI_DOT = 0.01 * INTERVAL_DELTA_PHI_DOT

#: The deviation node's default max_sample_gap_s.
MAX_SAMPLE_GAP_S = 0.02


@dataclasses.dataclass(frozen=True)
class ImpactDeviation:
    """The recomputed mirrored deviation at one nominal impact (rad, rad/s, s)."""

    index: int
    time: float
    side: int
    amplitude: float
    delta_phi: float
    delta_phi_dot: float
    sample_gap: float

    def inside_interval(self) -> bool:
        """Return whether the deviation lies inside the interval (23)."""
        return (abs(self.delta_phi) <= INTERVAL_DELTA_PHI
                and abs(self.delta_phi_dot) <= INTERVAL_DELTA_PHI_DOT)


@dataclasses.dataclass(frozen=True)
class NotComputed:
    """A scheduled impact without a recomputed deviation, and why."""

    index: int
    time: float
    reason: str


def interpolate_pendulum(states: JointStates, t: float) -> tuple[float, float, float] | str:
    """Return (phi, phi', sample gap) at time t, or why the samples cannot give it."""
    times = states.t
    if times.size == 0 or t > times[-1]:
        return 'no joint state after the impact time'
    if t < times[0]:
        return 'no joint state before the impact time'
    i = int(np.searchsorted(times, t, side='left'))
    if times[i] == t:
        return float(states.phi[i]), float(states.phi_dot[i]), 0.0
    t0, t1 = times[i - 1], times[i]
    h = t1 - t0
    s = (t - t0) / h
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    p0, p1 = states.phi[i - 1], states.phi[i]
    v0, v1 = states.phi_dot[i - 1], states.phi_dot[i]
    phi = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
    phi_dot = v0 + s * (v1 - v0)
    return float(phi), float(phi_dot), float(h)


def recompute_deviations(states: JointStates, impacts: list[ScheduledImpact], *,
                         max_sample_gap_s: float = MAX_SAMPLE_GAP_S
                         ) -> tuple[list[ImpactDeviation], list[NotComputed]]:
    """Return the mirrored deviation at every scheduled impact the samples bracket."""
    found: list[ImpactDeviation] = []
    missing: list[NotComputed] = []
    for impact in impacts:
        result = interpolate_pendulum(states, impact.time)
        if isinstance(result, str):
            missing.append(NotComputed(impact.index, impact.time, result))
            continue
        phi, phi_dot, gap = result
        if gap > max_sample_gap_s:
            missing.append(NotComputed(impact.index, impact.time,
                                       f'the samples around it are {1000 * gap:.1f} ms apart '
                                       f'(more than {1000 * max_sample_gap_s:.1f} ms)'))
            continue
        found.append(ImpactDeviation(impact.index, impact.time, impact.side, impact.amplitude,
                                     impact.side * phi - impact.amplitude,
                                     impact.side * phi_dot, gap))
    return found, missing


@dataclasses.dataclass(frozen=True)
class DeviationDifference:
    """Node minus recomputed deviation at one impact (rad, rad/s)."""

    index: int
    time: float
    delta_phi: float
    delta_phi_dot: float
    within_tolerance: bool


@dataclasses.dataclass(frozen=True)
class Comparison:
    """How the deviation node's values agree with the recomputation."""

    differences: list[DeviationDifference]
    only_recomputed: list[int]
    only_node: list[int]
    mismatched_impacts: list[int]
    tolerance_delta_phi: float
    tolerance_delta_phi_dot: float

    @property
    def max_abs_delta_phi(self) -> float:
        """Return the largest |difference| of delta_phi [rad] (NaN if none compared)."""
        return max((abs(d.delta_phi) for d in self.differences), default=math.nan)

    @property
    def max_abs_delta_phi_dot(self) -> float:
        """Return the largest |difference| of delta_phi_dot [rad/s] (NaN if none compared)."""
        return max((abs(d.delta_phi_dot) for d in self.differences), default=math.nan)

    @property
    def exceeding(self) -> int:
        """Return the number of impacts whose difference exceeds the tolerance."""
        return sum(not d.within_tolerance for d in self.differences)


def compare_with_node(recomputed: list[ImpactDeviation], node: list[NodeDeviation], *,
                      tolerance_delta_phi: float = TOLERANCE_DELTA_PHI,
                      tolerance_delta_phi_dot: float = TOLERANCE_DELTA_PHI_DOT) -> Comparison:
    """Return node minus recomputed deviation per impact index, with the tolerance verdicts."""
    mine = {d.index: d for d in recomputed}
    theirs = {d.index: d for d in node}
    differences = []
    mismatched = []
    for index in sorted(set(mine) & set(theirs)):
        a, b = mine[index], theirs[index]
        if a.side != b.side or abs(a.amplitude - b.amplitude) > 1e-9:
            mismatched.append(index)
        d_phi = b.delta_phi - a.delta_phi
        d_phi_dot = b.delta_phi_dot - a.delta_phi_dot
        ok = abs(d_phi) <= tolerance_delta_phi and abs(d_phi_dot) <= tolerance_delta_phi_dot
        differences.append(DeviationDifference(index, a.time, d_phi, d_phi_dot, ok))
    return Comparison(differences, sorted(set(mine) - set(theirs)),
                      sorted(set(theirs) - set(mine)), mismatched, tolerance_delta_phi,
                      tolerance_delta_phi_dot)


def impacts_from_node(node: list[NodeDeviation]) -> list[ScheduledImpact]:
    """Return the nominal impacts the deviation node reported (when the schedule is missing)."""
    return [ScheduledImpact(d.index, d.time, d.side, d.amplitude, d.receive_time) for d in node]
