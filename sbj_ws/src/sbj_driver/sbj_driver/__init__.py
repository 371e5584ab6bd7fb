"""Hardware driver of the SBJ over CANopen."""

from __future__ import annotations
