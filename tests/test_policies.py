"""Communication policies (paper section 5.3) over a scripted source on a virtual clock."""

from __future__ import annotations

import pytest

from agents.policies import CommunicationTimeout, NoWaitPolicy, WaitPolicy, make_policy
from agents.settings import ControllerSettings, PolicySettings
from netem.messages import Candidate
from tests.scripted import Script


def cand(j: int, k: int, p: int) -> Candidate:
    return Candidate(sender=j, k=k, p=p, codec=1, model=0, code=b"")


def gather(pol, k, p, peers, inbox, src: Script, started=None):
    """One gather of ``pol`` on the scripted candidate arrivals of ``src``; the own re-sends are recorded."""
    own = cand(0, k, p)
    src.run(pol.gather(k, p, peers, inbox, src.now, own, src.now() if started is None else started))


def script(arrivals) -> Script:
    return Script({"candidate": arrivals})


CTRL = ControllerSettings()  # δt = 0.25 s, p̄ = 3


def test_wait_takes_the_awaited_message_and_keeps_a_newer_one_of_the_same_batch():
    """(k, p) and (k, p+1) of a peer in one batch: (k, p) now, (k, p+1) at the next iteration."""
    pol = WaitPolicy(PolicySettings(name="wait"))
    src = script([(0.001, cand(1, 0, 0)), (0.001, cand(1, 0, 1))])
    inbox: dict = {}
    gather(pol, 0, 0, [1], inbox, src, started=0.0)
    assert (inbox[1].k, inbox[1].p) == (0, 0)
    polls = src.receives
    gather(pol, 0, 1, [1], inbox, src, started=src.now())
    assert (inbox[1].k, inbox[1].p) == (0, 1) and src.receives == polls  # held from the batch
    assert pol.stats.resends == 0


def test_a_peer_overtaking_another_does_not_change_what_is_used():
    """Peer 1's (0, 1) arrives before peer 2's (0, 0): iteration 0 still uses 1's (0, 0)."""
    pol = WaitPolicy(PolicySettings(name="wait"))
    src = script([(0.001, cand(1, 0, 0)), (0.002, cand(1, 0, 1)), (0.003, cand(2, 0, 0)),
                  (0.004, cand(2, 0, 1))])
    inbox: dict = {}
    gather(pol, 0, 0, [1, 2], inbox, src, started=0.0)
    assert [(inbox[j].k, inbox[j].p) for j in (1, 2)] == [(0, 0), (0, 0)]
    gather(pol, 0, 1, [1, 2], inbox, src, started=src.now())
    assert [(inbox[j].k, inbox[j].p) for j in (1, 2)] == [(0, 1), (0, 1)]


def test_no_wait_at_the_deadline_uses_the_newest_when_the_awaited_is_missing():
    pol = NoWaitPolicy(PolicySettings(name="no-wait", deadline_s=0.05), CTRL)
    src = script([(0.001, cand(1, 0, 2)), (0.001, cand(2, 0, 0))])  # 1's (0, 0) and (0, 1) lost
    inbox: dict = {}
    gather(pol, 0, 0, [1, 2], inbox, src, started=0.0)
    assert inbox[1].p == 2 and inbox[2].p == 0 and pol.stats.deadline_misses == 0


def test_wait_uses_a_newer_message_when_it_comes_first():
    pol = WaitPolicy(PolicySettings(name="wait"))
    src = script([(0.002, cand(1, 0, 2))])  # (0, 1) was lost, (0, 2) arrives
    inbox: dict = {}
    gather(pol, 0, 1, [1], inbox, src, started=0.0)
    assert inbox[1].p == 2


def test_wait_resends_every_R_ms_and_times_out_naming_the_missing():
    pol = WaitPolicy(PolicySettings(name="wait", resend_ms=20.0, max_wait_s=0.1))
    src = script([(0.001, cand(1, 0, 0))])
    with pytest.raises(CommunicationTimeout, match=r"robots \[2\]"):
        gather(pol, 0, 0, [1, 2], {}, src, started=0.0)
    sent = [t for t, _ in src.sent_on("candidate")]
    assert len(sent) == pol.stats.resends == 4  # at 20, 40, 60, 80 ms (100 ms gives up)
    assert sent == pytest.approx([0.02, 0.04, 0.06, 0.08])


def test_wait_recovers_when_the_resend_brings_the_message():
    pol = WaitPolicy(PolicySettings(name="wait", resend_ms=20.0))
    src = script([(0.045, cand(1, 3, 0))])
    inbox: dict = {}
    gather(pol, 3, 0, [1], inbox, src, started=0.0)
    assert inbox[1].k == 3 and src.now() == pytest.approx(0.045) and pol.stats.resends == 2


def test_no_wait_deadline_is_dt_over_iterations_and_counts_misses():
    pol = make_policy(PolicySettings(name="no-wait"), CTRL)
    assert isinstance(pol, NoWaitPolicy) and pol.deadline_s == pytest.approx(0.25 / 3)
    src = script([(0.2, cand(1, 0, 0))])  # too late for the deadline
    inbox: dict = {}
    gather(pol, 0, 0, [1], inbox, src, started=0.0)
    assert 1 not in inbox and pol.stats.deadline_misses == 1
    assert src.now() == pytest.approx(0.25 / 3)
    # in time: no miss, returns as soon as complete
    pol2 = NoWaitPolicy(PolicySettings(name="no-wait"), CTRL)
    src2 = script([(0.01, cand(1, 0, 0)), (0.02, cand(2, 0, 0))])
    inbox2: dict = {}
    gather(pol2, 0, 0, [1, 2], inbox2, src2, started=0.0)
    assert set(inbox2) == {1, 2} and pol2.stats.deadline_misses == 0 and src2.now() == pytest.approx(0.02)


def test_messages_of_earlier_steps_are_discarded_and_counted():
    pol = NoWaitPolicy(PolicySettings(name="no-wait", deadline_s=0.05), CTRL)
    src = script([(0.0, cand(1, 4, 2)), (0.001, cand(1, 5, 0))])
    inbox: dict = {}
    gather(pol, 5, 0, [1], inbox, src, started=0.0)
    assert (inbox[1].k, inbox[1].p) == (5, 0) and pol.stats.late == 1


def test_older_duplicate_never_replaces_a_newer_message():
    pol = WaitPolicy(PolicySettings(name="wait"))
    src = script([(0.0, cand(1, 0, 2)), (0.001, cand(1, 0, 1))])  # a late re-send of (0, 1) after (0, 2)
    inbox: dict = {}
    gather(pol, 0, 1, [1], inbox, src, started=0.0)
    assert inbox[1].p == 2
    gather(pol, 0, 2, [1], inbox, src, started=src.now())
    assert inbox[1].p == 2


def test_after_skipped_steps_old_held_messages_are_not_used():
    pol = NoWaitPolicy(PolicySettings(name="no-wait", deadline_s=0.01), CTRL)
    src = script([(0.0, cand(1, 3, 1)), (0.0, cand(1, 3, 2))])
    inbox: dict = {}
    gather(pol, 3, 0, [1], inbox, src, started=0.0)  # takes (3, 2), holds none older
    assert inbox[1].p == 2
    gather(pol, 9, 0, [1], inbox, src, started=src.now())  # jumped to step 9
    assert inbox[1].k == 3 and pol.stats.deadline_misses == 1  # nothing new: the agent counts it missing


def test_a_later_steps_message_waits_for_its_step():
    pol = NoWaitPolicy(PolicySettings(name="no-wait", deadline_s=0.01), CTRL)
    src = script([(0.0, cand(1, 4, 0))])  # this agent lags: the peer is already at step 4
    inbox: dict = {1: cand(1, 3, 0)}
    gather(pol, 3, 1, [1], inbox, src, started=0.0)
    assert (inbox[1].k, inbox[1].p) == (3, 0)  # nothing new for step 3
    gather(pol, 4, 0, [1], inbox, src, started=src.now())
    assert (inbox[1].k, inbox[1].p) == (4, 0) and pol.stats.deadline_misses == 0

