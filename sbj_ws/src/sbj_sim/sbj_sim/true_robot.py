"""The "true" robot the simulator runs: a parameter file times per-parameter scale factors.

A study of model error runs the plant with parameters other than the planner's; `plant_params`
reads them (the nominal file by default) and scales them by factors given as text
('m1=1.05,c_d=0.95') or as a mapping.
"""

from __future__ import annotations

from collections.abc import Mapping
import difflib
import math
import os

from sbj_model import FIELD_NAMES, ModelParams, load_params, scaled
from sbj_model.errors import ParameterError

from sbj_sim.plant_config import PlantConfigError

__all__ = ['parse_scale', 'plant_params']


def parse_scale(text: str) -> dict[str, float]:
    """Return per-parameter scale factors from text like 'm1=1.05,c_d=0.95'.

    Items are separated by commas, whitespace around names and numbers is ignored and an empty
    text gives no factors. Names are the fields of `sbj_model.ModelParams`; factors must be
    finite and not negative (0 is allowed: c_d=0 removes the damping).

    Raises:
        PlantConfigError: an empty item, an item without '=', an unknown or repeated name,
            or a factor that is not a finite non-negative number.

    """
    factors: dict[str, float] = {}
    if not text.strip():
        return factors
    items = text.split(',')
    for index, raw in enumerate(items, start=1):
        item = raw.strip()
        where = f'scale item {index} of {len(items)} in {text!r}'
        if not item:
            raise PlantConfigError(f'{where} is empty; remove the extra comma (write '
                                   "'name=factor,name=factor')")
        name, sep, value = (part.strip() for part in item.partition('='))
        if not sep:
            raise PlantConfigError(f'{where} ({item!r}) has no "="; write name=factor, e.g. '
                                   "'m1=1.05'")
        if name not in FIELD_NAMES:
            close = difflib.get_close_matches(name, FIELD_NAMES, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ''
            raise PlantConfigError(f"{where}: unknown parameter '{name}'{hint}; the valid "
                                   f'names are {", ".join(FIELD_NAMES)}')
        if name in factors:
            raise PlantConfigError(f"{where}: parameter '{name}' is scaled twice; give each "
                                   'name once')
        try:
            factor = float(value)
        except ValueError:
            raise PlantConfigError(f"{where}: factor {value!r} of '{name}' is not a number; "
                                   "write e.g. '1.05'") from None
        if not (math.isfinite(factor) and factor >= 0.0):
            raise PlantConfigError(f"{where}: factor {value!r} of '{name}' must be a finite "
                                   'number >= 0')
        factors[name] = factor
    return factors


def plant_params(params_file: str | os.PathLike[str] | None = None,
                 scale: str | Mapping[str, float] = '') -> ModelParams:
    """Return the true robot's parameters: a file (None: the nominal one) times scale factors.

    Raises:
        PlantConfigError: the scale text is malformed, or the scaled set is not valid.
        sbj_model.ParameterError: the file cannot be read or is not a valid parameter file.

    """
    params = load_params(params_file)
    factors = parse_scale(scale) if isinstance(scale, str) else dict(scale)
    if not factors:
        return params
    try:
        return scaled(params, **factors)
    except ParameterError as err:
        raise PlantConfigError(f'the scale factors {factors} give an invalid parameter set: '
                               f'{err}') from None
