"""The compiled-code cache: one compile per artefact, refusals of anything that does not fit."""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from sbj_model import compiled_code
from sbj_model.compiled_code import (
    CompiledCodeWarning,
    CompilerMissingError,
    artefact_paths,
    compiled_function,
)

pytestmark = pytest.mark.skipif(compiled_code.c_compiler() is None, reason='needs a C compiler')


def _small_function(gain: float, name: str = 'sbj_test_small') -> ca.Function:
    """A function whose generated C spells out gain, as the RK4 stage spells out parameters."""
    x = ca.SX.sym('x', 2)
    return ca.Function(name, [x], [gain * ca.sin(x[0]) * x[1]], ['x'], ['y'])


def _check_same(compiled: ca.Function, reference: ca.Function) -> None:
    """Compiled value, forward and reverse derivatives equal the uncompiled function's."""
    x = np.array([0.3, -1.2])
    assert float(compiled(x)) == pytest.approx(float(reference(x)), abs=1e-14)
    xs = ca.MX.sym('xs', 2)
    hess = ca.Function('h', [xs], [ca.hessian(compiled(xs), xs)[0]])
    hess_ref = ca.Function('h', [xs], [ca.hessian(reference(xs), xs)[0]])
    np.testing.assert_allclose(np.asarray(hess(x)), np.asarray(hess_ref(x)), atol=1e-13)


def _artefacts(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.suffix in ('.so', '.json'))


def test_compiles_once_and_reuses_the_artefact(tmp_path: Path, recwarn: pytest.WarningsRecorder
                                                ) -> None:
    reference = _small_function(2.0)
    first = compiled_function(reference, cache_dir=tmp_path)
    library, manifest = artefact_paths(reference, tmp_path)
    assert library.exists() and manifest.exists()
    stamp = library.stat().st_mtime_ns
    again = compiled_function(_small_function(2.0), cache_dir=tmp_path)
    assert library.stat().st_mtime_ns == stamp, 'a warm cache must not compile again'
    _check_same(first, reference)
    _check_same(again, reference)
    assert not [w for w in recwarn if issubclass(w.category, CompiledCodeWarning)]
    record = json.loads(manifest.read_text())
    assert record['casadi_version'].startswith(ca.CasadiMeta.version())
    assert record['function'] == 'sbj_test_small'


def test_other_parameters_get_their_own_artefact(tmp_path: Path) -> None:
    # Same name and structure, another constant: the source differs, so the key does.
    a, b = _small_function(2.0), _small_function(3.0)
    compiled_a = compiled_function(a, cache_dir=tmp_path)
    compiled_b = compiled_function(b, cache_dir=tmp_path)
    assert artefact_paths(a, tmp_path) != artefact_paths(b, tmp_path)
    assert len(_artefacts(tmp_path)) == 4
    _check_same(compiled_a, a)
    _check_same(compiled_b, b)


def test_another_casadi_version_is_never_used(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    function = _small_function(2.0)
    compiled_function(function, cache_dir=tmp_path)
    library, manifest = artefact_paths(function, tmp_path)
    # A process with another CasADi looks for another artefact and compiles it.
    monkeypatch.setattr(compiled_code, '_casadi_version', lambda: '0.0.0-other')
    other_library, _ = artefact_paths(function, tmp_path)
    assert other_library != library
    _check_same(compiled_function(function, cache_dir=tmp_path), function)
    assert other_library.exists()
    monkeypatch.undo()
    # A manifest at this version's place that says another version is refused, then rebuilt.
    record = json.loads(manifest.read_text())
    record['casadi_version'] = '0.0.0-other'
    manifest.write_text(json.dumps(record))
    with pytest.warns(CompiledCodeWarning, match=rf'{library.name}.*casadi_version.*rebuilding'):
        rebuilt = compiled_function(function, cache_dir=tmp_path)
    _check_same(rebuilt, function)
    assert json.loads(manifest.read_text())['casadi_version'] == compiled_code._casadi_version()


def test_damaged_library_is_refused_with_a_message_and_rebuilt(tmp_path: Path) -> None:
    function = _small_function(5.0, name='sbj_test_damaged')
    # Compile in a child process, so this process never maps the library it then damages.
    code = ('import casadi as ca, sys; from sbj_model.compiled_code import compiled_function; '
            'x = ca.SX.sym("x", 2); '
            'compiled_function(ca.Function("sbj_test_damaged", [x], [5.0 * ca.sin(x[0]) * x[1]],'
            ' ["x"], ["y"]), cache_dir=sys.argv[1])')
    subprocess.run([sys.executable, '-c', code, str(tmp_path)], check=True, timeout=120)
    library, manifest = artefact_paths(function, tmp_path)
    assert library.exists(), 'the child built a differently keyed artefact'
    good = library.read_bytes()
    damaged = bytearray(good)
    damaged[len(damaged) // 2] ^= 0xFF
    replacement = tmp_path / 'damaged.so'
    replacement.write_bytes(bytes(damaged))
    os.replace(replacement, library)
    with pytest.warns(CompiledCodeWarning, match=rf'{library}.*damaged.*rebuilding'):
        rebuilt = compiled_function(function, cache_dir=tmp_path)
    _check_same(rebuilt, function)
    assert json.loads(manifest.read_text())['library_sha256'] != ''
    # An unreadable manifest is refused the same way.
    manifest.write_text('{not json')
    with pytest.warns(CompiledCodeWarning, match='manifest.*unreadable'):
        compiled_function(function, cache_dir=tmp_path)


def test_library_without_manifest_is_refused(tmp_path: Path) -> None:
    function = _small_function(7.0, name='sbj_test_half_written')
    library, _ = artefact_paths(function, tmp_path)
    library.write_bytes(b'\x7fELF truncated')
    with pytest.warns(CompiledCodeWarning, match='manifest is missing'):
        compiled = compiled_function(function, cache_dir=tmp_path)
    _check_same(compiled, function)


def test_no_compiler_is_a_named_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(compiled_code, 'c_compiler', lambda: None)
    with pytest.raises(CompilerMissingError, match='no C compiler'):
        compiled_function(_small_function(2.0), cache_dir=tmp_path)
    assert not list(tmp_path.iterdir())
