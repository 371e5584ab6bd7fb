"""The parameter file: nominal values, validation messages, save/load, hash, scaling."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import sbj_model as sm
from sbj_model import params as params_module
import yaml

NOMINAL_TABLE = {
    'g': 9.8, 'c': 0.36, 'l1': 0.90, 'm1': 2.0, 'lc1': 0.5625, 'I1': 0.1771875, 'm2': 2.0,
    'd2': -0.13978926874570347, 'I2': 0.026666666666666672, 'm3': 1.0, 'z0': 0.12,
    'I3': 0.010, 'c_d': 0.05539398666282431, 'e_z': 0.70, 'z_p_impact': 0.10, 'tau': 0.05,
    'u_max': 20.0, 'z_p_min': 0.0, 'z_p_max': 0.18, 'v_max': 3.0, 'kappa': 0.09,
    'paddle_radius': 0.15,
}


def write(tmp_path: Path, values: dict[str, object], name: str = 'params.yaml') -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(values, sort_keys=False), encoding='utf-8')
    return path


def test_nominal_file_holds_the_nominal_table() -> None:
    params = sm.load_params()
    assert params.as_dict() == NOMINAL_TABLE
    assert list(params.as_dict()) == list(sm.FIELD_NAMES)
    assert all(isinstance(v, float) for v in params.as_dict().values())


def test_nominal_file_is_found_from_the_source_tree_without_ament_index(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from ament_index_python import packages

    def not_found(name: str) -> str:
        raise packages.PackageNotFoundError(name)

    monkeypatch.setattr(packages, 'get_package_share_directory', not_found)
    path = params_module.nominal_params_path()
    assert path == Path(params_module.__file__).resolve().parent.parent / 'config' / \
        'nominal.yaml'
    assert sm.load_params(path) == sm.load_params()


def modified(**changes: object) -> dict[str, object]:
    values: dict[str, object] = dict(NOMINAL_TABLE)
    for key, value in changes.items():
        if value is None:
            del values[key]
        else:
            values[key] = value
    return values


@pytest.mark.parametrize(('values', 'words'), [
    (modified(m1=None), ["missing key(s)", "'m1'"]),
    (modified(m1=None, tau=None), ["'m1'", "'tau'"]),
    ({**NOMINAL_TABLE, 'mass1': 2.0}, ['unknown key(s)', "'mass1'", 'valid keys']),
    ({**NOMINAL_TABLE, 'I_1': 0.1}, ["'I_1'", "did you mean 'I1'"]),
    (modified(m1=-2.0), ["'m1' = -2.0", 'a mass must be positive']),
    (modified(I3=0.0), ["'I3' = 0.0", 'an inertia must be positive']),
    (modified(l1=-0.9), ["'l1'", 'a length must be positive']),
    (modified(c_d=-0.01), ["'c_d' = -0.01", 'damping must not be negative',
                           'feed energy into the pendulum']),
    (modified(m2='heavy'), ["'m2' is 'heavy', not a number", 'kg']),
    (modified(m2=True), ["'m2' is True, not a number"]),
    (modified(m2=[1.0]), ["'m2' is [1.0] (list), not a number"]),
    (modified(e_z=1.0), ["'e_z' = 1.0", 'strictly between 0 and 1']),
    (modified(e_z=0.0), ["'e_z' = 0.0", 'strictly between 0 and 1']),
    (modified(z_p_impact=0.2), ["'z_p_impact' = 0.2 m lies outside the stroke"]),
    (modified(z_p_max=-0.1), ['z_p_min < z_p_max']),
    (modified(u_max=4.0), ["'u_max' = 4.0", 'below g/2']),
    (modified(e_z=0.3), ['the striking motion',
                         'outside the stroke', 'small-amplitude limit']),
    (modified(g=float('inf')), ["'g' is inf, not a finite number"]),
])
def test_invalid_files_are_rejected_with_a_message(tmp_path: Path, values: dict[str, object],
                                                   words: list[str]) -> None:
    path = write(tmp_path, values)
    with pytest.raises(sm.ParameterError) as info:
        sm.load_params(path)
    message = str(info.value)
    assert str(path) in message
    for word in words:
        assert word in message


@pytest.mark.parametrize(('text', 'words'), [
    ('- 1\n- 2\n', ['flat mapping', 'list']),
    ('m1: [\n', ['not valid YAML']),
])
def test_malformed_files_are_rejected(tmp_path: Path, text: str, words: list[str]) -> None:
    path = tmp_path / 'bad.yaml'
    path.write_text(text, encoding='utf-8')
    with pytest.raises(sm.ParameterError) as info:
        sm.load_params(path)
    for word in words:
        assert word in str(info.value)


def test_missing_file_is_a_parameter_error(tmp_path: Path) -> None:
    with pytest.raises(sm.ParameterError, match='cannot read the parameter file'):
        sm.load_params(tmp_path / 'nope.yaml')


def test_yaml_exponents_without_a_dot_are_numbers(tmp_path: Path) -> None:
    path = tmp_path / 'p.yaml'
    text = yaml.safe_dump(NOMINAL_TABLE, sort_keys=False).replace('kappa: 0.09', 'kappa: 9e-2')
    path.write_text(text, encoding='utf-8')
    assert sm.load_params(path).kappa == 0.09


def test_save_and_load_round_trip_exactly(tmp_path: Path) -> None:
    original = dataclasses.replace(sm.load_params(), m1=2.000000000000001, c_d=1.2345e-05,
                                   kappa=1e16)
    path = sm.save_params(original, tmp_path / 'sub' / 'identified.yaml', comment='run 7')
    assert sm.load_params(path) == original
    assert sm.params_hash(sm.load_params(path)) == sm.params_hash(original)
    text = path.read_text(encoding='utf-8')
    assert '# run 7' in text and f'params_hash: {sm.params_hash(original)}' in text
    assert [p.name for p in path.parent.iterdir()] == ['identified.yaml']  # no temp file left


def test_save_replaces_an_existing_file(tmp_path: Path) -> None:
    target = tmp_path / 'p.yaml'
    target.write_text('old', encoding='utf-8')
    sm.save_params(sm.load_params(), target)
    assert sm.load_params(target) == sm.load_params()


def test_params_hash_is_stable_and_sensitive() -> None:
    nominal = sm.load_params()
    digest = sm.params_hash(nominal)
    assert len(digest) == 64 and int(digest, 16) >= 0
    assert sm.params_hash(dataclasses.replace(nominal)) == digest
    assert sm.params_hash(sm.params_from_mapping(dict(reversed(NOMINAL_TABLE.items())))) == \
        digest
    bumped = dataclasses.replace(nominal, d2=math.nextafter(nominal.d2, 0.0))
    assert bumped.d2 != nominal.d2
    assert sm.params_hash(bumped) != digest


def test_scaled_multiplies_fields_and_validates() -> None:
    nominal = sm.load_params()
    true_robot = sm.scaled(nominal, m1=1.05, c_d=0.95)
    assert true_robot.m1 == pytest.approx(2.1)
    assert true_robot.c_d == pytest.approx(0.95 * nominal.c_d)
    assert true_robot.m2 == nominal.m2
    assert sm.scaled(nominal) == nominal
    with pytest.raises(sm.ParameterError, match='unknown parameter'):
        sm.scaled(nominal, mass=2.0)
    with pytest.raises(sm.ParameterError, match='a mass must be positive'):
        sm.scaled(nominal, m3=-1.0)


def test_params_are_frozen_hashable_and_validated_on_replace() -> None:
    nominal = sm.load_params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        nominal.m1 = 3.0  # type: ignore[misc]
    assert {nominal: 1}[dataclasses.replace(nominal)] == 1
    with pytest.raises(sm.ParameterError, match='damping must not be negative'):
        dataclasses.replace(nominal, c_d=-1.0)
    assert dataclasses.replace(nominal, m1=2).m1 == 2.0
    assert isinstance(dataclasses.replace(nominal, m1=2).m1, float)
