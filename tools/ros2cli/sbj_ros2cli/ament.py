"""Ament index lookups: package prefixes and executables (pure, no ROS imports)."""

from __future__ import annotations

from collections.abc import Mapping
import os
from pathlib import Path
import sys

from .errors import MultipleExecutablesError, PackageNotFoundError

PACKAGES_RESOURCE = 'share/ament_index/resource_index/packages'


def prefixes(environ: Mapping[str, str] | None = None) -> list[Path]:
    """Return the install prefixes to search, in order.

    AMENT_PREFIX_PATH first, as ros2cli does. The PyPI wheels put the ament index under the venv
    without setting the variable, so the venv prefix comes last when it holds an index.
    """
    env = os.environ if environ is None else environ
    found = [Path(p) for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    venv = Path(sys.prefix)
    if sys.prefix != sys.base_prefix and (venv / PACKAGES_RESOURCE).is_dir() and venv not in found:
        found.append(venv)
    return found


def package_prefix(package: str, search: list[Path]) -> Path:
    """Return the first prefix whose ament index lists the package."""
    for prefix in search:
        if (prefix / PACKAGES_RESOURCE / package).is_file():
            return prefix
    raise PackageNotFoundError(package)


def executables(package: str, search: list[Path]) -> list[Path]:
    """List the executable files under <prefix>/lib/<package>, skipping dot folders."""
    base = package_prefix(package, search) / 'lib' / package
    paths: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith('.'))
        for filename in sorted(filenames):
            path = Path(dirpath, filename)
            if os.access(path, os.X_OK):
                paths.append(path)
    return paths


def executable(package: str, name: str, search: list[Path]) -> Path | None:
    """Return the package's executable called `name`; None when it has none."""
    matches = [p for p in executables(package, search) if p.name == name]
    if len(matches) > 1:
        raise MultipleExecutablesError([str(p) for p in matches])
    return matches[0] if matches else None


def share_directory(package: str, search: list[Path]) -> Path:
    """Return <prefix>/share/<package> of the package."""
    return package_prefix(package, search) / 'share' / package
