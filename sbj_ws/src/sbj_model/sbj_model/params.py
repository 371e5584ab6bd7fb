"""The model parameter set: one frozen dataclass, one flat YAML file format, SI units."""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import difflib
import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import yaml

from sbj_model.atomic_file import write_atomically
from sbj_model.errors import ParameterError

PACKAGE_NAME = 'sbj_model'
NOMINAL_FILE_NAME = 'nominal.yaml'


@dataclasses.dataclass(frozen=True)
class ModelParams:
    """Parameters of the three-body SBJ model and its juggling task, SI units.

    Geometry (x right, y up, pivot at the origin): e_r(phi) = [sin phi, -cos phi],
    theta = c phi, n(theta) = [-sin theta, cos theta], P = l1 e_r.

    Attributes:
        g: gravitational acceleration [m/s^2].
        c: four-bar ratio theta = c phi [-].
        l1: pivot to the joint P [m].
        m1: mass of K1, the side links [kg].
        lc1: pivot to the COM of K1 along e_r [m].
        I1: inertia of K1 about its COM [kg m^2].
        m2: mass of K2, lower link and motor stator [kg].
        d2: COM of K2 at P + d2 n [m]; negative hangs below P.
        I2: inertia of K2 about its COM [kg m^2].
        m3: mass of K3, paddle and slider [kg].
        z0: COM of K3 at P + (z0 + z_p) n [m].
        I3: inertia of K3 about its COM [kg m^2].
        c_d: viscous damping of the pendulum, torque -c_d phi' [N m s/rad].
        e_z: coefficient of restitution ball/paddle, in (0, 1) [-].
        z_p_impact: paddle position at the nominal impact, z_p,i [m].
        tau: half-duration of the striking motion [s].
        u_max: paddle acceleration limit |z_p''| <= u_max [m/s^2].
        z_p_min: lower end of the paddle stroke [m].
        z_p_max: upper end of the paddle stroke [m].
        v_max: paddle speed limit used by the limiter [m/s].
        kappa: paddle curvature, surface y = kappa x^2 [1/m].
        paddle_radius: paddle radius [m].

    """

    g: float
    c: float
    l1: float
    m1: float
    lc1: float
    I1: float
    m2: float
    d2: float
    I2: float
    m3: float
    z0: float
    I3: float
    c_d: float
    e_z: float
    z_p_impact: float
    tau: float
    u_max: float
    z_p_min: float
    z_p_max: float
    v_max: float
    kappa: float
    paddle_radius: float

    def __post_init__(self) -> None:
        for name in FIELD_NAMES:
            object.__setattr__(self, name, _as_float(name, getattr(self, name)))
        _check_values(self)

    def as_dict(self) -> dict[str, float]:
        """Return the parameters as a name -> value mapping in field order."""
        return {name: float(getattr(self, name)) for name in FIELD_NAMES}


FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(ModelParams))

_UNITS: dict[str, str] = {
    'g': 'm/s^2', 'c': '-', 'l1': 'm', 'm1': 'kg', 'lc1': 'm', 'I1': 'kg m^2', 'm2': 'kg',
    'd2': 'm', 'I2': 'kg m^2', 'm3': 'kg', 'z0': 'm', 'I3': 'kg m^2', 'c_d': 'N m s/rad',
    'e_z': '-', 'z_p_impact': 'm', 'tau': 's', 'u_max': 'm/s^2', 'z_p_min': 'm',
    'z_p_max': 'm', 'v_max': 'm/s', 'kappa': '1/m', 'paddle_radius': 'm',
}

_POSITIVE: dict[str, str] = {
    'g': 'gravity', 'c': 'the four-bar ratio', 'l1': 'a length', 'lc1': 'a length',
    'm1': 'a mass', 'm2': 'a mass', 'm3': 'a mass',
    'I1': 'an inertia', 'I2': 'an inertia', 'I3': 'an inertia',
    'tau': 'the striking half-duration', 'u_max': 'the acceleration limit',
    'v_max': 'the speed limit', 'paddle_radius': 'a length',
}
_NON_NEGATIVE: dict[str, str] = {'c_d': 'damping', 'kappa': 'the paddle curvature'}


def _as_float(name: str, value: object) -> float:
    # YAML 1.1 reads 1e-3 (no dot) as a string, so numeric strings are accepted as numbers.
    if isinstance(value, bool):
        raise ParameterError(f"parameter '{name}' is {value!r}, not a number; "
                             f'give a value in {_UNITS.get(name, "SI units")}')
    if isinstance(value, int | float):
        number = float(value)
    elif isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            raise ParameterError(f"parameter '{name}' is {value!r}, not a number; "
                                 f'give a value in {_UNITS.get(name, "SI units")}') from None
    else:
        raise ParameterError(f"parameter '{name}' is {value!r} ({type(value).__name__}), "
                             f'not a number; give a value in {_UNITS.get(name, "SI units")}')
    if not math.isfinite(number):
        raise ParameterError(f"parameter '{name}' is {number}, not a finite number")
    return number


def _check_values(p: ModelParams) -> None:
    for name, what in _POSITIVE.items():
        value = getattr(p, name)
        if value <= 0.0:
            raise ParameterError(f"parameter '{name}' = {value} [{_UNITS[name]}]: {what} "
                                 'must be positive')
    for name, what in _NON_NEGATIVE.items():
        value = getattr(p, name)
        if value < 0.0:
            hint = ' (negative damping would feed energy into the pendulum)' if name == 'c_d' \
                else ''
            raise ParameterError(f"parameter '{name}' = {value} [{_UNITS[name]}]: {what} "
                                 f'must not be negative{hint}')
    if not 0.0 < p.e_z < 1.0:
        raise ParameterError(f"parameter 'e_z' = {p.e_z}: the coefficient of restitution must "
                             'lie strictly between 0 and 1')
    if not p.z_p_min < p.z_p_max:
        raise ParameterError(f"parameters 'z_p_min' = {p.z_p_min} m and 'z_p_max' = "
                             f'{p.z_p_max} m: the stroke must have z_p_min < z_p_max')
    if not p.z_p_min <= p.z_p_impact <= p.z_p_max:
        raise ParameterError(f"parameter 'z_p_impact' = {p.z_p_impact} m lies outside the "
                             f'stroke [{p.z_p_min}, {p.z_p_max}] m')
    if p.g / 2.0 > p.u_max:
        raise ParameterError(f"parameter 'u_max' = {p.u_max} m/s^2 is below g/2 = "
                             f'{p.g / 2.0} m/s^2, the deceleration of the striking motion')


def nominal_params_path() -> Path:
    """Return the path of the nominal parameter file shipped with the package."""
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        pass
    else:
        try:
            installed = Path(get_package_share_directory(PACKAGE_NAME)) / 'config' \
                / NOMINAL_FILE_NAME
        except (PackageNotFoundError, ValueError):
            pass
        else:
            if installed.is_file():
                return installed
    source = Path(__file__).resolve().parent.parent / 'config' / NOMINAL_FILE_NAME
    if source.is_file():
        return source
    raise ParameterError(f'the nominal parameter file {NOMINAL_FILE_NAME} was found neither in '
                         f"the installed share folder of '{PACKAGE_NAME}' nor at {source}; "
                         'rebuild the workspace (make setup) or pass a path')


def params_from_mapping(values: Mapping[str, Any], *, source: str = 'the parameters'
                        ) -> ModelParams:
    """Return validated parameters from a flat name -> value mapping."""
    names = set(FIELD_NAMES)
    unknown = sorted(k for k in values if k not in names)
    if unknown:
        hints = []
        for key in unknown:
            close = difflib.get_close_matches(str(key), FIELD_NAMES, n=1)
            hints.append(f"'{key}'" + (f" (did you mean '{close[0]}'?)" if close else ''))
        raise ParameterError(f'unknown key(s) in {source}: {", ".join(hints)}; '
                             f'the valid keys are {", ".join(FIELD_NAMES)}')
    missing = [name for name in FIELD_NAMES if name not in values]
    if missing:
        raise ParameterError(f'missing key(s) in {source}: '
                             f'{", ".join(repr(m) for m in missing)}; every parameter is '
                             'required (see the nominal file for the full list)')
    try:
        return ModelParams(**{name: values[name] for name in FIELD_NAMES})
    except ParameterError as err:
        raise ParameterError(f'{source}: {err}') from None


def load_params(path: str | os.PathLike[str] | None = None) -> ModelParams:
    """Load and validate a parameter file; None loads the nominal file of the package."""
    file = nominal_params_path() if path is None else Path(path)
    try:
        text = file.read_text(encoding='utf-8')
    except OSError as err:
        raise ParameterError(f'cannot read the parameter file {file}: {err.strerror}') from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ParameterError(f'the parameter file {file} is not valid YAML: {err}') from err
    if not isinstance(data, dict):
        raise ParameterError(f'the parameter file {file} must hold a flat mapping name: value, '
                             f'not {type(data).__name__}')
    params = params_from_mapping(data, source=f'parameter file {file}')
    # Imported here: the stroke check needs the dynamics, which import this module.
    from sbj_model.juggling import check_stroke

    try:
        check_stroke(params)
    except ParameterError as err:
        raise ParameterError(f'parameter file {file}: {err}') from None
    return params


def _yaml_float(value: float) -> str:
    # YAML 1.1 (PyYAML) reads a float only with a dot and a signed exponent: 1e-05 -> '1.0e-05'.
    text = repr(float(value))
    if 'e' in text and '.' not in text:
        mantissa, exponent = text.split('e')
        text = f'{mantissa}.0e{exponent}'
    return text


def save_params(params: ModelParams, path: str | os.PathLike[str], *,
                comment: str | None = None) -> Path:
    """Write the parameters to a YAML file atomically (temporary file, then os.replace)."""
    target = Path(path)
    lines = ['# SBJ model parameters, SI units (written by sbj_model.save_params).']
    if comment:
        lines += [f'# {line}' for line in comment.splitlines()]
    lines.append(f'# params_hash: {params_hash(params)}')
    width = max(len(name) for name in FIELD_NAMES) + 2
    for name in FIELD_NAMES:
        lines.append(f'{name + ":":<{width}}{_yaml_float(getattr(params, name)):<24} '
                     f'# {_UNITS[name]}')
    text = '\n'.join(lines) + '\n'
    target.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(target, text.encode('utf-8'))
    return target


def params_hash(params: ModelParams) -> str:
    """Return a stable sha256 hex digest of the parameter values (ties tables to parameters)."""
    canonical = json.dumps({name: float(getattr(params, name)).hex() for name in FIELD_NAMES},
                           sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(canonical.encode('ascii')).hexdigest()


def scaled(params: ModelParams, **factors: float) -> ModelParams:
    """Return a copy with the named fields multiplied by the given factors."""
    unknown = sorted(set(factors) - set(FIELD_NAMES))
    if unknown:
        raise ParameterError(f'cannot scale unknown parameter(s) {", ".join(unknown)}; '
                             f'the valid names are {", ".join(FIELD_NAMES)}')
    changes = {name: getattr(params, name) * _as_float(name, f) for name, f in factors.items()}
    return dataclasses.replace(params, **changes)
