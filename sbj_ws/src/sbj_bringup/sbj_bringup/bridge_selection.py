"""What the Foxglove bridge forwards, and with which QoS it subscribes: pure rules."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
import re

#: Interfaces every node carries for the ROS tools: not worth a button in the app.
INFRASTRUCTURE_PACKAGES = ('rcl_interfaces/', 'type_description_interfaces/')


class PatternError(ValueError):
    """A whitelist entry is not a regular expression; the message names the entry."""


def compile_patterns(parameter: str, patterns: Sequence[str]) -> list[re.Pattern[str]]:
    """Compile a whitelist parameter's regular expressions, naming a bad one."""
    compiled = []
    for pattern in patterns:
        try:
            compiled.append(re.compile(pattern))
        except re.error as err:
            raise PatternError(f'{parameter}: {pattern!r} is not a regular expression '
                               f'({err}); give Python regular expressions such as '
                               "'^/sbj/.*'") from err
    return compiled


def selected(name: str, patterns: Iterable[re.Pattern[str]]) -> bool:
    """Say whether a full-match of some pattern admits the name."""
    return any(pattern.fullmatch(name) for pattern in patterns)


def bridged_service(name: str, types: Sequence[str], patterns: Iterable[re.Pattern[str]]
                    ) -> bool:
    """Say whether a service is offered to the app: admitted, one type, not infrastructure."""
    return (len(types) == 1 and not types[0].startswith(INFRASTRUCTURE_PACKAGES)
            and selected(name, patterns))


@dataclass(frozen=True)
class EndpointQos:
    """What the bridge needs of a QoS: a publisher's offer, or its own subscription."""

    reliable: bool
    transient_local: bool
    depth: int


#: The subscription keeps at least this many messages: 0.25 s of joint states at 200 Hz,
#: between two drains of the bridge even when its process is starved for a while.
MIN_DEPTH = 50


def subscription_qos(publishers: Sequence[EndpointQos]) -> EndpointQos:
    """Return the QoS that matches every publisher and asks no more than each offers.

    Reliable and transient local only if every publisher offers it (a best-effort or
    volatile publisher would not match otherwise); as deep as the deepest publisher, so that a
    latched topic's whole history arrives.
    """
    if not publishers:
        return EndpointQos(reliable=True, transient_local=False, depth=MIN_DEPTH)
    return EndpointQos(
        reliable=all(p.reliable for p in publishers),
        transient_local=all(p.transient_local for p in publishers),
        depth=max(MIN_DEPTH, *(p.depth for p in publishers)))
