"""Errors of the ros2 command: each carries the line stock ros2cli prints before exiting 1."""

from __future__ import annotations


class Ros2CliError(Exception):
    """A failure reported to the user as one message on stderr, exit code 1."""


class PackageNotFoundError(Ros2CliError):
    """No ament index entry for the package."""

    def __init__(self, package: str) -> None:
        super().__init__(f"Package '{package}' not found")
        self.package = package


class MultipleExecutablesError(Ros2CliError):
    """More than one executable of the package has the requested name."""

    def __init__(self, paths: list[str]) -> None:
        super().__init__('\n- '.join(['Multiple executables found:', *paths]))
        self.paths = paths


class TypeNotFoundError(Ros2CliError):
    """An interface type string names no importable Python type."""
