"""Compare the paddle swing-up strategies on the simulated plant, and hand over to juggling.

Each case runs `sbj_planner.swing_up.SwingUpController` (planning with the nominal model) on a
`Plant` with a true robot (nominal, or masses and damping off by 5 % either way), from rest at
2 deg to the juggling amplitude, feeding it the measured samples at the publish rate (encoder
counts, optional angle noise) and commanding every plan it returns. With `--juggle N` the run
goes on without stopping: the lead's start-up (`plan_approach` from the hand-over peak) and N
half-swings of table juggling through the graph's supervisor (sbj_sim.closed_loop.OfflineLoop),
a ball dropped in as the simulator does (sbj_sim.drop_in, from the fourth impact).

Usage: python -m sbj_sim.swing_up_study [-o out/swing_up.png] [--juggle 12]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import dataclasses
import json
import math
from pathlib import Path
import sys
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sbj_model import ModelParams, juggling_constants, load_params, scaled
from sbj_model.trajectory import PaddleTrajectory
from sbj_planner import tables as table_files
from sbj_planner.cycle import PaddlePlan
from sbj_planner.deviation import StateSample
from sbj_planner.swing_up import (
    Handover,
    Strategy,
    SwingUpConfig,
    SwingUpController,
    SwingUpError,
)

from sbj_sim.ball import DropEvent, ImpactEvent
from sbj_sim.closed_loop import LoopConfig, LoopError, OfflineLoop, TableSet, make_supervisor
from sbj_sim.plant import (
    LIMIT_REASONS,
    Plant,
    PlantConfig,
    SampleBlock,
    SensorConfig,
    ServoModel,
)

FloatArray = NDArray[np.float64]

_PROG = 'swing_up_study'

#: The true robots: scale factors of the nominal parameters (the task's +-5 % robot).
ROBOTS: dict[str, dict[str, float]] = {
    'nominal': {},
    'plus5': {'m1': 1.05, 'm2': 0.95, 'm3': 1.05, 'c_d': 0.95},
    'minus5': {'m1': 0.95, 'm2': 1.05, 'm3': 0.95, 'c_d': 1.05},
    'plus10': {'m1': 1.10, 'm2': 0.90, 'm3': 1.10, 'c_d': 0.90},
    'minus10': {'m1': 0.90, 'm2': 1.10, 'm3': 0.90, 'c_d': 1.10},
}

#: The goal of the task: 2 -> 20 deg within this long [s].
GOAL_TIME_S = 60.0


@dataclasses.dataclass(frozen=True)
class Case:
    """One run: strategy, true robot (a key of ROBOTS), encoder noise [deg], seed."""

    strategy: str
    robot: str
    noise_deg: float
    seed: int = 0

    def __post_init__(self) -> None:
        Strategy(self.strategy)
        if self.robot not in ROBOTS:
            raise ValueError(f'unknown robot {self.robot!r}; choose from {", ".join(ROBOTS)}')
        if not (math.isfinite(self.noise_deg) and self.noise_deg >= 0.0):
            raise ValueError(f'noise_deg = {self.noise_deg} must be >= 0')


@dataclasses.dataclass(frozen=True)
class StudySettings:
    """What every case shares.

    Attributes:
        start_deg: amplitude released from rest at t = 0 [deg].
        target_deg: the juggling amplitude [deg].
        max_time_s: a case that has not handed over by then fails [s].
        publish_rate_hz: the rate the controller sees samples at (the ROS graph's) [Hz].
        juggle_impacts: table-juggling half-swings after the hand-over (0: none).
        ball: drop a ball in when juggling (from the fourth impact, as sim_node).
        latency_s: from a nominal impact to its new trajectory taking effect [s].
        servo_hz: None follows the limited setpoints exactly; a bandwidth [Hz] puts the
            plant's second-order servo (damping 0.9, no acceleration feedforward, so it lags)
            between them and the slider.
        config: the controller's settings.

    """

    start_deg: float = 2.0
    target_deg: float = 20.0
    max_time_s: float = 90.0
    publish_rate_hz: float = 200.0
    juggle_impacts: int = 0
    ball: bool = True
    latency_s: float = 0.008
    servo_hz: float | None = None
    config: SwingUpConfig = dataclasses.field(default_factory=SwingUpConfig)


@dataclasses.dataclass(frozen=True, eq=False)
class JuggleResult:
    """The half-swings of table juggling after the hand-over.

    Attributes:
        first_impact_time: the first nominal impact [s].
        delta_phi_deg, delta_phi_dot_deg_s: deviation at each nominal impact.
        ball_impacts, ball_drops: ball events while juggling.
        clamps: the plant's clamps while juggling, by reason.

    """

    first_impact_time: float
    delta_phi_deg: FloatArray
    delta_phi_dot_deg_s: FloatArray
    ball_impacts: int
    ball_drops: int
    clamps: dict[str, int]


@dataclasses.dataclass(frozen=True, eq=False)
class CaseResult:
    """What one case did (SI units unless a name says deg).

    Attributes:
        case: the case.
        success: handed over within GOAL_TIME_S, at a true peak inside the tolerance, with no
            position or velocity clamp.
        swing_up_time_s: from the release to the hand-over peak (None: not reached).
        handover_measured_deg, handover_true_deg: amplitude at the hand-over peak, as the
            controller measured it and as it was.
        half_swings: peaks measured by the controller.
        final_half_swings: half-swings planned to end at the hand-over (1: the first hit).
        growth_per_half_swing: mean amplitude ratio of successive true peaks between 3 and
            15 deg (NaN without two such peaks).
        max_abs_u: largest |step acceleration| the plant's limiter emitted [m/s^2].
        z_min, z_max: paddle range [m]; travel: paddle path length [m].
        clamps: the plant's clamps during the swing-up, by reason.
        servo_clamps: the servo limiter's clamps during the swing-up (empty without a servo).
        ocp_solves, ocp_failures, planning_time_s: the controller's effort.
        wall_s: wall time of the swing-up run.
        peak_t, peak_deg: true peaks (time [s], |phi| [deg]).
        t, phi_deg, z_p: true trajectory samples every 10 ms (for plots).
        juggling: the juggling after the hand-over, if run.

    """

    case: Case
    success: bool
    swing_up_time_s: float | None
    handover_measured_deg: float | None
    handover_true_deg: float | None
    half_swings: int
    final_half_swings: int
    growth_per_half_swing: float
    max_abs_u: float
    z_min: float
    z_max: float
    travel: float
    clamps: dict[str, int]
    servo_clamps: dict[str, int]
    ocp_solves: int
    ocp_failures: int
    planning_time_s: float
    wall_s: float
    peak_t: FloatArray
    peak_deg: FloatArray
    t: FloatArray
    phi_deg: FloatArray
    z_p: FloatArray
    juggling: JuggleResult | None

    def as_dict(self) -> dict[str, Any]:
        """Return the scalar results as JSON-ready values."""
        out: dict[str, Any] = {
            'strategy': self.case.strategy, 'robot': self.case.robot,
            'noise_deg': self.case.noise_deg, 'seed': self.case.seed,
            'success': self.success, 'swing_up_time_s': self.swing_up_time_s,
            'handover_measured_deg': self.handover_measured_deg,
            'handover_true_deg': self.handover_true_deg, 'half_swings': self.half_swings,
            'final_half_swings': self.final_half_swings,
            'growth_per_half_swing': (None if math.isnan(self.growth_per_half_swing)
                                      else self.growth_per_half_swing),
            'max_abs_u': self.max_abs_u, 'z_min': self.z_min, 'z_max': self.z_max,
            'travel_m': self.travel, 'clamps': self.clamps,
            'servo_clamps': self.servo_clamps, 'ocp_solves': self.ocp_solves,
            'ocp_failures': self.ocp_failures, 'planning_time_s': self.planning_time_s,
            'wall_s': self.wall_s}
        if self.juggling is not None:
            j = self.juggling
            out['juggling'] = {
                'impacts': int(j.delta_phi_deg.size),
                'max_abs_delta_phi_deg_after_2': _max_abs(j.delta_phi_deg[2:]),
                'max_abs_delta_phi_dot_deg_s_after_2': _max_abs(j.delta_phi_dot_deg_s[2:]),
                'delta_phi_deg': j.delta_phi_deg.round(4).tolist(),
                'delta_phi_dot_deg_s': j.delta_phi_dot_deg_s.round(4).tolist(),
                'ball_impacts': j.ball_impacts, 'ball_drops': j.ball_drops,
                'clamps': j.clamps}
        return out


def _max_abs(values: FloatArray) -> float:
    return float(np.max(np.abs(values))) if values.size else math.nan


def robot_params(nominal: ModelParams, robot: str) -> ModelParams:
    """Return the true robot's parameters (a key of ROBOTS)."""
    return scaled(nominal, **ROBOTS[robot]) if ROBOTS[robot] else nominal


def _command(plant: Plant, plan: PaddlePlan) -> None:
    plant.command(PaddleTrajectory(plan.start, plan.t - plan.start, plan.z, plan.z_dot))


def _clamps_between(before: dict[str, int], after: dict[str, int]) -> dict[str, int]:
    return {str(r.name).lower(): after[str(r.name).lower()] - before[str(r.name).lower()]
            for r in LIMIT_REASONS}


class _Recorder:
    """Collects the plant's blocks and feeds the measured samples at the publish rate."""

    def __init__(self, decimation: int) -> None:
        self.decimation = decimation
        self.count = 0
        self.blocks: list[SampleBlock] = []

    def samples(self, block: SampleBlock) -> list[tuple[StateSample, float]]:
        """Keep the block; return its samples the controller sees, with the paddle reading."""
        self.blocks.append(block)
        m = block.measurements
        out = []
        for i in range(len(m)):
            if self.count % self.decimation == 0:
                out.append((StateSample(float(m.t[i]), float(m.phi[i]), float(m.phi_dot[i])),
                            float(m.z_p[i])))
            self.count += 1
        return out

    def joined(self) -> SampleBlock:
        """Return every block so far as one."""
        return SampleBlock.concatenate(self.blocks)


def _true_peaks(t: FloatArray, states: FloatArray) -> tuple[FloatArray, FloatArray]:
    rate = states[:, 1]
    turn = np.flatnonzero((rate[:-1] != 0.0) & (np.sign(rate[1:]) != np.sign(rate[:-1])))
    w = rate[turn] / (rate[turn] - rate[turn + 1])
    t_peak = t[turn] + w * (t[turn + 1] - t[turn])
    phi = states[turn, 0] + w * (states[turn + 1, 0] - states[turn, 0])
    return t_peak, np.degrees(np.abs(phi))


def _with_release(t0: float, start_deg: float, peak_t: FloatArray, peak_deg: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
    """Return the peaks with the release from rest (a peak the sign test cannot see)."""
    return np.concatenate([[t0], peak_t]), np.concatenate([[start_deg], peak_deg])


def _growth(peak_deg: FloatArray) -> float:
    inside = peak_deg[(peak_deg > 3.0) & (peak_deg < 15.0)]
    if inside.size < 2:
        return math.nan
    return float(np.exp(np.mean(np.diff(np.log(inside)))))


def run_case(planning: ModelParams, case: Case, settings: StudySettings,
             tables: TableSet | None = None) -> CaseResult:
    """Swing up one true robot with one strategy (then juggle, if asked) and measure it."""
    true = robot_params(planning, case.robot)
    target = math.radians(settings.target_deg)
    controller = SwingUpController(planning, target, case.strategy, settings.config)
    servo = (None if settings.servo_hz is None
             else ServoModel(bandwidth_hz=settings.servo_hz, feedforward=False))
    plant_config = PlantConfig(seed=case.seed, servo=servo,
                               sensors=SensorConfig(angle_noise_deg=case.noise_deg))
    plant = Plant(true, plant_config,
                  initial_state=[math.radians(settings.start_deg), 0.0, controller.z_hold, 0.0])
    decimation = max(1, round(plant_config.physics_rate_hz / settings.publish_rate_hz))
    period = decimation / plant_config.physics_rate_hz
    recorder = _Recorder(decimation)
    started = time.perf_counter()
    _command(plant, controller.start(plant.t, controller.z_hold))
    while not controller.done and plant.t < settings.max_time_s:
        for sample, z_p in recorder.samples(plant.advance(plant.t + period)):
            plan = controller.update(sample, z_p)
            if plan is not None:
                _command(plant, plan)
    wall = time.perf_counter() - started
    summary = plant.summary()
    clamps_swing_up = {str(r.name).lower(): summary.clamps[str(r.name).lower()]
                       for r in LIMIT_REASONS}
    servo_clamps = ({str(r.name).lower(): summary.servo_clamps[str(r.name).lower()]
                     for r in LIMIT_REASONS} if summary.servo_clamps else {})
    swing_up = recorder.joined()
    peak_t, peak_deg = _with_release(0.0, settings.start_deg,
                                     *_true_peaks(swing_up.t, swing_up.states))
    handover = controller.handover
    handover_true = None
    if handover is not None and peak_t.size:
        handover_true = float(peak_deg[np.argmin(np.abs(peak_t - handover.peak.t))])
    juggling = None
    if handover is not None and settings.juggle_impacts > 0:
        if tables is None:
            raise ValueError('juggling after the hand-over needs the tables')
        juggling = _juggle(plant, planning, tables, handover, settings, recorder)
    everything = recorder.joined()
    every = max(1, round(0.01 * plant_config.physics_rate_hz))
    z = swing_up.states[:, 2]
    time_s = controller.finished_at
    cfg = settings.config
    in_band = handover_true is not None and (
        settings.target_deg - math.degrees(cfg.tolerance_below) - 1e-9 <= handover_true
        <= settings.target_deg + math.degrees(cfg.tolerance_above) + 1e-9)
    stats = controller.stats
    success = bool(time_s is not None and time_s <= GOAL_TIME_S and in_band
                   and clamps_swing_up['position'] == 0 and clamps_swing_up['velocity'] == 0)
    return CaseResult(
        case=case, success=success, swing_up_time_s=time_s,
        handover_measured_deg=None if handover is None else math.degrees(handover.amplitude),
        handover_true_deg=handover_true, half_swings=stats.peaks,
        final_half_swings=stats.final_plans,
        growth_per_half_swing=_growth(peak_deg),
        max_abs_u=float(np.max(np.abs(swing_up.setpoints[:, 2]))) if z.size else 0.0,
        z_min=float(z.min()), z_max=float(z.max()),
        travel=float(np.sum(np.abs(np.diff(z)))), clamps=clamps_swing_up,
        servo_clamps=servo_clamps,
        ocp_solves=stats.ocp_solves, ocp_failures=stats.ocp_failures,
        planning_time_s=stats.planning_time_s, wall_s=wall, peak_t=peak_t, peak_deg=peak_deg,
        t=everything.t[::every].copy(), phi_deg=np.degrees(everything.states[::every, 0]),
        z_p=everything.states[::every, 2].copy(), juggling=juggling)


def _juggle(plant: Plant, planning: ModelParams, tables: TableSet, handover: Handover,
            settings: StudySettings, recorder: _Recorder) -> JuggleResult:
    """Hand over without stopping: the graph's supervisor from the hand-over peak on.

    The offline loop's OfflineLoop and JugglingSupervisor, as `sbj_sim.closed_loop.run`
    drives them after its own swing-up; only the swing-up before it is the study's.
    """
    config = LoopConfig(amplitude_deg=settings.target_deg, ball=settings.ball,
                        latency_s=settings.latency_s, publish_rate_hz=settings.publish_rate_hz)
    clamps_before = plant.summary().clamps
    supervisor = make_supervisor(planning, tables, config)
    loop = OfflineLoop(plant, planning, tables, supervisor, config,
                       on_block=recorder.blocks.append)
    loop.carry_out(supervisor.hand_over(handover, plant.t))
    first = supervisor.first_impact
    if first is None:
        raise LoopError('; '.join(e.text for e in loop.events) or 'no approach planned')
    limit = plant.t + (settings.juggle_impacts + 4) * juggling_constants(
        planning, first.amplitude).flight_time
    while len(loop.planned) < settings.juggle_impacts and plant.t < limit:
        loop.step()
    last = loop.planned[-1][0].request.impact.time if loop.planned else first.time
    while plant.t < last + juggling_constants(planning, first.amplitude).flight_time:
        loop.step()
    records = loop.records(math.inf)[:settings.juggle_impacts]
    return JuggleResult(
        first_impact_time=first.time,
        delta_phi_deg=np.degrees([r.delta_phi for r in records]),
        delta_phi_dot_deg_s=np.degrees([r.delta_phi_dot for r in records]),
        ball_impacts=sum(isinstance(e, ImpactEvent) for e in loop.ball_events),
        ball_drops=sum(isinstance(e, DropEvent) for e in loop.ball_events),
        clamps=_clamps_between(clamps_before, plant.summary().clamps))


def load_tables(planning: ModelParams, amplitude_rad: float,
                progress: Callable[[str], None] | None = None) -> TableSet:
    """Return the table set of one amplitude: the cached table, or a fresh build (~5 s)."""
    table, why = table_files.load_or_none(table_files.default_table_dir(planning), planning,
                                          amplitude_rad)
    if table is None:
        if progress is not None:
            progress(f'building the {math.degrees(amplitude_rad):g} deg table ({why})')
        table = table_files.build(planning, amplitude_rad)
    return TableSet({float(amplitude_rad): table})


def format_table(results: Sequence[CaseResult]) -> str:
    """Return the results as a Markdown table."""
    lines = ['| strategy | robot | noise [deg] | time to target [s] | half-swings (final) | '
             'growth / half-swing | hand-over (true) [deg] | max abs u [m/s^2] | z_p range [m] '
             '| travel [m] | clamps pos/vel/acc | success |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in results:
        time_s = '-' if r.swing_up_time_s is None else f'{r.swing_up_time_s:.2f}'
        hand = '-' if r.handover_true_deg is None else f'{r.handover_true_deg:.3f}'
        c = r.clamps
        lines.append(
            f'| {r.case.strategy} | {r.case.robot} | {r.case.noise_deg:g} | {time_s} | '
            f'{r.half_swings} ({r.final_half_swings}) | {r.growth_per_half_swing:.4f} | '
            f'{hand} | {r.max_abs_u:.2f} | '
            f'{r.z_min:.4f}..{r.z_max:.4f} | {r.travel:.2f} | '
            f'{c["position"]}/{c["velocity"]}/{c["acceleration"]} | '
            f'{"yes" if r.success else "NO"} |')
    return '\n'.join(lines)


def format_juggling(results: Sequence[CaseResult]) -> str:
    """Return the juggling after each hand-over as a Markdown table (empty if none ran)."""
    rows = [r for r in results if r.juggling is not None]
    if not rows:
        return ''
    lines = ['| strategy | robot | noise [deg] | impacts | first two abs dphi [deg] | '
             'max abs dphi after 2 [deg] | max abs dphi_dot after 2 [deg/s] | ball impacts | '
             'drops | clamps pos/vel/acc |', '|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        j = r.juggling
        assert j is not None
        first = ', '.join(f'{abs(x):.3f}' for x in j.delta_phi_deg[:2])
        c = j.clamps
        lines.append(
            f'| {r.case.strategy} | {r.case.robot} | {r.case.noise_deg:g} | '
            f'{j.delta_phi_deg.size} | {first} | {_max_abs(j.delta_phi_deg[2:]):.3f} | '
            f'{_max_abs(j.delta_phi_dot_deg_s[2:]):.3f} | {j.ball_impacts} | {j.ball_drops} | '
            f'{c["position"]}/{c["velocity"]}/{c["acceleration"]} |')
    return '\n'.join(lines)


def plot(results: Sequence[CaseResult], path: Path, settings: StudySettings) -> None:
    """Draw the amplitude (true peaks) against time and one hand-over in detail."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    figure = Figure(figsize=(10.0, 8.0), constrained_layout=True)
    top, bottom = figure.subplots(2, 1)
    colours = {'pumping': 'tab:blue', 'optimal': 'tab:red'}
    styles = {'nominal': '-', 'plus5': '--', 'minus5': ':', 'plus10': '-.', 'minus10': '-.'}
    for r in results:
        label = f'{r.case.strategy}, {r.case.robot}, noise {r.case.noise_deg:g} deg'
        alpha = 1.0 if r.case.noise_deg > 0.0 else 0.45
        top.plot(r.peak_t, r.peak_deg, styles.get(r.case.robot, '-'),
                 color=colours.get(r.case.strategy, 'k'), alpha=alpha, label=label, lw=1.2)
        if r.swing_up_time_s is not None:
            top.plot([r.swing_up_time_s], [r.handover_true_deg], 'o',
                     color=colours.get(r.case.strategy, 'k'), alpha=alpha, ms=4)
    top.axhline(settings.target_deg, color='0.5', lw=0.8)
    top.axvline(GOAL_TIME_S, color='0.5', lw=0.8, ls='--')
    top.set_yscale('log')
    top.set_yticks([2, 3, 5, 10, 20])
    top.set_yticklabels(['2', '3', '5', '10', '20'])
    top.yaxis.set_minor_formatter(NullFormatter())
    top.set_xlabel('time [s]')
    top.set_ylabel('amplitude at each peak [deg]')
    top.set_title('Swing-up with the paddle alone: 2 deg to the juggling amplitude (dots: '
                  'hand-over)')
    top.legend(fontsize=7, ncol=2)
    # The hardest case that juggled: a perturbed robot with noise, if there is one.
    ranked = sorted((r for r in results if r.swing_up_time_s is not None),
                    key=lambda r: (r.juggling is None, r.case.robot == 'nominal',
                                   r.case.noise_deg == 0.0))
    shown = ranked[0] if ranked else None
    if shown is not None and shown.swing_up_time_s is not None:
        t0 = shown.swing_up_time_s
        window = (shown.t > t0 - 4.0) & (shown.t < t0 + 8.0)
        bottom.plot(shown.t[window] - t0, shown.phi_deg[window], color='k', lw=1.0,
                    label='phi [deg]')
        twin = bottom.twinx()
        twin.plot(shown.t[window] - t0, 100.0 * shown.z_p[window], color='tab:green', lw=1.0,
                  label='z_p [cm]')
        twin.set_ylabel('z_p [cm]', color='tab:green')
        bottom.axvline(0.0, color='0.5', lw=0.8)
        if shown.juggling is not None:
            bottom.axvline(shown.juggling.first_impact_time - t0, color='tab:orange', lw=0.8,
                           ls='--', label='first strike')
        bottom.set_xlabel('time from the hand-over peak [s]')
        bottom.set_ylabel('phi [deg]')
        bottom.set_title(f'Hand-over: {shown.case.strategy}, {shown.case.robot} robot, '
                         f'noise {shown.case.noise_deg:g} deg (swing-up, hold, approach, '
                         'table juggling)')
        bottom.legend(loc='upper left', fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)


def _list(kind: Callable[[str], Any]) -> Callable[[str], list[Any]]:
    def parse(text: str) -> list[Any]:
        try:
            return [kind(item.strip()) for item in text.split(',') if item.strip()]
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    return parse


def _strategy(text: str) -> str:
    return str(Strategy(text).value)


def _robot(text: str) -> str:
    if text not in ROBOTS:
        raise ValueError(f'unknown robot {text!r}; choose from {", ".join(ROBOTS)}')
    return text


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_PROG, description='Compare the paddle swing-up strategies on the plant.')
    parser.add_argument('--strategies', type=_list(_strategy), default=['pumping', 'optimal'],
                        help='comma-separated strategies (default pumping,optimal)')
    parser.add_argument('--robots', type=_list(_robot), default=['nominal', 'plus5', 'minus5'],
                        help=f'comma-separated true robots from {", ".join(ROBOTS)} '
                             '(default nominal,plus5,minus5)')
    parser.add_argument('--noise', type=_list(float), default=[0.0, 0.01],
                        help='comma-separated encoder noise levels, 1 sigma [deg] '
                             '(default 0,0.01)')
    parser.add_argument('--start-deg', type=float, default=2.0,
                        help='amplitude released from rest [deg] (default 2)')
    parser.add_argument('--target-deg', type=float, default=20.0,
                        help='juggling amplitude [deg] (default 20)')
    parser.add_argument('--max-time', type=float, default=90.0,
                        help='give a case up after this long [s] (default 90)')
    parser.add_argument('--juggle', type=int, default=0,
                        help='table-juggling half-swings after each hand-over (default 0)')
    parser.add_argument('--no-ball', action='store_true', help='juggle without a ball')
    parser.add_argument('--seed', type=int, default=0, help='noise seed (default 0)')
    parser.add_argument('--acceleration-reserve', type=float, default=None,
                        help='fraction of u_max the plans leave free (default: the tables\' '
                             '0.02)')
    parser.add_argument('--stroke-reserve', type=float, default=None,
                        help='stroke the plans leave free at each end [m] (default: the '
                             'tables\' 0.001)')
    parser.add_argument('--plan-latency', type=float, default=None,
                        help='a plan starts this long after the sample that triggers it [s] '
                             '(default 0.01; the OCP needs its solve time)')
    parser.add_argument('--no-time-grid', action='store_true',
                        help='let plans switch acceleration anywhere, not on the 1 ms grid')
    parser.add_argument('--servo-hz', type=float, default=None,
                        help='follow the setpoints through a servo of this bandwidth [Hz] '
                             '(default: exactly)')
    parser.add_argument('-o', '--output', type=Path, default=None,
                        help='figure to write (amplitude against time, one hand-over)')
    parser.add_argument('--json', type=Path, default=None, help='write the results as JSON')
    parser.add_argument('--params', type=Path, default=None,
                        help='planning parameter file (default: the nominal file)')
    return parser


def _config(args: argparse.Namespace) -> SwingUpConfig:
    changes: dict[str, Any] = {}
    if args.no_time_grid:
        changes['time_grid_s'] = None
    if args.acceleration_reserve is not None:
        changes['acceleration_reserve'] = args.acceleration_reserve
    if args.stroke_reserve is not None:
        changes['stroke_reserve'] = args.stroke_reserve
    if args.plan_latency is not None:
        changes['latency_s'] = args.plan_latency
    return SwingUpConfig(**changes)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study; print the table; return 0 when every case succeeded, else 1."""
    args = _parser().parse_args(argv)
    if not 0.0 < args.start_deg < args.target_deg < 90.0:
        print(f'{_PROG}: need 0 < --start-deg < --target-deg < 90', file=sys.stderr)
        return 2
    if args.juggle < 0 or not args.max_time > 0.0:
        print(f'{_PROG}: --juggle must be >= 0 and --max-time positive', file=sys.stderr)
        return 2
    try:
        config = _config(args)
    except SwingUpError as err:
        print(f'{_PROG}: {err}', file=sys.stderr)
        return 2
    planning = load_params(args.params)
    settings = StudySettings(start_deg=args.start_deg, target_deg=args.target_deg,
                             max_time_s=args.max_time, juggle_impacts=args.juggle,
                             ball=not args.no_ball, servo_hz=args.servo_hz, config=config)
    tables = None
    if args.juggle:
        tables = load_tables(planning, math.radians(args.target_deg),
                             progress=lambda text: print(f'{_PROG}: {text}', file=sys.stderr))
    results = []
    for strategy in args.strategies:
        for robot in args.robots:
            for noise in args.noise:
                case = Case(strategy, robot, noise, args.seed)
                result = run_case(planning, case, settings, tables)
                time_text = ('not reached' if result.swing_up_time_s is None
                             else f'{result.swing_up_time_s:.2f} s')
                servo = (f', servo clamps {result.servo_clamps}' if result.servo_clamps
                         else '')
                print(f'{_PROG}: {strategy}, {robot}, noise {noise:g} deg: {time_text} '
                      f'(wall {result.wall_s:.1f} s{servo})', file=sys.stderr)
                results.append(result)
    print(format_table(results))
    juggling = format_juggling(results)
    if juggling:
        print()
        print(juggling)
    if args.output is not None:
        plot(results, args.output, settings)
        print(f'{_PROG}: wrote {args.output}', file=sys.stderr)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps([r.as_dict() for r in results], indent=1) + '\n',
                             encoding='utf-8')
    return 0 if all(r.success for r in results) else 1


if __name__ == '__main__':
    sys.exit(main())
