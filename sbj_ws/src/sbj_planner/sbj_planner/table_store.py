"""Lookup tables of paddle transitions: the grid (24), storage, selection (29) and mirroring."""

from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import itertools
import json
import math
import os
from pathlib import Path
import tempfile
from typing import Any
import zipfile

import numpy as np

from sbj_planner.errors import SelectionError, TableFileError
from sbj_planner.ladder import AmplitudeLadder

TABLE_FORMAT_VERSION = 2
LEFT = 1
RIGHT = -1

REBUILD_HINT = 'rebuild it with: ros2 run sbj_planner build_tables --amplitudes-deg {amp_deg:g}'


@dataclass(frozen=True)
class DeviationGrid:
    """The deviations a table covers at nominal impact: delta_phi [rad] x delta_phi_dot [rad/s]."""

    delta_phi: tuple[float, ...]
    delta_phi_dot: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ('delta_phi', 'delta_phi_dot'):
            values = getattr(self, name)
            if len(values) < 1 or not all(math.isfinite(v) for v in values):
                raise ValueError(f'grid {name} needs at least one finite value, got {values}')
            if any(b <= a for a, b in itertools.pairwise(values)):
                raise ValueError(f'grid {name} must increase strictly, got {values}')

    @classmethod
    def uniform(cls, half_width_phi_deg: float = 0.5, half_width_phi_dot_deg_s: float = 3.0,
                n_phi: int = 7, n_phi_dot: int = 7) -> DeviationGrid:
        """Return an evenly spaced grid; the defaults are the paper's (23) and (24)."""
        if n_phi < 1 or n_phi_dot < 1:
            raise ValueError('a grid needs at least one point per axis')

        def axis(half: float, n: int) -> tuple[float, ...]:
            if n == 1:
                return (0.0,)
            return tuple(math.radians(-half + 2 * half * k / (n - 1)) for k in range(n))

        return cls(axis(half_width_phi_deg, n_phi), axis(half_width_phi_dot_deg_s, n_phi_dot))

    @property
    def shape(self) -> tuple[int, int]:
        """Return (number of delta_phi values, number of delta_phi_dot values)."""
        return len(self.delta_phi), len(self.delta_phi_dot)


@dataclass(frozen=True)
class TableEntry:
    """One transition: from the end of a strike to the start of the next one.

    t [N+1] is relative to the start of the transition (tau after the nominal impact);
    states [N+1, 4] are (phi, phi', z_p, z_p') for the swing from the LEFT, mirrored for a
    swing from the RIGHT; controls [N] are the paddle accelerations, piecewise constant.
    """

    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    indices: tuple[int, int]
    relaxed: bool
    final_error: tuple[float, float]
    clamped: bool = False
    interpolated: bool = False
    cost: float = math.nan
    weights: tuple[float, ...] = field(default=(1.0,))


def nearest_index(values: tuple[float, ...], x: float) -> tuple[int, bool]:
    """Return the index of the nearest grid value (29) and whether x lay outside the grid."""
    arr = np.asarray(values)
    index = int(np.argmin(np.abs(arr - x)))
    return index, bool(x < arr[0] or x > arr[-1])


def _bracket(values: tuple[float, ...], x: float) -> tuple[int, int, float, bool]:
    """Return (i, i+1, weight of i+1, clamped) of x on a grid axis, clamped to its ends."""
    arr = np.asarray(values)
    clamped = bool(x < arr[0] or x > arr[-1])
    if len(arr) == 1:
        return 0, 0, 0.0, clamped
    xc = min(max(x, arr[0]), arr[-1])
    i = int(np.clip(np.searchsorted(arr, xc) - 1, 0, len(arr) - 2))
    w = (xc - arr[i]) / (arr[i + 1] - arr[i])
    return i, i + 1, float(w), clamped


def mirror_states(states: np.ndarray, side: int) -> np.ndarray:
    """Return the states of a swing from side: the swing from the RIGHT is phi -> -phi."""
    if side == LEFT:
        return states
    mirrored = np.array(states, dtype=float, copy=True)
    mirrored[..., 0:2] *= -1.0
    return mirrored


@dataclass
class AmplitudeTable:
    """All transitions of one amplitude, the nominal one included, with build records."""

    amplitude: float
    params_hash: str
    grid: DeviationGrid
    settings: dict[str, Any]
    t: np.ndarray  # [na, nb, N+1]
    states: np.ndarray  # [na, nb, N+1, 4]
    controls: np.ndarray  # [na, nb, N]
    relaxed: np.ndarray  # [na, nb] bool
    final_error: np.ndarray  # [na, nb, 2] (rad, rad/s)
    start_error: np.ndarray  # [na, nb, 2]: the deviation after the first strike half
    cost: np.ndarray  # [na, nb]
    status: np.ndarray  # [na, nb] str
    solve_time_s: np.ndarray  # [na, nb]
    nominal_t: np.ndarray  # [N+1]
    nominal_states: np.ndarray  # [N+1, 4]
    nominal_controls: np.ndarray  # [N]
    build_time_s: float = 0.0

    def __post_init__(self) -> None:
        na, nb = self.grid.shape
        n1 = self.nominal_t.shape[0] if self.nominal_t.ndim == 1 else -1
        expected = {
            't': (na, nb, n1), 'states': (na, nb, n1, 4), 'controls': (na, nb, n1 - 1),
            'relaxed': (na, nb), 'final_error': (na, nb, 2), 'start_error': (na, nb, 2),
            'cost': (na, nb), 'status': (na, nb), 'solve_time_s': (na, nb),
            'nominal_states': (n1, 4), 'nominal_controls': (n1 - 1,),
        }
        for name, shape in expected.items():
            actual = np.shape(getattr(self, name))
            if actual != shape:
                raise ValueError(f'table array {name} has shape {actual}, expected {shape}')

    @property
    def n_intervals(self) -> int:
        """Return N, the number of control intervals of every transition."""
        return int(self.nominal_controls.shape[0])

    def entry(self, a: int, b: int, side: int = LEFT, clamped: bool = False) -> TableEntry:
        """Return grid entry (a, b), mirrored for the swing from side."""
        return TableEntry(
            t=self.t[a, b], states=mirror_states(self.states[a, b], side),
            controls=self.controls[a, b], indices=(a, b), relaxed=bool(self.relaxed[a, b]),
            final_error=(float(self.final_error[a, b, 0]), float(self.final_error[a, b, 1])),
            clamped=clamped, cost=float(self.cost[a, b]))

    def nominal(self, side: int = LEFT) -> TableEntry:
        """Return the nominal transition (22), mirrored for the swing from side."""
        return TableEntry(t=self.nominal_t, states=mirror_states(self.nominal_states, side),
                          controls=self.nominal_controls, indices=(-1, -1), relaxed=False,
                          final_error=(0.0, 0.0))

    def select(self, delta_phi: float, delta_phi_dot: float, side: int,
               interpolate: bool = False) -> TableEntry:
        """Return the entry for a measured mirrored deviation: nearest (29) or bilinear."""
        if side not in (LEFT, RIGHT):
            raise SelectionError(f'side must be LEFT (1) or RIGHT (-1), got {side}')
        if not (math.isfinite(delta_phi) and math.isfinite(delta_phi_dot)):
            raise SelectionError(
                f'deviation must be finite, got delta_phi={delta_phi}, '
                f'delta_phi_dot={delta_phi_dot}')
        if not interpolate:
            a, clamped_a = nearest_index(self.grid.delta_phi, delta_phi)
            b, clamped_b = nearest_index(self.grid.delta_phi_dot, delta_phi_dot)
            return self.entry(a, b, side, clamped_a or clamped_b)
        a0, a1, wa, clamped_a = _bracket(self.grid.delta_phi, delta_phi)
        b0, b1, wb, clamped_b = _bracket(self.grid.delta_phi_dot, delta_phi_dot)
        # A convex combination of entries that share the paddle's boundary states keeps those
        # states, |u| <= u_max and the stroke: the blend is a feasible paddle motion.
        weights = {(a0, b0): (1 - wa) * (1 - wb), (a1, b0): wa * (1 - wb),
                   (a0, b1): (1 - wa) * wb, (a1, b1): wa * wb}
        states = np.zeros_like(self.states[0, 0])
        controls = np.zeros_like(self.controls[0, 0])
        final_error = np.zeros(2)
        for (a, b), w in weights.items():
            states += w * self.states[a, b]
            controls += w * self.controls[a, b]
            final_error += w * self.final_error[a, b]
        nearest = (a1 if wa >= 0.5 else a0, b1 if wb >= 0.5 else b0)
        return TableEntry(
            t=self.t[nearest], states=mirror_states(states, side), controls=controls,
            indices=nearest, relaxed=bool(any(self.relaxed[k] for k in weights)),
            final_error=(float(final_error[0]), float(final_error[1])),
            clamped=clamped_a or clamped_b, interpolated=True,
            weights=tuple(weights.values()))

    # --- storage -------------------------------------------------------------------------

    def header(self) -> dict[str, Any]:
        """Return the JSON header of the file format."""
        return {
            'format': 'sbj_planner.table', 'version': TABLE_FORMAT_VERSION,
            'amplitude_rad': self.amplitude, 'params_hash': self.params_hash,
            'grid': {'delta_phi_rad': list(self.grid.delta_phi),
                     'delta_phi_dot_rad_s': list(self.grid.delta_phi_dot)},
            'settings': self.settings, 'build_time_s': self.build_time_s,
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the numeric content, by name."""
        return {
            't': self.t, 'states': self.states, 'controls': self.controls,
            'relaxed': self.relaxed.astype(bool), 'final_error': self.final_error,
            'start_error': self.start_error, 'cost': self.cost,
            'status': self.status.astype('U32'), 'solve_time_s': self.solve_time_s,
            'nominal_t': self.nominal_t, 'nominal_states': self.nominal_states,
            'nominal_controls': self.nominal_controls,
        }

    def save(self, path: Path) -> None:
        """Write the table atomically: a temporary file in the same folder, then a rename."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = self.arrays()
        header = self.header()
        header['checksum'] = _checksum(arrays)
        fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
        try:
            with os.fdopen(fd, 'wb') as f:
                # numpy's stub lets **arrays fill allow_pickle (bool); the names are ours.
                np.savez(f, header=np.array(json.dumps(header, sort_keys=True)),
                         **arrays)  # type: ignore[arg-type]
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        digest.update(name.encode())
        digest.update(str(arr.dtype).encode())
        digest.update(str(arr.shape).encode())
        digest.update(arr.tobytes())
    return digest.hexdigest()


def table_file_name(amplitude_rad: float) -> str:
    """Return the file name of one amplitude's table (millidegrees, so 28.5 stays exact)."""
    return f'table_{round(math.degrees(amplitude_rad) * 1000):06d}mdeg.npz'


def load_table(path: Path, params_hash: str) -> AmplitudeTable:
    """Load and check a table file; refuse a corrupt one or one built for other parameters."""
    path = Path(path)
    amp_hint = ''
    try:
        with np.load(path, allow_pickle=False) as data:
            if 'header' not in data.files:
                raise TableFileError(f'{path}: not a table file (no header)')
            header = json.loads(str(data['header']))
            if not isinstance(header, dict):
                raise TableFileError(f'{path}: the header is not a table header (a JSON '
                                     f'{type(header).__name__}); delete the file and rebuild '
                                     'it with: ros2 run sbj_planner build_tables')
            amplitude = float(header.get('amplitude_rad', math.nan))
            amp_hint = (REBUILD_HINT.format(amp_deg=round(math.degrees(amplitude), 3))
                        if math.isfinite(amplitude)
                        else 'rebuild it with: ros2 run sbj_planner build_tables')
            arrays = {name: data[name] for name in data.files if name != 'header'}
    except FileNotFoundError as err:
        raise TableFileError(f'{path}: no such table file') from err
    except TableFileError:
        raise
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile,
            json.JSONDecodeError) as err:
        raise TableFileError(
            f'{path}: truncated or corrupt table file ({err}); delete it and rebuild it with: '
            'ros2 run sbj_planner build_tables') from err
    if header.get('format') != 'sbj_planner.table':
        raise TableFileError(f'{path}: not a table file; {amp_hint}')
    if header.get('version') != TABLE_FORMAT_VERSION:
        raise TableFileError(
            f'{path}: table format version {header.get("version")}, this code reads version '
            f'{TABLE_FORMAT_VERSION}; {amp_hint}')
    if header.get('params_hash') != params_hash:
        raise TableFileError(
            f'{path}: built for other model parameters (hash {header.get("params_hash")}, '
            f'these are {params_hash}); {amp_hint} --params FILE')
    if header.get('checksum') != _checksum(arrays):
        raise TableFileError(f'{path}: content does not match its checksum (corrupt); '
                             f'{amp_hint}')
    try:
        grid = DeviationGrid(tuple(header['grid']['delta_phi_rad']),
                             tuple(header['grid']['delta_phi_dot_rad_s']))
        return AmplitudeTable(
            amplitude=float(header['amplitude_rad']), params_hash=header['params_hash'],
            grid=grid, settings=dict(header['settings']),
            build_time_s=float(header.get('build_time_s', 0.0)), **arrays)
    except (TypeError, ValueError, KeyError) as err:
        raise TableFileError(f'{path}: inconsistent table ({err}); {amp_hint}') from err


class TableSet:
    """The tables by amplitude, as the table server holds them (the offline table source)."""

    def __init__(self, tables: dict[float, AmplitudeTable]) -> None:
        if not tables:
            raise ValueError('a table set needs at least one table')
        self.ladder = AmplitudeLadder(tuple(sorted(tables)))
        self._tables = [tables[a] for a in self.ladder.amplitudes]

    def table(self, amplitude: float) -> AmplitudeTable:
        """Return the table of an amplitude the ladder covers."""
        index = self.ladder.index(amplitude)
        if index is None:
            raise SelectionError(self.ladder.why_not(amplitude))
        return self._tables[index]

    def nominal(self, amplitude: float) -> TableEntry:
        """Return the nominal transition of an amplitude."""
        return self.table(amplitude).nominal()
