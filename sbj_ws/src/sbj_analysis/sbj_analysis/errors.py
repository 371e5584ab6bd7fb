"""The exceptions of the analysis: one base class, one subclass per kind of failure."""

from __future__ import annotations


class AnalysisError(Exception):
    """Base of every error the analysis raises on purpose; the message says what to do."""


class BagError(AnalysisError):
    """The path is not a readable bag (missing, not a bag, unreadable storage)."""


class DataError(AnalysisError):
    """The bag lacks what an analysis cannot do without (e.g. no /sbj/joint_states)."""


class IdentificationError(AnalysisError):
    """The identification runs are unusable or the fit did not converge."""
