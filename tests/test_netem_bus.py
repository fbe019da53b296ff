"""The virtual bus: every loop of a run on one virtual clock, through one network (the inproc engine)."""

from __future__ import annotations

import pytest

from cosim.config import validate_scenario
from cosim.engines import inproc
from netem.bus import BusDeadlock, VirtualBus
from netem.io import Receive, Send
from netem.links import wire_bytes
from netem.messages import Candidate
from netem.network import Network
from netem.settings import NetworkProfile
from netem.topology import Roster
from netem.wire import payload_size
from tests.conftest import scenario_doc


def cand(j: int, k: int = 0, p: int = 0) -> Candidate:
    return Candidate(sender=j, k=k, p=p, codec=1, model=0, code=bytes(320))


def sender(msgs, at=0.0):
    """A loop that waits until ``at``, sends each message, then returns."""
    if at:
        yield Receive("nothing", at)
    for m in msgs:
        yield Send("candidate", m)


def receiver(bus, log, until):
    """A loop that records (virtual time, k) of every candidate until ``until``."""
    while bus.now < until:
        for m in (yield Receive("candidate", until - bus.now)):
            log.append((bus.now, m.k))


def test_an_ideal_bus_delivers_at_the_instant_of_sending_in_order():
    bus = VirtualBus(Roster(2, 0))
    log = []
    bus.spawn("agent0", sender([cand(0, k) for k in range(3)], at=0.5))
    bus.spawn("agent1", receiver(bus, log, 1.0))
    bus.run("agent1")
    assert log == [(0.5, 0), (0.5, 1), (0.5, 2)] and bus.now == 1.0
    assert bus.sent[("agent0", "candidate")] == 3


def test_delay_and_bandwidth_on_one_virtual_clock():
    prof = NetworkProfile(name="t", delay_ms=30.0, bandwidth_kbps=100.0)
    bus = VirtualBus(Roster(2, 0), Network(prof, 1, Roster(2, 0), dt=0.25))
    log = []
    bus.spawn("agent0", sender([cand(0, k) for k in range(2)], at=2.0))
    bus.spawn("agent1", receiver(bus, log, 3.0))
    bus.run("agent1")
    air = wire_bytes(payload_size(cand(0))) * 8 / 1e5
    assert [t for t, _ in log] == pytest.approx([2.0 + air + 0.030, 2.0 + 2 * air + 0.030])


def test_a_wait_ends_at_its_timeout_when_nothing_comes():
    bus = VirtualBus(Roster(2, 0))
    got = []

    def waiter():
        got.append((yield Receive("candidate", 0.25)))
        got.append(bus.now)

    bus.spawn("agent0", waiter())
    bus.run("agent0")
    assert got == [[], 0.25]


def test_unbounded_waits_with_nothing_in_flight_are_a_deadlock_not_a_hang():
    bus = VirtualBus(Roster(2, 0))

    def forever():
        yield Receive("candidate", float("inf"))

    bus.spawn("agent0", forever())
    with pytest.raises(BusDeadlock, match="without a bound"):
        bus.run("agent0")


def test_a_resent_sample_does_not_alter_the_copy_already_delivered():
    bus = VirtualBus(Roster(2, 0))
    m = cand(0)
    seen = []
    bus.taps.append(lambda topic, src, msg: seen.append(msg))
    bus.spawn("agent0", sender([m, m]))
    bus.spawn("agent1", receiver(bus, [], 0.1))
    bus.run("agent1")
    assert [s.seq for s in seen] == [0, 1] and seen[0] is not seen[1]


@pytest.mark.slow
def test_inproc_engine_with_lossy_network_and_no_wait():
    """The engine's agents over 10 % loss, on virtual time: converges, ~90 % received."""
    s = validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"},
                                       network="bernoulli_10", policy={"name": "no-wait"}, duration_s=100))
    sm = inproc.run_inproc(s).summary()
    assert sm["complete"] and sm["final_cost"] <= 1e-10
    assert abs(sm["received_fraction"] - 0.9) <= 0.02
    assert sum(a["deadline_misses"] for a in sm["agents"]) > 0
    lost = sm["network"]["topics"]["candidate"]["lost"]
    assert abs(lost / sm["network"]["topics"]["candidate"]["packets"] - 0.1) <= 0.02


@pytest.mark.slow
def test_inproc_engine_waiting_over_a_lossy_network_resends_from_the_sender():
    """wait + 10 % loss on inproc: no iteration goes on without a message of the peer; the re-sends
    are the agents' own, as on DDS (every R ms while a peer's message is missing). As on the paper's
    hardware (section 5.3) a few awaited messages are skipped even when waiting: the peer's next one
    got through first and is used instead."""
    s = validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"},
                                       network="bernoulli_10", policy={"name": "wait"}, duration_s=50))
    sm = inproc.run_inproc(s).summary()
    assert sm["complete"] and sm["final_cost"] <= 1e-8
    assert all(a["missing"] == 0 and a["deadline_misses"] == 0 for a in sm["agents"])
    assert all(a["received"] + a["newer_used"] == a["expected"] for a in sm["agents"])
    assert 0.9 <= sm["received_fraction"] < 1.0
    resends = sum(a["resends"] for a in sm["agents"])
    # a wait ends when the peer's candidate got through: each lost copy costs re-sends of the peer
    assert resends >= sm["network"]["topics"]["candidate"]["lost"] * 0.5 > 0
    assert sum(a["input_resends"] for a in sm["agents"]) > 0  # lost inputs re-sent while waiting for poses


def test_a_loop_that_polls_without_ever_waiting_is_named_not_spun_forever():
    bus = VirtualBus(Roster(2, 0))

    def busy():
        while True:
            yield Receive("pose", 0.0)

    bus.spawn("agent0", busy())
    with pytest.raises(BusDeadlock, match="agent0 polls 'pose' without waiting"):
        bus.run("agent0")


def test_the_first_pose_wait_of_a_lossy_run_waits_instead_of_spinning(paper_exact):
    """Before the first step nothing can be re-sent; the wait must still pass virtual time."""
    from cosim.wiring import make_agent_loop

    s = paper_exact.model_copy(update={"network": NetworkProfile(name="l", loss={"model": "bernoulli", "rate": 0.5})})
    bus = VirtualBus(Roster(2, 0))
    lp = make_agent_loop(s, 0, bus.clock)
    lp.first_pose_timeout_s = 1.0
    bus.spawn("agent0", lp.run())
    with pytest.raises(Exception, match="no complete poses of step 0 within 1 s"):
        bus.run("agent0")
    assert bus.now == pytest.approx(1.0)
