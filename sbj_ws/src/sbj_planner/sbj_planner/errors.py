"""Errors of the planner core."""

from __future__ import annotations


class PlannerError(Exception):
    """Base of the planner's errors."""


class TableFileError(PlannerError):
    """A table file is missing, corrupt, truncated or built for other parameters."""


class TableBuildError(PlannerError):
    """Neither problem (22) nor (27) solved for some grid entry."""


class SelectionError(PlannerError, ValueError):
    """A deviation or side that no table entry can answer."""


class ApproachError(PlannerError):
    """No approach from a measured peak to the first strike could be planned."""
