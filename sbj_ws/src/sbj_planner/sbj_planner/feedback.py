"""How a measured deviation becomes a paddle transition: the three feedback modes.

- nearest: the paper's (29), the table entry nearest to the deviation;
- interpolated: bilinear between the four table entries around it (beyond the paper);
- online: (27) solved for the deviation itself (sbj_planner.online); when that solve misses
  its deadline the table's interpolated entry is used, and when that is late too, the nominal
  transition (22).

One type for the commander, the offline loop and the table server, so a mode name means the
same thing everywhere and a wrong one is refused with the valid ones named.
"""

from __future__ import annotations

import enum

from sbj_planner.errors import PlannerError


class FeedbackError(PlannerError, ValueError):
    """A feedback mode name that is not one of Feedback's."""


class Feedback(enum.Enum):
    """A feedback mode; the value is the name users type (`-p feedback:=online`)."""

    NEAREST = 'nearest'
    INTERPOLATED = 'interpolated'
    ONLINE = 'online'

    @classmethod
    def parse(cls, name: str | Feedback) -> Feedback:
        """Return the mode of a name; an empty name is the paper's nearest."""
        if isinstance(name, Feedback):
            return name
        if name == '':
            return cls.NEAREST
        try:
            return cls(name)
        except ValueError:
            raise FeedbackError(f'feedback must be one of {", ".join(FEEDBACK_NAMES)}, got '
                                f'{name!r}') from None

    @property
    def table_mode(self) -> Feedback:
        """Return the mode the table answers in: online falls back to interpolated entries."""
        return Feedback.INTERPOLATED if self is Feedback.ONLINE else self

    @property
    def interpolates(self) -> bool:
        """Say whether a table answer in this mode interpolates between entries."""
        return self.table_mode is Feedback.INTERPOLATED


#: The names users type, in the order the docs list them.
FEEDBACK_NAMES: tuple[str, ...] = tuple(mode.value for mode in Feedback)
