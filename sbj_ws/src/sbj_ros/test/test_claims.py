"""The role claims' rule: of two claims of one role exactly the older keeps it."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st
from sbj_ros.claims import Claim, keeps_role, refusal

claims = st.builds(Claim, role=st.sampled_from(['/sbj/plant', '/sbj/commander']),
                   node=st.sampled_from(['/sbj/sim', '/sbj/driver', '/sbj/commander']),
                   host=st.sampled_from(['a', 'b']), pid=st.integers(1, 5),
                   token=st.text('0123456789abcdef', min_size=1, max_size=3),
                   started_ns=st.integers(0, 3))


@given(claims, claims)
def test_of_two_claims_of_one_role_exactly_one_keeps_it(a: Claim, b: Claim) -> None:
    if a.role != b.role or a.token == b.token:
        assert keeps_role(a, b) and keeps_role(b, a)
    else:
        assert keeps_role(a, b) != keeps_role(b, a)
        older = a if a.order() < b.order() else b
        assert keeps_role(older, b if older is a else a)


def test_the_older_keeps_the_role_and_the_newer_is_told_who_holds_it() -> None:
    sim = Claim('/sbj/plant', '/sbj/sim', 'lab-pc', 4242, 'aa', 1_000_000_000_000_000_000)
    driver = Claim('/sbj/plant', '/sbj/driver', 'lab-pc', 4243, 'bb', sim.started_ns + 1)
    assert keeps_role(sim, driver)
    assert not keeps_role(driver, sim)
    sentence = refusal(driver, sim)
    assert sentence.startswith('/sbj/sim (pid 4242 on lab-pc, up since ')
    assert 'already running as a plant (simulator or driver)' in sentence
    assert 'kill -INT 4242' in sentence
    commander = Claim('/sbj/commander', '/sbj/commander', 'lab-pc', 7, 'cc', 0)
    assert keeps_role(driver, commander)  # another role
    assert 'already running as /sbj/commander' in refusal(commander, commander)
