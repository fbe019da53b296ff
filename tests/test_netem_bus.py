"""The in-memory bus with the emulated links on its virtual clocks (the inproc path)."""

from __future__ import annotations

import pytest

from cosim.config import validate_scenario
from cosim.engines import inproc
from netem.bus import InMemoryBus
from netem.links import wire_bytes
from netem.messages import Candidate
from netem.settings import NetworkProfile
from netem.wire import payload_size
from tests.conftest import scenario_doc


def cand(j: int, k: int = 0, p: int = 0) -> Candidate:
    return Candidate(sender=j, k=k, p=p, codec=1, model=0, code=bytes(320))


def test_without_a_profile_delivery_is_immediate_and_lossless():
    bus = InMemoryBus()
    a, b = bus.endpoint(0), bus.endpoint(1)
    a.publish(cand(0))
    assert [m.sender for m in b.poll_candidates(1.0)] == [0] and b.now() == 0.0
    assert b.poll_candidates(0.5) == [] and b.now() == 0.5


def test_delay_and_bandwidth_on_virtual_time():
    prof = NetworkProfile(name="t", delay_ms=30.0, bandwidth_kbps=100.0)
    bus = InMemoryBus(prof, seed=1)
    a, b = bus.endpoint(0), bus.endpoint(1)
    a.advance_to(2.0)
    a.publish(cand(0, p=0))
    a.publish(cand(0, p=1))
    air = wire_bytes(payload_size(cand(0))) * 8 / 1e5
    b.advance_to(2.0)
    assert b.poll_candidates(0.001) == [] and b.now() == pytest.approx(2.001)
    got = b.poll_candidates(1.0)
    assert [m.p for m in got] == [0] and b.now() == pytest.approx(2.0 + air + 0.030)
    got = b.poll_candidates(1.0)
    assert [m.p for m in got] == [1] and b.now() == pytest.approx(2.0 + 2 * air + 0.030)


def test_loss_hits_one_receiver_not_all():
    bus = InMemoryBus(NetworkProfile(name="t", loss={"model": "bernoulli", "rate": 0.3}), seed=4)
    eps = [bus.endpoint(i) for i in range(3)]
    n = 3000
    for k in range(n):
        eps[0].publish(cand(0, k=k))
    got1 = {m.k for m in eps[1].poll_candidates(0.0)}
    got2 = {m.k for m in eps[2].poll_candidates(0.0)}
    assert abs(len(got1) / n - 0.7) < 0.04 and abs(len(got2) / n - 0.7) < 0.04
    assert got1 != got2
    assert abs(len(got1 & got2) / n - 0.49) < 0.04  # independent per receiver


def test_shared_medium_serialises_all_endpoints():
    prof = NetworkProfile(name="t", shared_medium={"capacity_kbps": 100.0, "airtime_overhead_us": 0.0})
    bus = InMemoryBus(prof, seed=0)
    eps = [bus.endpoint(i) for i in range(3)]
    eps[0].publish(cand(0))
    eps[1].publish(cand(1))
    air = wire_bytes(payload_size(cand(0))) * 8 / 1e5
    # 0 -> {1, 2}: two unicast copies; then 1 -> {0, 2} waits for them
    eps[2].poll_candidates(1.0)
    t_first = eps[2].now()
    assert t_first == pytest.approx(2 * air)  # agent 2 is the second copy of 0's sample
    eps[0].poll_candidates(1.0)
    assert eps[0].now() == pytest.approx(3 * air)


@pytest.mark.slow
def test_inproc_engine_with_lossy_bus_and_no_wait():
    """The engine's agents over the emulated 10 % loss, on virtual time: converges, ~90 % received."""
    s = validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"},
                                       network="bernoulli_10", policy={"name": "no-wait"}, duration_s=100))
    rec = inproc.run_inproc(s)
    sm = rec.summary()
    assert sm["complete"] and sm["final_cost"] <= 1e-10
    assert abs(sm["received_fraction"] - 0.9) <= 0.02
    assert sum(a["deadline_misses"] for a in sm["agents"]) > 0


@pytest.mark.slow
def test_inproc_engine_waiting_over_a_lossy_network_repeats_lost_candidates():
    """wait + 10 % loss on inproc: every awaited message arrives (as repeats), ~1/9 of sends repeated."""
    s = validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"},
                                       network="bernoulli_10", policy={"name": "wait"}, duration_s=50))
    sm = inproc.run_inproc(s).summary()
    assert sm["complete"] and sm["received_fraction"] == 1.0
    sent = sm["messages_sent"]
    resends = sum(a["resends"] for a in sm["agents"])
    # each copy is lost with p = 0.1: expected repeats per send p / (1 - p)
    expected = sent * 0.1 / 0.9
    assert abs(resends - expected) <= 4 * (sent * 0.1 / 0.81) ** 0.5


def test_repeats_stop_after_max_repeats():
    bus = InMemoryBus(NetworkProfile(name="t", loss={"model": "bernoulli", "rate": 1.0 - 1e-12}), seed=0,
                      repeat_s=0.02, max_repeats=5)
    eps = [bus.endpoint(i) for i in range(2)]
    eps[0].publish(cand(0))
    assert eps[1].poll_candidates(10.0) == [] and eps[0].repeats == 5
