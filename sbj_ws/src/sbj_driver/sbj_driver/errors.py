"""The exceptions of the driver: one base class, one subclass per kind of failure."""

from __future__ import annotations


class DriverError(Exception):
    """Base of every error the driver raises on purpose."""


class DriverConfigError(DriverError, ValueError):
    """A driver setting is unusable; the message names it and says what to give instead."""


class BringUpError(DriverError, RuntimeError):
    """The drive or the encoder could not be brought up; the message says which step failed."""


class CycleError(DriverError, RuntimeError):
    """The CAN cycle is not running or cannot run."""


class HostError(DriverError, RuntimeError):
    """The process or thread that runs the CAN cycle failed or did not answer."""
