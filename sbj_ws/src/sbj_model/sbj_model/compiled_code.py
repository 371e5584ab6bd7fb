"""CasADi Functions compiled to C once and cached on disk, so no process compiles twice.

`compiled_function(f)` generates the C source of f and of the derivatives an NLP's exact
Hessian asks of it (forward, reverse, and forward over reverse, one direction each: CasADi maps
a one-direction derivative over as many directions as it needs), compiles that source into a
shared library, and returns `ca.external` of it. The artefact is keyed by a hash of the generated
source, the CasADi version and the compiler (its `--version` line and flags): the source
spells out every constant of the function, so other model parameters, another problem
structure, another CasADi or another compiler give another key and never meet an artefact built
for something else.

Each artefact is two files in the cache folder, `<name>_<key>.so` and `<name>_<key>.json` (the
manifest: format, key, source hash, CasADi version, compiler, SHA-256 of the .so). Both are
written through a temporary file and a rename, the library first, so a manifest only exists
beside a complete library. On load the manifest is checked against what this process would
build and the library against its recorded hash; a missing, damaged or mismatched artefact is
refused with a warning that names the file, and rebuilt. A lock file per key makes a second
process wait for the first one's compile (two `build_tables` workers start together) instead of
compiling the same source at the same time.

Cache folder: $SBJ_COMPILED_CACHE, else $XDG_CACHE_HOME/sbj/compiled, else ~/.cache/sbj/compiled.
Compiler: $CC, else gcc, else cc on the PATH; `CompilerMissingError` when there is none.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import fcntl
import functools
import hashlib
import json
import os
from pathlib import Path
import shutil
import subprocess
import tempfile
from typing import Any
import warnings

import casadi as ca

from sbj_model.atomic_file import write_atomically
from sbj_model.errors import SolverError

__all__ = [
    'CACHE_ENV', 'CompiledCodeWarning', 'CompilerMissingError', 'artefact_paths',
    'c_compiler', 'compiled_function', 'default_cache_dir', 'generated_source',
]

#: Environment variable naming the cache folder.
CACHE_ENV = 'SBJ_COMPILED_CACHE'
_FORMAT = 'sbj_model.compiled_code'
_FORMAT_VERSION = 1
#: -O2: the RK4 stage and its derivatives compile in about 1.3 s; -O3 gains nothing measurable.
_FLAGS = ('-O2', '-shared', '-fPIC')
_KEY_LENGTH = 24
_COMPILE_TIMEOUT_S = 300.0


class CompilerMissingError(SolverError):
    """No C compiler on this machine: the caller may fall back to the uncompiled Function."""


class CompiledCodeWarning(UserWarning):
    """A cached artefact was refused (and rebuilt), or compiled code is unavailable."""


def default_cache_dir() -> Path:
    """Return the folder of the compiled artefacts (see the module docstring)."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit)
    cache = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return cache / 'sbj' / 'compiled'


def c_compiler() -> str | None:
    """Return the C compiler to use ($CC, gcc, cc), or None when there is none."""
    named = os.environ.get('CC')
    if named:
        return shutil.which(named)
    return shutil.which('gcc') or shutil.which('cc')


@functools.lru_cache(maxsize=8)
def _compiler_identity(compiler: str) -> str:
    """Return the compiler's path and first `--version` line (part of the artefact key)."""
    try:
        done = subprocess.run([compiler, '--version'], capture_output=True, text=True,
                              timeout=30.0, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise CompilerMissingError(f'the C compiler {compiler} does not run ({err})') from err
    first = (done.stdout or done.stderr).strip().splitlines()
    return f'{compiler} {first[0] if first else "(no version)"}'


def _casadi_version() -> str:
    """Return the CasADi version and build revision (a rebuilt CasADi of one version differs)."""
    return f'{ca.CasadiMeta.version()} ({ca.CasadiMeta.git_revision()})'


def _hessian_set(function: ca.Function) -> list[ca.Function]:
    """Return f and the derivatives an exact-Hessian NLP evaluates (one direction each)."""
    reverse = function.reverse(1)
    return [function, function.forward(1), reverse, reverse.forward(1)]


def generated_source(function: ca.Function) -> str:
    """Return the C source of function and its Hessian derivatives, as one library."""
    generator = ca.CodeGenerator(f'{function.name()}.c')
    for member in _hessian_set(function):
        generator.add(member)
    return str(generator.dump())


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _artefact_key(source: str, compiler_identity: str) -> str:
    digest = hashlib.sha256()
    for part in (_FORMAT, str(_FORMAT_VERSION), _casadi_version(), compiler_identity,
                 ' '.join(_FLAGS), source):
        digest.update(part.encode())
        digest.update(b'\0')
    return digest.hexdigest()


def artefact_paths(function: ca.Function, cache_dir: Path | None = None,
                   compiler: str | None = None) -> tuple[Path, Path]:
    """Return (library, manifest) where function's artefact lives (existing or not)."""
    chosen = compiler or c_compiler()
    if chosen is None:
        raise CompilerMissingError('no C compiler (gcc or cc, or $CC) on the PATH')
    key = _artefact_key(generated_source(function), _compiler_identity(chosen))
    return _paths(cache_dir or default_cache_dir(), function.name(), key)


def _paths(folder: Path, name: str, key: str) -> tuple[Path, Path]:
    stem = f'{name}_{key[:_KEY_LENGTH]}'
    return folder / f'{stem}.so', folder / f'{stem}.json'


def _why_refused(library: Path, manifest_path: Path, expected: dict[str, Any]) -> str | None:
    """Return why an existing artefact cannot be used, or None when it checks out."""
    try:
        manifest = json.loads(manifest_path.read_text())
    except FileNotFoundError:
        return 'its manifest is missing (an interrupted build?)'
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return f'its manifest {manifest_path.name} is unreadable ({err})'
    if not isinstance(manifest, dict):
        return f'its manifest {manifest_path.name} is not a manifest'
    for field in ('format', 'format_version', 'key', 'source_sha256', 'casadi_version',
                  'compiler', 'flags', 'function'):
        if manifest.get(field) != expected[field]:
            return (f'built for {field} {manifest.get(field)!r}, this process needs '
                    f'{expected[field]!r}')
    try:
        actual = _sha256(library.read_bytes())
    except FileNotFoundError:
        return 'the library is missing'
    except OSError as err:
        return f'the library is unreadable ({err})'
    if actual != manifest.get('library_sha256'):
        return 'the library does not match its recorded SHA-256 (damaged)'
    return None


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    with path.open('a') as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _compile(source: str, compiler: str, library: Path) -> bytes:
    """Compile source into a shared library in a scratch folder; return its bytes."""
    with tempfile.TemporaryDirectory(prefix='.build_', dir=library.parent) as scratch:
        c_file = Path(scratch) / 'source.c'
        so_file = Path(scratch) / 'library.so'
        c_file.write_text(source)
        try:
            done = subprocess.run([compiler, *_FLAGS, '-o', str(so_file), str(c_file)],
                                  capture_output=True, text=True, timeout=_COMPILE_TIMEOUT_S,
                                  check=False)
        except (OSError, subprocess.TimeoutExpired) as err:
            raise SolverError(f'compiling {library.name} with {compiler} failed: {err}'
                              ) from err
        if done.returncode != 0:
            raise SolverError(f'compiling {library.name} with {compiler} failed (exit '
                              f'{done.returncode}): {done.stderr.strip()[:2000]}')
        return so_file.read_bytes()


def compiled_function(function: ca.Function, *, cache_dir: Path | None = None,
                      compiler: str | None = None) -> ca.Function:
    """Return function compiled to C (with its Hessian derivatives), from the disk cache.

    Builds and stores the artefact when it is missing; refuses a damaged or mismatched one
    with a CompiledCodeWarning naming the file, and rebuilds it. Raises CompilerMissingError
    without a C compiler, SolverError when the compiler fails or the cache folder cannot be
    written.
    """
    chosen = compiler or c_compiler()
    if chosen is None:
        raise CompilerMissingError('no C compiler (gcc or cc, or $CC) on the PATH')
    identity = _compiler_identity(chosen)
    source = generated_source(function)
    key = _artefact_key(source, identity)
    folder = Path(cache_dir or default_cache_dir())
    name = function.name()
    library, manifest_path = _paths(folder, name, key)
    expected: dict[str, Any] = {
        'format': _FORMAT, 'format_version': _FORMAT_VERSION, 'key': key,
        'source_sha256': _sha256(source.encode()), 'casadi_version': _casadi_version(),
        'compiler': identity, 'flags': list(_FLAGS), 'function': name}
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SolverError(f'cannot create the compiled-code cache {folder}: {err}; set '
                          f'{CACHE_ENV} to a writable folder') from err
    with _locked(folder / f'{library.stem}.lock'):
        if library.exists() or manifest_path.exists():
            why = _why_refused(library, manifest_path, expected)
            if why is None:
                try:
                    return ca.external(name, str(library))
                except RuntimeError as err:
                    why = f'the library does not load ({str(err).strip()[:300]})'
            warnings.warn(f'{library}: cached compiled code refused, {why}; rebuilding it',
                          CompiledCodeWarning, stacklevel=2)
            manifest_path.unlink(missing_ok=True)
        binary = _compile(source, chosen, library)
        write_atomically(library, binary)
        manifest = {**expected, 'library_sha256': _sha256(binary)}
        write_atomically(manifest_path,
                          (json.dumps(manifest, indent=1, sort_keys=True) + '\n').encode())
    try:
        return ca.external(name, str(library))
    except RuntimeError as err:
        raise SolverError(f'{library}: freshly compiled library does not load: {err}') from err
