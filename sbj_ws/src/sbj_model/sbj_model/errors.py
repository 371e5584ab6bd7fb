"""The exceptions of the SBJ model: one base class, one subclass per kind of failure."""

from __future__ import annotations


class ModelError(Exception):
    """Base of every error the SBJ model raises on purpose."""


class ParameterError(ModelError, ValueError):
    """A parameter set or parameter file is unusable; the message names the key."""


class InfeasibleAmplitudeError(ModelError, ValueError):
    """The model cannot juggle at the requested amplitude; `constraint` names the failing one."""

    def __init__(self, message: str, *, constraint: str) -> None:
        super().__init__(message)
        self.constraint = constraint


class SolverError(ModelError, RuntimeError):
    """A numerical solver (NLP, ODE, quadrature) failed where it is expected to succeed."""
