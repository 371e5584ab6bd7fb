"""The nominal trajectory from sbj_model, imported lazily; the analysis runs on without it.

sbj_model (and casadi) are only needed to plot the nominal swing. Where they are not importable
(a laptop with only rosbags, numpy and matplotlib) `NominalSource.available` is False and `note`
says why; the plots then show the measurements alone.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from sbj_analysis.topics import FloatArray, ScheduledImpact

#: Geometry used for the animation when sbj_model is missing (the nominal file's values).
FALLBACK_GEOMETRY = {'l1': 0.90, 'z0': 0.12, 'c': 0.36, 'paddle_radius': 0.15, 'tau': 0.05}


@dataclasses.dataclass(frozen=True, eq=False)
class NominalSwing:
    """The nominal swing from a LEFT impact at t = 0 to the RIGHT one at t_F, SI units."""

    amplitude: float
    flight_time: float
    tau: float
    t: FloatArray
    phi: FloatArray
    phi_dot: FloatArray
    z_p: FloatArray
    z_p_dot: FloatArray

    def sample(self, tau_since_impact: FloatArray, side: int) -> dict[str, FloatArray]:
        """Return phi, phi', z_p, z_p' at times after an impact on `side` (NaN outside)."""
        t = np.asarray(tau_since_impact, dtype=float)
        out = {}
        for name in ('phi', 'phi_dot', 'z_p', 'z_p_dot'):
            values = np.interp(t, self.t, getattr(self, name), left=math.nan, right=math.nan)
            out[name] = side * values if name in ('phi', 'phi_dot') else values
        return out


class NominalSource:
    """Nominal swings per amplitude from sbj_model, cached; unavailable without sbj_model."""

    def __init__(self, params_file: str | Path | None = None) -> None:
        self.note = ''
        self._params: Any = None
        self._swings: dict[float, NominalSwing | None] = {}
        try:
            import sbj_model
        except ImportError as err:
            self.note = (f'sbj_model is not importable ({err}); the nominal trajectory is left '
                         'out of the plots (source sbj_ws/setup.bash to include it)')
            return
        try:
            self._params = sbj_model.load_params(params_file)
        except sbj_model.ModelError as err:
            self.note = f'the model parameters could not be loaded ({err}); no nominal plotted'

    @property
    def available(self) -> bool:
        """Return whether nominal swings can be computed."""
        return self._params is not None

    def geometry(self) -> dict[str, float]:
        """Return l1, z0, c, paddle_radius, tau [m, -, s] of the model (or the fallback)."""
        if self._params is None:
            return dict(FALLBACK_GEOMETRY)
        return {name: float(getattr(self._params, name)) for name in FALLBACK_GEOMETRY}

    def swing(self, amplitude: float) -> NominalSwing | None:
        """Return the nominal swing at amplitude [rad], or None (see `note`)."""
        key = round(float(amplitude), 9)
        if key in self._swings:
            return self._swings[key]
        swing = None
        if self._params is not None:
            import sbj_model

            try:
                nominal = sbj_model.nominal_trajectory(self._params, key)
            except sbj_model.ModelError as err:
                self.note = (f'no nominal trajectory at {math.degrees(key):.2f} deg: {err}')
            else:
                swing = _swing_of(nominal)
        self._swings[key] = swing
        return swing


def _swing_of(nominal: Any) -> NominalSwing:
    left, right = nominal.strike_left, nominal.strike_right
    t = np.concatenate([left.t, nominal.t[1:-1], right.t])
    states = np.concatenate([left.states, nominal.states[1:-1], right.states])
    order = np.argsort(t, kind='stable')
    t, states = t[order], states[order]
    keep = np.concatenate([[True], np.diff(t) > 1e-12])
    t, states = t[keep], states[keep]
    z, z_dot, _ = nominal.paddle_reference(t)
    constants = nominal.constants
    tau = float(left.t[-1])
    return NominalSwing(float(constants.amplitude), float(constants.flight_time), tau, t,
                        states[:, 0].copy(), states[:, 1].copy(), np.asarray(z, dtype=float),
                        np.asarray(z_dot, dtype=float))


def nominal_along(source: NominalSource, impacts: list[ScheduledImpact], t: FloatArray
                  ) -> dict[str, FloatArray] | None:
    """Return the nominal phi, phi', z_p, z_p' at times t, following the impact schedule."""
    if not source.available or not impacts:
        return None
    ordered = sorted(impacts, key=lambda i: i.time)
    times = np.array([i.time for i in ordered])
    out = {name: np.full(t.size, math.nan) for name in ('phi', 'phi_dot', 'z_p', 'z_p_dot')}
    owner = np.searchsorted(times, t, side='right') - 1
    for k in np.unique(owner):
        if k < 0:
            continue
        impact = ordered[k]
        swing = source.swing(impact.amplitude)
        if swing is None:
            continue
        mask = owner == k
        values = swing.sample(t[mask] - impact.time, impact.side)
        for name, value in values.items():
            out[name][mask] = value
    return out
