"""The analysis knows every hop the nodes write, in the order of the path."""

from __future__ import annotations


def test_the_hops_of_the_analysis_are_the_constants_of_the_message() -> None:
    from sbj_analysis.trace import HOP_MEANINGS, HOPS
    from sbj_interfaces.msg import PathTrace

    constants = [v for k, v in vars(PathTrace).items() if k.isupper() and isinstance(v, str)]
    assert constants == list(HOPS)
    assert set(HOP_MEANINGS) == set(HOPS)
