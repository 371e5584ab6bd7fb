"""Benchmark the plant: microseconds per physics step of Plant.advance over a juggling minute.

Run: python sbj_ws/src/sbj_sim/benchmarks/bench_plant.py [--duration 60] [--repeats 3]
     [--chunks 10,50,100,250,1000]

The paddle follows the nominal juggling motion at 20 deg (sbj_model.nominal_trajectory's
paddle_reference, every half-swing repeated), the pendulum starts at s_i,l^-, tau before the
first nominal impact, and swings freely under it; with the ball, one is launched onto its
nominal orbit for that impact. Sensors at 1 kHz (2^16 counts/rev, 1 um). Each configuration is
a fresh plant (construction and JIT compilation not timed); the figure is the median over the
repeats of the wall time of the advance() calls divided by the steps. "one call" advances over
the whole duration at once; "controller" calls advance() to 5 ms after every nominal impact,
as the closed loop does. The phase columns split the time as the plant's timings() do.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import math
import statistics
import sys
import time

import numpy as np
from sbj_model import NominalTrajectory, load_params, mirror_state, nominal_trajectory
from sbj_sim.plant import Plant, PlantConfig, nominal_paddle_trajectory

PHASES = ('setpoints', 'integrator', 'ball', 'sensors')


def _plant(nominal: NominalTrajectory, duration: float, *, chunk: int, jit: bool,
           ball: bool) -> Plant:
    params = load_params()
    constants = nominal.constants
    half_swings = math.ceil((duration + params.tau) / constants.flight_time) + 1
    plant = Plant(params, PlantConfig(chunk_steps=chunk, jit=jit),
                  initial_state=mirror_state(constants.state_before_right_strike),
                  t0=-params.tau)
    plant.command(nominal_paddle_trajectory(nominal, 0.0, half_swings))
    if ball:
        plant.launch_ball(0.0, 1, constants.amplitude)
    return plant


def _run(nominal: NominalTrajectory, duration: float, *, chunk: int, jit: bool, ball: bool,
         pattern: str) -> tuple[float, dict[str, float], int, int]:
    plant = _plant(nominal, duration, chunk=chunk, jit=jit, ball=ball)
    t_end = duration - load_params().tau
    if pattern == 'one call':
        stops = [t_end]
    else:
        t_flight = nominal.constants.flight_time
        stops = [k * t_flight + 0.005 for k in range(int(t_end / t_flight) + 1)] + [t_end]
    started = time.perf_counter()
    for stop in stops:
        plant.advance(stop)
    elapsed = time.perf_counter() - started
    steps = plant.step_index
    summary = plant.summary()
    phases = {name: 1e6 * value / steps for name, value in plant.timings().items()}
    return 1e6 * elapsed / steps, phases, summary.ball_impacts, summary.clamps['clamped']


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table of us per step for every configuration."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=60.0, help='simulated time [s]')
    parser.add_argument('--repeats', type=int, default=3, help='runs per configuration')
    parser.add_argument('--chunks', default='10,50,100,250,1000',
                        help='chunk_steps values, comma separated')
    args = parser.parse_args(argv)
    chunks = [int(text) for text in args.chunks.split(',')]
    nominal = nominal_trajectory(load_params(), math.radians(20.0))
    print('| pattern | jit | ball | chunk | us/step | x real time | setpoints | integrator | '
          'ball | sensors | impacts | clamped |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|')
    rows = [('one call', jit, ball, chunk) for jit in (False, True) for ball in (False, True)
            for chunk in chunks]
    rows += [('controller', jit, True, 250) for jit in (False, True)]
    for pattern, jit, ball, chunk in rows:
        runs = [_run(nominal, args.duration, chunk=chunk, jit=jit, ball=ball, pattern=pattern)
                for _ in range(args.repeats)]
        order = np.argsort([r[0] for r in runs])
        median = runs[int(order[len(runs) // 2])]
        us = statistics.median(r[0] for r in runs)
        phases = ' | '.join(f'{median[1][name]:.2f}' for name in PHASES)
        print(f'| {pattern} | {"yes" if jit else "no"} | {"yes" if ball else "no"} | {chunk} | '
              f'{us:.2f} | {1e3 / us:.0f} | {phases} | {median[2]} | {median[3]} |',
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
