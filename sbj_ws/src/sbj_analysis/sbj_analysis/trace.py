"""The critical path from each nominal impact to the plan at the plant, hop by hop (/sbj/trace).

Every node on the path publishes one PathTrace record an impact (sbj_ros.trace): the deviation
node, the commander and the table server stamp theirs with the nominal impact; the plant (sim or
driver), which knows only the trajectory, with the trajectory's start, which the commander's
record carries too. Joined, they give each impact's times from the impact to the plant, and the
table: p50 / p99 / max of every hop and of the whole path. The times are ROS times of the nodes'
clocks (one machine: one clock).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import dataclasses
import itertools
from typing import Any

from sbj_analysis.document import Strong, Table, Text, table_markdown
from sbj_analysis.metrics import percentiles

#: The hops in path order (the constants of sbj_interfaces/msg/PathTrace).
HOPS: tuple[str, ...] = (
    'sample_measured', 'sample_received', 'deviation_published', 'deviation_received',
    'request_sent', 'request_received', 'answer_ready', 'answer_received', 'fallback',
    'plan_published', 'plan_received', 'plan_queued',
)
IMPACT = 'impact'
#: What each hop's time measures, for the report (keyed by the hop it ends at).
HOP_MEANINGS: dict[str, str] = {
    'sample_measured': 'the first sample after the impact is measured (sampling)',
    'sample_received': 'joint state publish and transport to the deviation node',
    'deviation_published': 'deviation node: interpolation',
    'deviation_received': 'deviation publish and transport to the commander',
    'request_sent': 'commander: supervisor',
    'request_received': 'request send and transport to the table server',
    'answer_ready': 'table server: lookup and answer',
    'answer_received': 'answer transport to the commander',
    'fallback': 'commander: decided to fall back',
    'plan_published': 'commander: answer checked, plan joined and written',
    'plan_received': 'plan publish and transport to the plant',
    'plan_queued': 'plant: plan parsed and handed to the axis',
}
#: Records of one impact have stamps this close [ns] (float seconds of a ROS time round-trip
#: to within a microsecond; impacts are half a swing apart).
JOIN_TOLERANCE_NS = 50_000


@dataclasses.dataclass(frozen=True)
class TraceRecord:
    """One node's hops for one impact (impact_ns 0: a plant's record, keyed by plan_start_ns)."""

    node: str
    impact_ns: int
    plan_start_ns: int
    hops: tuple[tuple[str, int], ...]


@dataclasses.dataclass
class ImpactPath:
    """The joined hops of one impact: hop -> time [ns], and which nodes reported."""

    impact_ns: int
    times: dict[str, int]
    nodes: list[str]
    plan_start_ns: int = 0

    @property
    def fell_back(self) -> bool:
        """Say whether the commander fell back to the nominal motion at this impact."""
        return 'fallback' in self.times

    def segments(self) -> list[tuple[str, str, float]]:
        """Return (from, to, seconds) between consecutive hops present, from the impact on."""
        present = [(IMPACT, self.impact_ns)] + [(h, self.times[h]) for h in HOPS
                                                if h in self.times]
        return [(a, b, (tb - ta) * 1e-9) for (a, ta), (b, tb) in itertools.pairwise(present)]

    def since_impact(self, hop: str) -> float | None:
        """Return the time from the impact to a hop [s], None if the hop is missing."""
        at = self.times.get(hop)
        return None if at is None else (at - self.impact_ns) * 1e-9


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def records_of(messages: Iterable[Any]) -> list[TraceRecord]:
    """Return the records of PathTrace messages (rclpy or rosbags objects alike)."""
    out = []
    for msg in messages:
        if len(msg.hops) != len(msg.times):
            continue  # not written by sbj_ros.trace: no hop can be trusted
        hops = tuple((str(h), _ns(t)) for h, t in zip(msg.hops, msg.times, strict=True))
        out.append(TraceRecord(str(msg.node), _ns(msg.header.stamp), _ns(msg.plan_start),
                               hops))
    return out


def _nearest(keys: Sequence[int], key: int) -> int | None:
    best = min(keys, key=lambda k: abs(k - key), default=None)
    return best if best is not None and abs(best - key) <= JOIN_TOLERANCE_NS else None


def join(records: Iterable[TraceRecord]) -> list[ImpactPath]:
    """Join the records of each impact (plant records through the plan's start), by time."""
    paths: dict[int, ImpactPath] = {}
    plant: list[TraceRecord] = []
    for record in sorted(records, key=lambda r: r.impact_ns):
        if record.impact_ns == 0:
            plant.append(record)
            continue
        key = _nearest(list(paths)[-4:], record.impact_ns)
        if key is None:
            key = record.impact_ns
            paths[key] = ImpactPath(key, {}, [])
        path = paths[key]
        path.nodes.append(record.node)
        for hop, at in record.hops:
            path.times.setdefault(hop, at)
        if record.plan_start_ns:
            path.plan_start_ns = record.plan_start_ns
        if record.node == 'commander':
            path.impact_ns = record.impact_ns  # the schedule's own stamp, not a round trip
    by_plan = {p.plan_start_ns: p for p in paths.values() if p.plan_start_ns}
    starts = sorted(by_plan)
    for record in plant:
        key = _nearest(starts, record.plan_start_ns) if starts else None
        if key is None:
            continue
        path = by_plan[key]
        path.nodes.append(record.node)
        for hop, at in record.hops:
            path.times.setdefault(hop, at)
    return sorted(paths.values(), key=lambda p: p.impact_ns)


def hop_table(paths: Sequence[ImpactPath]) -> dict[str, Any]:
    """Return the hop statistics [s] of joined paths, in path order, and of the whole path.

    `hops`: one row per (from, to) pair that occurs, with count, mean, p50, p99, max;
    `to_plant`: impact -> plan received by the plant; `to_plan`: impact -> plan published;
    `complete`: paths that reached the plant; `fallbacks`: paths that fell back.
    """
    by_pair: dict[tuple[str, str], list[float]] = {}
    for path in paths:
        for a, b, seconds in path.segments():
            by_pair.setdefault((a, b), []).append(seconds)
    order = {h: k for k, h in enumerate((IMPACT, *HOPS))}
    rows = [{'from': a, 'to': b, 'meaning': HOP_MEANINGS.get(b, ''), **percentiles(values)}
            for (a, b), values in sorted(by_pair.items(),
                                         key=lambda kv: (order[kv[0][0]], order[kv[0][1]]))]
    to_plant = [x for p in paths if (x := p.since_impact('plan_received')) is not None]
    to_plan = [x for p in paths if (x := p.since_impact('plan_published')) is not None]
    return {'impacts': len(paths), 'complete': len(to_plant),
            'fallbacks': sum(p.fell_back for p in paths), 'hops': rows,
            'to_plant': percentiles(to_plant), 'to_plan': percentiles(to_plan)}


def hop_table_block(table: dict[str, Any]) -> Table:
    """Return the hop table as a document table (milliseconds), one row a hop, then totals."""
    def ms(x: float | None) -> str:
        # None: the report's JSON form of NaN (no value of that hop)
        return '-' if x is None or x != x else f'{1000.0 * x:.2f}'

    rows: list[tuple[Text, ...]] = [
        (f'{row["from"]} -> {row["to"]}', row['meaning'], str(row['count']), ms(row['p50']),
         ms(row['p99']), ms(row['max'])) for row in table['hops']]
    for key, label in (('to_plan', 'impact -> plan published'),
                       ('to_plant', 'impact -> plan received by the plant')):
        s = table[key]
        rows.append((Strong(label), 'total', str(s['count']), ms(s['p50']), ms(s['p99']),
                     ms(s['max'])))
    return Table(('hop', 'what', 'n', 'p50 [ms]', 'p99 [ms]', 'max [ms]'), tuple(rows),
                 name='hops')


def render_hop_table(table: dict[str, Any]) -> list[str]:
    """Return the hop table as markdown lines (milliseconds)."""
    return table_markdown(hop_table_block(table))
