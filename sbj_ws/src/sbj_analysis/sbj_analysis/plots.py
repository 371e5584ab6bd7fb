"""The figures of a juggling run (matplotlib, Agg, PNG): paper Figs. 4-6 and the overviews.

Every function returns the file it wrote, or None (with the reason in `notes` where one is
passed) when the recording lacks what the figure needs. Figures are rendered on the Agg canvas
(FigureCanvasAgg) without pyplot, so no global backend or figure state changes.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from sbj_analysis.deviation import (
    INTERVAL_DELTA_PHI,
    INTERVAL_DELTA_PHI_DOT,
    ImpactDeviation,
)
from sbj_analysis.metrics import Peak, PushResponse
from sbj_analysis.nominal import NominalSource, nominal_along
from sbj_analysis.topics import (
    JointStates,
    ScheduledImpact,
    StatusSeries,
    TrajectorySegment,
)

DPI = 110
MEASURED = dict(color='tab:blue', lw=1.2)
NOMINAL = dict(color='black', lw=1.0, ls='--')


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def choose_reference_impact(impacts: Sequence[ScheduledImpact], states: JointStates,
                            flight_time: float, tau: float, exclude: set[int],
                            amplitude: float | None = None) -> ScheduledImpact | None:
    """Return an impact at `amplitude` whose whole swing is measured, outside push recoveries.

    Prefers the fourth such impact (the first ones follow the alignment).
    """
    candidates = [i for i in sorted(impacts, key=lambda i: i.time)
                  if i.index not in exclude
                  and (amplitude is None or abs(i.amplitude - amplitude) < 1e-9)
                  and states.t.size and states.t[0] <= i.time - tau
                  and i.time + flight_time + tau <= states.t[-1]]
    if not candidates:
        return None
    return candidates[min(3, len(candidates) - 1)]


def plot_nominal_vs_measured(path: Path, states: JointStates, impact: ScheduledImpact,
                             source: NominalSource, notes: list[str]) -> Path | None:
    """Write Fig. 4: phi, phi', z_p, z_p' measured over one swing against the nominal."""
    swing = source.swing(impact.amplitude)
    flight = swing.flight_time if swing is not None else 0.94
    tau = swing.tau if swing is not None else 0.05
    window = states.window(impact.time - tau, impact.time + flight + tau)
    if len(window) < 3:
        notes.append('Fig. 4: too few joint states around the chosen impact')
        return None
    rel = window.t - impact.time
    side = impact.side
    fig = Figure(figsize=(7.5, 6.0))
    axes = fig.subplots(4, 1, sharex=True)
    measured = {'phi': np.degrees(side * window.phi), 'phi_dot': np.degrees(side * window.phi_dot),
                'z_p': window.z_p, 'z_p_dot': window.z_p_dot}
    labels = {'phi': 'phi [deg]', 'phi_dot': "phi' [deg/s]", 'z_p': 'z_p [m]',
              'z_p_dot': "z_p' [m/s]"}
    nominal = swing.sample(rel, 1) if swing is not None else None
    for ax, name in zip(axes, labels, strict=True):
        ax.plot(rel, measured[name], label='measured', **MEASURED)
        if nominal is not None:
            values = nominal[name]
            ax.plot(rel, np.degrees(values) if name.startswith('phi') else values,
                    label='nominal', **NOMINAL)
        ax.set_ylabel(labels[name])
        ax.grid(alpha=0.3)
        for t_mark in (0.0, flight):
            ax.axvline(t_mark, color='grey', lw=0.6)
        for t_mark in (tau, flight - tau):
            ax.axvline(t_mark, color='grey', lw=0.6, ls=':')
    axes[0].legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel(f'time since nominal impact {impact.index} [s]')
    side_name = 'left' if side > 0 else 'right (mirrored)'
    fig.suptitle(f'Nominal vs measured swing at {math.degrees(impact.amplitude):.2f} deg, '
                 f'from a {side_name} impact' + ('' if swing else ' (no nominal: ' +
                                                   'sbj_model unavailable)'), fontsize=10)
    return _save(fig, path)


def plot_paddle_trajectories(path: Path, segments: Sequence[TrajectorySegment],
                             impacts: Sequence[ScheduledImpact], source: NominalSource,
                             amplitude: float | None, notes: list[str],
                             max_segments: int = 40) -> Path | None:
    """Write Fig. 5: the received paddle trajectories, overlaid relative to their impact."""
    if not segments:
        notes.append('Fig. 5: no /sbj/paddle_trajectory in the bag')
        return None
    ordered = sorted(impacts, key=lambda i: i.time)
    times = np.array([i.time for i in ordered])
    tau = source.geometry()['tau']
    fig = Figure(figsize=(7.5, 4.0))
    ax = fig.subplots()
    drawn = 0
    for segment in segments:
        if amplitude is not None and ordered:
            k = int(np.searchsorted(times, segment.start + tau + 1e-6, side='right')) - 1
            if k < 0 or abs(ordered[k].amplitude - amplitude) > 1e-9:
                continue
            origin = ordered[k].time
        elif ordered:
            k = int(np.searchsorted(times, segment.start + tau + 1e-6, side='right')) - 1
            if k < 0:
                continue
            origin = ordered[k].time
        else:
            origin = segment.start
        ax.plot(segment.t - origin, segment.z, color='tab:blue', lw=0.7, ls='--', alpha=0.6,
                label='received' if drawn == 0 else None)
        drawn += 1
        if drawn >= max_segments:
            break
    if amplitude is not None:
        swing = source.swing(amplitude)
        if swing is not None:
            ax.plot(swing.t, swing.z_p, color='black', lw=1.6, label='nominal')
    ax.set_xlabel('time since the nominal impact [s]')
    ax.set_ylabel('z_p [m]')
    title = f'{drawn} paddle trajectories received'
    if amplitude is not None:
        title += f' at {math.degrees(amplitude):.2f} deg'
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_push_response(path: Path, states: JointStates, push: PushResponse,
                       impacts: Sequence[ScheduledImpact], source: NominalSource
                       ) -> Path | None:
    """Write Fig. 6: phi and phi' around a push, measured against the nominal."""
    end = (push.recovered_time if push.recovered_time is not None else push.onset_time) + 3.0
    start = push.time - 2.0
    window = states.window(start, end)
    if len(window) < 3:
        return None
    origin = push.time
    nominal = nominal_along(source, list(impacts), window.t)
    fig = Figure(figsize=(7.5, 5.0))
    axes = fig.subplots(2, 1, sharex=True)
    for ax, name, label in ((axes[0], 'phi', 'phi [deg]'), (axes[1], 'phi_dot', "phi' [deg/s]")):
        ax.plot(window.t - origin, np.degrees(getattr(window, name)), label='measured',
                **MEASURED)
        if nominal is not None:
            ax.plot(window.t - origin, np.degrees(nominal[name]), label='nominal', **NOMINAL)
        ax.set_ylabel(label)
        ax.axvline(0.0, color='tab:red', lw=0.8)
        ax.grid(alpha=0.3)
    marks = [i for i in impacts if start <= i.time <= end]
    axes[0].plot([i.time - origin for i in marks],
                 [math.degrees(i.side * i.amplitude) for i in marks], 'k.', ms=6,
                 label='nominal impact')
    axes[1].plot([i.time - origin for i in marks], [0.0] * len(marks), 'k.', ms=6)
    axes[0].legend(fontsize=8, loc='upper right')
    axes[1].set_xlabel(f'time since the push [s] ({push.source})')
    recovered = ('not recovered' if push.half_swings is None
                 else f'back inside (23) after {push.half_swings} half-swings')
    axes[0].set_title(f'Push: delta_phi = {math.degrees(push.delta_phi):.2f} deg, '
                      f'delta_phi_dot = {math.degrees(push.delta_phi_dot):.1f} deg/s; '
                      f'{recovered}', fontsize=10)
    return _save(fig, path)


def plot_deviation_histograms(path: Path, deviations: Sequence[ImpactDeviation]) -> Path | None:
    """Write the histograms of delta_phi [deg] and delta_phi_dot [deg/s] per amplitude."""
    if not deviations:
        return None
    fig = Figure(figsize=(8.0, 3.6))
    axes = fig.subplots(1, 2)
    groups: dict[float, list[ImpactDeviation]] = {}
    for d in deviations:
        groups.setdefault(round(d.amplitude, 9), []).append(d)
    for ax, name, limit, label in (
            (axes[0], 'delta_phi', INTERVAL_DELTA_PHI, 'delta_phi [deg]'),
            (axes[1], 'delta_phi_dot', INTERVAL_DELTA_PHI_DOT, 'delta_phi_dot [deg/s]')):
        values = np.degrees([getattr(d, name) for d in deviations])
        bins = np.linspace(min(values.min(), -math.degrees(limit)),
                           max(values.max(), math.degrees(limit)), 31)
        for amplitude, members in sorted(groups.items()):
            ax.hist(np.degrees([getattr(d, name) for d in members]), bins=bins, alpha=0.6,
                    label=f'{math.degrees(amplitude):.1f} deg')
        for x in (-math.degrees(limit), math.degrees(limit)):
            ax.axvline(x, color='tab:red', lw=0.8, ls='--')
        ax.set_xlabel(label)
        ax.set_ylabel('impacts')
        ax.grid(alpha=0.3)
    if len(groups) <= 12:
        axes[1].legend(fontsize=7)
    fig.suptitle('Deviation at the nominal impacts (dashed: interval (23))', fontsize=10)
    return _save(fig, path)


def plot_amplitude_sweep(path: Path, status: StatusSeries | None, peaks: Sequence[Peak],
                         origin: float) -> Path | None:
    """Write the commanded (active, target) and measured peak amplitude over time."""
    if status is None and not peaks:
        return None
    fig = Figure(figsize=(8.0, 3.6))
    ax = fig.subplots()
    if status is not None:
        ax.step(status.t - origin, np.degrees(status.active_amplitude), where='post',
                color='black', lw=1.2, label='active (commander)')
        ax.step(status.t - origin, np.degrees(status.target_amplitude), where='post',
                color='tab:orange', lw=1.0, ls='--', label='target (commander)')
    if peaks:
        ax.plot([p.time - origin for p in peaks], [math.degrees(p.amplitude) for p in peaks],
                '.', color='tab:blue', ms=3, label='measured peaks')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('amplitude [deg]')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title('Amplitude over time', fontsize=10)
    return _save(fig, path)
