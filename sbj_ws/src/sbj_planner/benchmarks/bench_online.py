"""Benchmark online re-planning of (27): answer times, and the offline closed loop against tables.

Run (repository root, after `source sbj_ws/setup.bash`):
    python sbj_ws/src/sbj_planner/benchmarks/bench_online.py [--repeats 3] [--samples 200]
        [--intervals 60] [--loop-duration 60] [--hogs 0] [--skip-timing] [--skip-loop]

Timing: an OnlinePlanner (fatrop, jit, budget 25 ms), prewarmed, answers four sequences of
mirrored deviations at 20 deg, each request with the table's interpolated entry as
`OnlineSource` callers pass it: the deviations measured at every impact of a 60 s closed loop
(tables, nearest, mismatched robot, encoder noise), the 30 impacts after the V.C push in a
closed loop answered online, `--samples` drawn uniformly within +-1 deg x +-10 deg/s (seeded),
and the push of Section V.C (3.9 deg, -53.5 deg/s) alone, twenty times. The time is that of
the whole answer (strike integration, solve, checks), `SolveStats.elapsed_s`. Then the same
deviations from other starting points, and the uniform set by the SX build without jit and by
ipopt (with a 1 s budget, so that their iteration cap does not cut them; the 'over 25 ms'
column counts what would have missed).

Loop: `evaluate_in_loop` runs sbj_sim.closed_loop.run unchanged, with a TableSet whose tables
ask the online planner first and use their own interpolated entry when it returns None; the
solves take real wall time while simulated time stands still, so the deadline misses are
counted as they would happen. Scenarios: tracking at 20 deg with the ball, with and without a
mismatched robot, and the V.C push without a ball.

`--hogs K` runs K busy-looping processes of its own throughout (stopped at the end), to measure
the planner on a machine whose cores are taken; the 'other processes' column says how much
CPU the rest of the machine used meanwhile.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import dataclasses
import math
import multiprocessing
import os
import sys
import time
from typing import Any

import numpy as np
from sbj_model import ModelParams, load_params, scaled
from sbj_planner.deviation import LEFT, RIGHT
from sbj_planner.online import (
    NEAR_PLUGIN_OPTIONS,
    OnlinePlanner,
    OnlineResult,
    Outcome,
    SolveStats,
    TimingSummary,
)
from sbj_planner.table_store import AmplitudeTable, TableEntry, mirror_states
from sbj_sim.closed_loop import LoopConfig, LoopResult, Push, TableSet, run
from sbj_sim.simulate import load_tables

AMPLITUDE_DEG = 20.0
PUSH_VC = (math.radians(3.9), math.radians(-53.5))
#: The mismatched robot of sbj_sim's closed-loop tests.
MISMATCH = {'m1': 1.05, 'm2': 0.95, 'm3': 1.05, 'c_d': 0.95}
#: Impacts before this index are the start-up (approach, ball drop): left out of the statistics.
SETTLED_FROM = 4

Deviations = Sequence[tuple[int, float, float]]
Guess = Callable[[int, float, float], TableEntry | None]


def _hog() -> None:
    """Spin until terminated."""
    while True:
        pass


def load() -> str:
    """Return the 1, 5 and 15 minute load averages as text."""
    return ', '.join(f'{v:.2f}' for v in os.getloadavg())


class OtherCpu:
    """Measure the CPU the other processes used while a block ran [cores], from /proc/stat."""

    def __enter__(self) -> OtherCpu:
        self.cores = math.nan
        self._start = (self._busy(), time.process_time(), time.perf_counter())
        return self

    def __exit__(self, *_: object) -> None:
        busy, own, wall = self._busy(), time.process_time(), time.perf_counter()
        b0, o0, w0 = self._start
        if math.isfinite(busy) and wall > w0:
            self.cores = max(0.0, ((busy - b0) - (own - o0)) / (wall - w0))

    @staticmethod
    def _busy() -> float:
        """Return the CPU time all processes have used since boot [s] (nan without /proc)."""
        try:
            with open('/proc/stat') as f:
                fields = [int(v) for v in f.readline().split()[1:]]
        except (OSError, ValueError):
            return math.nan
        # user nice system idle iowait irq softirq steal: everything but idle and iowait.
        return (sum(fields[:8]) - fields[3] - fields[4]) / os.sysconf('SC_CLK_TCK')


# --- the closed loop with online answers --------------------------------------------------


class _OnlineTable:
    """One amplitude's table whose `select` asks the online planner first."""

    def __init__(self, table: AmplitudeTable, planner: OnlinePlanner,
                 results: list[OnlineResult]) -> None:
        self._table = table
        self._planner = planner
        self._results = results

    def select(self, delta_phi: float, delta_phi_dot: float, side: int,
               interpolate: bool = False) -> TableEntry:
        """Return the online entry, or the table's when the online one is None."""
        table_entry = self._table.select(delta_phi, delta_phi_dot, side, interpolate=True)
        result = self._planner.plan(self._table.amplitude, side, delta_phi, delta_phi_dot,
                                    guess_entry=table_entry)
        self._results.append(result)
        if result.entry is not None:
            return result.entry
        if interpolate:
            return table_entry
        return self._table.select(delta_phi, delta_phi_dot, side)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._table, name)


class OnlineTableSet(TableSet):
    """A TableSet for closed_loop.run whose selections are answered online where in time."""

    def __init__(self, tables: TableSet, planner: OnlinePlanner) -> None:
        super().__init__({a: tables.table(a) for a in tables.ladder.amplitudes})
        self.planner = planner
        self.results: list[OnlineResult] = []

    def table(self, amplitude: float) -> AmplitudeTable:
        """Return the amplitude's table behind the online planner."""
        return _OnlineTable(super().table(amplitude), self.planner,  # type: ignore[return-value]
                            self.results)


@dataclasses.dataclass(frozen=True)
class LoopFigures:
    """The figures of one closed-loop run, the settled impacts only."""

    impacts: int
    dphi_mean_deg: float
    dphi_std_deg: float
    dphid_mean_deg_s: float
    dphid_std_deg_s: float
    drops: int | None
    recovery: list[int | None]
    online_answers: int
    online_fallbacks: int
    online_p99_ms: float
    paddle_clamps: dict[str, int]


def figures(result: LoopResult, online: Sequence[OnlineResult]) -> LoopFigures:
    """Summarise a run: mean and std over the impacts from SETTLED_FROM on."""
    settled = [r for r in result.records if r.index >= SETTLED_FROM]
    dphi = np.degrees([r.delta_phi for r in settled])
    dphid = np.degrees([r.delta_phi_dot for r in settled])
    answered = sum(r.entry is not None for r in online)
    p99 = (TimingSummary.of([r.stats for r in online]).p99_s * 1e3) if online else math.nan
    return LoopFigures(
        impacts=len(settled), dphi_mean_deg=float(np.mean(dphi)),
        dphi_std_deg=float(np.std(dphi)), dphid_mean_deg_s=float(np.mean(dphid)),
        dphid_std_deg_s=float(np.std(dphid)), drops=result.summary['drops'],
        recovery=list(result.summary['recovery_half_swings']), online_answers=answered,
        online_fallbacks=len(online) - answered, online_p99_ms=p99,
        paddle_clamps=dict(result.summary['paddle_clamps']))


def evaluate_in_loop(planning: ModelParams, plant_params: ModelParams, tables: TableSet,
                     config: LoopConfig, planner: OnlinePlanner | None = None
                     ) -> tuple[LoopResult, list[OnlineResult]]:
    """Run closed_loop.run; with a planner, online answers, config.feedback as the fallback."""
    if planner is None:
        return run(planning, plant_params, tables, config), []
    online = OnlineTableSet(tables, planner)
    return run(planning, plant_params, online, config), online.results


# --- timing -------------------------------------------------------------------------------


def closed_loop_deviations(params: ModelParams, tables: TableSet
                           ) -> list[tuple[int, float, float]]:
    """Return (side, delta_phi, delta_phi_dot) at every impact of a 60 s table-driven run."""
    result = run(params, scaled(params, **MISMATCH), tables,
                 LoopConfig(amplitude_deg=AMPLITUDE_DEG, duration_s=60.0,
                            encoder_noise_deg=0.01, seed=1))
    return [(r.side, r.delta_phi, r.delta_phi_dot) for r in result.records]


def uniform_deviations(samples: int, seed: int) -> list[tuple[int, float, float]]:
    """Return deviations drawn uniformly in +-1 deg x +-10 deg/s, sides alternating."""
    rng = np.random.default_rng(seed)
    dphi = np.radians(rng.uniform(-1.0, 1.0, samples))
    dphid = np.radians(rng.uniform(-10.0, 10.0, samples))
    return [(LEFT if k % 2 == 0 else RIGHT, float(a), float(b))
            for k, (a, b) in enumerate(zip(dphi, dphid, strict=True))]


def answer_all(planner: OnlinePlanner, deviations: Deviations, guess: Guess | None = None
               ) -> list[SolveStats]:
    """Answer every deviation in order at the planner's amplitude; return the stats.

    guess gives the table entry passed with each request, as OnlineSource callers do.
    """
    amplitude = planner.amplitudes[0]
    return [planner.plan(amplitude, side, dphi, dphid, record=False,
                         guess_entry=None if guess is None else guess(side, dphi, dphid)).stats
            for side, dphi, dphid in deviations]


def answer_direct(planner: OnlinePlanner, deviations: Deviations, *, warm: bool = False,
                  plugin_options: dict[str, float] | None = None) -> list[SolveStats]:
    """Answer in order with TransitionProblem.solve directly, no iteration cap.

    warm: each solve warm-started (primal and dual, sbj_model's warm-start options) from the
    previous one; else from the default first guess with plugin_options. The time is the
    solver's and the strike integration's.
    """
    amplitude = planner.amplitudes[0]
    problem = planner.problem(amplitude)
    previous = problem.solve(problem.constants.state_after_left_strike)
    out = []
    for side, dphi, dphid in deviations:
        started = time.perf_counter()
        start = planner.start_state(amplitude, dphi, dphid)
        solution = (problem.solve(start, warm_start=previous.warm_start) if warm
                    else problem.solve(start, plugin_options=plugin_options))
        elapsed = time.perf_counter() - started
        if solution.success:
            previous = solution
        outcome = (Outcome.FAILED if not solution.success else Outcome.DEADLINE_MISSED
                   if elapsed > planner.budget_s else Outcome.SOLVED)
        out.append(SolveStats(
            amplitude=amplitude, side=side, delta_phi=dphi, delta_phi_dot=dphid,
            outcome=outcome, elapsed_s=elapsed, solver_s=solution.solve_time_s,
            iterations=solution.iterations, iteration_cap=-1,
            solver_status=solution.status.value, cost=solution.cost,
            final_error=solution.final_error, guess='warm' if warm else 'default'))
    return out


def push_recovery_deviations(params: ModelParams, tables: TableSet
                             ) -> list[tuple[int, float, float]]:
    """Return the deviations of the 30 impacts from the V.C push on, answered online."""
    planner = OnlinePlanner(params, [math.radians(AMPLITUDE_DEG)], budget_s=1.0)
    planner.prewarm(((0.0, 0.0),))
    result, _ = evaluate_in_loop(params, params, tables, LoopConfig(
        duration_s=40.0, ball=False, pushes=(Push(5.0, *PUSH_VC),), feedback='interpolated'),
        planner)
    t_push = result.summary['push_times'][0]
    return [(r.side, r.delta_phi, r.delta_phi_dot) for r in result.records
            if r.time > t_push][:30]


def timed(name: str, answer: Callable[[], list[SolveStats]], budget_s: float
          ) -> tuple[str, list[SolveStats]]:
    """Answer a sequence; return its markdown row [ms] and the stats."""
    with OtherCpu() as other:
        stats = answer()
    return timing_row(name, stats, budget_s, other.cores), stats


def timing_row(name: str, stats: Sequence[SolveStats], budget_s: float,
               other_cores: float = math.nan) -> str:
    """Return one markdown row of a timing table [ms]."""
    s = TimingSummary.of(stats)
    over = sum(st.elapsed_s > budget_s for st in stats)
    return (f'| {name} | {s.count} | {1e3 * s.p50_s:.1f} | {1e3 * s.p90_s:.1f} | '
            f'{1e3 * s.p99_s:.1f} | {1e3 * s.max_s:.1f} | {over} | {s.deadline_missed} | '
            f'{s.failed} | {s.median_iterations:.0f} / {s.max_iterations} | '
            f'{other_cores:.2f} |')


HEADER = ('| sequence | solves | p50 | p90 | p99 | max | over 25 ms | missed | failed | '
          'iterations median / max | other processes [cores] |\n'
          '|---|---|---|---|---|---|---|---|---|---|---|')


def timing(params: ModelParams, tables: TableSet, repeats: int, samples: int,
           intervals: Sequence[int]) -> None:
    """Print the answer-time tables."""
    amplitude = math.radians(AMPLITUDE_DEG)
    table = tables.table(amplitude)

    def interpolated(side: int, dphi: float, dphid: float) -> TableEntry:
        return table.select(dphi, dphid, side, interpolate=True)

    def nearest(side: int, dphi: float, dphid: float) -> TableEntry:
        return table.select(dphi, dphid, side)

    print(f'load before: {load()}')
    planners = {}
    for n in intervals:
        started = time.perf_counter()
        planners[n] = OnlinePlanner(params, [amplitude], n_intervals=n)
        planners[n].prewarm()
        print(f'N = {n}: prewarm, jit build included, {time.perf_counter() - started:.1f} s')
    planner = planners[intervals[0]]
    budget = planner.budget_s
    n = planner.n_intervals
    # Without chaining, so that each push is solved as after steady juggling.
    unchained = OnlinePlanner(params, [amplitude], n_intervals=n, chain=False)
    unchained.prewarm(((0.0, 0.0),))
    sequences = [('closed-loop deviations', closed_loop_deviations(params, tables)),
                 ('recovery from the V.C push', push_recovery_deviations(params, tables)),
                 ('uniform +-1 deg, +-10 deg/s', uniform_deviations(samples, seed=7))]
    pushes = [(LEFT if k % 2 == 0 else RIGHT, *PUSH_VC) for k in range(20)]
    for repeat in range(1, repeats + 1):
        for size, each in planners.items():
            print(f'\nrun {repeat}, N = {size} (load {load()}), times in ms:\n{HEADER}')
            everything: list[SolveStats] = []
            with OtherCpu() as other:
                for name, devs in sequences:
                    row, stats = timed(name, lambda d=devs, p=each: answer_all(
                        p, d, interpolated), each.budget_s)
                    everything += stats
                    print(row)
                alone = OnlinePlanner(params, [amplitude], n_intervals=size, chain=False)
                alone.iteration_s = each.iteration_s
                row, stats = timed('V.C push alone (no previous answer)',
                                   lambda p=alone: answer_all(p, pushes, interpolated),
                                   each.budget_s)
                everything += stats
                print(row)
            print(timing_row('all of the above', everything, each.budget_s, other.cores))
    for name, devs in sequences[:3]:
        print(f'\nstarting points, {name}, N = {n} (load {load()}), times in ms:\n{HEADER}')
        rows: list[tuple[str, OnlinePlanner, Guess | None]] = [
            ('the planner: table entry on the grid, else the last answer if close, else '
             'default', planner, interpolated),
            ('table entry, interpolated, only', unchained, interpolated),
            ('table entry, nearest, only', unchained, nearest),
            ('last answer if close, else default', planner, None),
            ('default first guess only', unchained, None)]
        for label, who, guess in rows:
            print(timed(label, lambda w=who, d=devs, g=guess: answer_all(w, d, g), budget)[0])
        print(timed('previous solution, primal and dual, warm-start options, no cap',
                    lambda d=devs: answer_direct(unchained, d, warm=True), budget)[0])
    # Up to 60 iterations and 1 s, to see how many each starting point needs.
    probe = OnlinePlanner(params, [amplitude], n_intervals=n, chain=False, max_iter=60,
                          budget_s=1.0)
    probe.prewarm(((0.0, 0.0),))
    print(f'\nstarting points, V.C push alone, up to 60 iterations, N = {n} (load {load()}), '
          f'times in ms:\n{HEADER}')
    nominal = probe.plan(amplitude, LEFT, 0.0, 0.0).entry
    if nominal is None:
        raise RuntimeError('the nominal deviation was not answered in time; rerun')
    guesses: list[tuple[str, Guess | None]] = [
        ('default first guess (the planner)', None),
        ('the clamped table entry, used anyway', lambda side, a, b: dataclasses.replace(
            table.select(a, b, side), clamped=False)),
        ('the answer to the nominal deviation', lambda side, a, b: dataclasses.replace(
            nominal, states=mirror_states(nominal.states, side)))]
    for label, guess in guesses:
        print(timed(label, lambda g=guess: answer_all(probe, pushes, g), budget)[0])
    print(timed('default first guess, mu_init 0.1 (NEAR_PLUGIN_OPTIONS)', lambda: answer_direct(
        probe, pushes, plugin_options=NEAR_PLUGIN_OPTIONS), budget)[0])
    uniform = sequences[2][1]
    print(f'\nbuilds, uniform set, N = {n} (load {load()}), times in ms:\n{HEADER}')
    # A budget of 1 s: the iteration cap must not cut these; 'over 25 ms' counts the misses.
    for label, other in (('fatrop, SX without jit', OnlinePlanner(
            params, [amplitude], n_intervals=n, jit=False, budget_s=1.0)),
                         ('ipopt, jit', OnlinePlanner(params, [amplitude], solver='ipopt',
                                                      n_intervals=n, budget_s=1.0))):
        other.prewarm(((0.0, 0.0),))
        print(timed(label, lambda o=other: answer_all(o, uniform, interpolated), budget)[0])
    print(f'load after: {load()}')


# --- the closed-loop comparison -----------------------------------------------------------


def loop_comparison(params: ModelParams, tables: TableSet, duration_s: float,
                    intervals: Sequence[int]) -> None:
    """Print the closed-loop tables: tracking and push recovery by feedback."""
    amplitude = math.radians(AMPLITUDE_DEG)
    planners = {f'online N={n}': OnlinePlanner(params, [amplitude], n_intervals=n)
                for n in intervals}
    for planner in planners.values():
        planner.prewarm()
    push = (Push(5.0, *PUSH_VC),)
    scenarios = [
        ('tracking, same robot, noise 0.01 deg, ball', params,
         LoopConfig(duration_s=duration_s, encoder_noise_deg=0.01, seed=3)),
        ('tracking, mismatched robot, noise 0.01 deg, ball', scaled(params, **MISMATCH),
         LoopConfig(duration_s=duration_s, encoder_noise_deg=0.01, seed=3)),
        ('V.C push at 5 s, same robot, no ball', params,
         LoopConfig(duration_s=40.0, ball=False, pushes=push)),
        ('V.C push at 5 s, mismatched robot, no ball', scaled(params, **MISMATCH),
         LoopConfig(duration_s=40.0, ball=False, pushes=push)),
    ]
    print(f'load before: {load()}')
    print('| scenario | feedback | impacts | dphi mean / std [deg] | dphid mean / std [deg/s] '
          '| drops | recovery [half-swings] | online answers / fallbacks | online p99 [ms] | '
          'paddle clamps (pos, vel, acc) | other processes [cores] |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for name, plant_params, config in scenarios:
        for feedback in ('nearest', 'interpolated', *planners):
            fallback = 'nearest' if feedback == 'nearest' else 'interpolated'
            with OtherCpu() as other:
                result, online = evaluate_in_loop(
                    params, plant_params, tables, dataclasses.replace(config, feedback=fallback),
                    planners.get(feedback))
            f = figures(result, online)
            clamps = f.paddle_clamps
            online_text = f'{f.online_answers} / {f.online_fallbacks}' if online else '-'
            p99 = f'{f.online_p99_ms:.1f}' if online else '-'
            print(f'| {name} | {feedback} | {f.impacts} | {f.dphi_mean_deg:+.3f} / '
                  f'{f.dphi_std_deg:.3f} | {f.dphid_mean_deg_s:+.2f} / {f.dphid_std_deg_s:.2f} '
                  f'| {f.drops if f.drops is not None else "-"} | '
                  f'{", ".join(str(r) for r in f.recovery) or "-"} | {online_text} | {p99} | '
                  f'{clamps.get("position", 0)}, {clamps.get("velocity", 0)}, '
                  f'{clamps.get("acceleration", 0)} | {other.cores:.2f} |', flush=True)
    print(f'load after: {load()}')


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print markdown tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=3, help='timing runs')
    parser.add_argument('--samples', type=int, default=200, help='uniform deviations')
    parser.add_argument('--intervals', default='60',
                        help='N of the online problem, comma separated')
    parser.add_argument('--loop-duration', type=float, default=60.0,
                        help='tracking runs, simulated seconds')
    parser.add_argument('--hogs', type=int, default=0,
                        help='busy-looping processes to compete with')
    parser.add_argument('--skip-timing', action='store_true')
    parser.add_argument('--skip-loop', action='store_true')
    args = parser.parse_args(argv)
    intervals = [int(text) for text in args.intervals.split(',')]
    params = load_params()
    tables = load_tables(params, [AMPLITUDE_DEG], None, quiet=True)
    print(f'date: {time.strftime("%a %b %d %H:%M:%S UTC %Y", time.gmtime())}, '
          f'nproc {os.cpu_count()}, load {load()}, hogs {args.hogs}')
    hogs = [multiprocessing.Process(target=_hog, daemon=True) for _ in range(args.hogs)]
    for hog in hogs:
        hog.start()
    try:
        if not args.skip_timing:
            timing(params, tables, args.repeats, args.samples, intervals)
        if not args.skip_loop:
            print()
            loop_comparison(params, tables, args.loop_duration, intervals)
    finally:
        for hog in hogs:
            hog.terminate()
            hog.join()
    return 0


if __name__ == '__main__':
    sys.exit(main())
