"""The emulated network's pure link models: sizes, loss, delay, capacity, shared medium.

Expectations are analytic (header sums, airtime = bits / rate, stationary
Markov loss) or statistical with binomial bounds; no DDS, no clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from cosim.config import ConfigError, validate_scenario
from netem.dds_types import to_idl
from netem.links import FRAGMENT_BYTES, Link, Medium, Server, derive_seed, packets_of, wire_bytes
from netem.messages import Candidate, Input, Pose
from netem.network import Network
from netem.settings import NetworkProfile, SharedMedium
from netem.topology import Roster
from netem.wire import payload_size
from tests.conftest import ROOT, scenario_doc


def profile(**kw) -> NetworkProfile:
    return NetworkProfile.model_validate({"name": "t", **kw})


def binomial_ok(k: int, n: int, p: float, sigmas: float = 5.0) -> bool:
    return abs(k - n * p) <= sigmas * math.sqrt(n * p * (1 - p)) + 1


# -- sizes --------------------------------------------------------------------------------------------
def test_wire_bytes_adds_the_measured_headers_per_packet():
    # RTPS 56 + heartbeat 32 + UDP 8 + IPv4 20 = 116 per packet (docs/wire.md)
    assert wire_bytes(364) == 364 + 116
    assert wire_bytes(364, reliable=False) == 364 + 84
    assert wire_bytes(364, mac_overhead_bytes=38) == 364 + 154
    big = 3 * FRAGMENT_BYTES + 1
    assert packets_of(big) == 4 and wire_bytes(big) == big + 4 * 116


def test_payload_size_is_the_serialized_size():
    """The emulation charges what cyclonedds' own serializer puts on the wire."""
    c = Candidate(sender=1, k=3, p=2, codec=1, model=7, code=bytes(320))
    assert payload_size(c) == len(to_idl(c).serialize()) == 352
    c2 = Candidate(sender=0, k=0, p=0, codec=6, model=2**32 - 1, code=bytes(7))
    assert payload_size(c2) == len(to_idl(c2).serialize()) != payload_size(c)
    for m in (Pose(robot=0, k=1, x=1.0, y=2.0, theta=3.0), Input(robot=1, k=2, v=0.1, omega=0.2, cost=3.0)):
        assert payload_size(m) == len(to_idl(m).serialize())


# -- loss ---------------------------------------------------------------------------------------------
def test_bernoulli_rate_and_seeded_reproducibility():
    pr = profile(loss={"model": "bernoulli", "rate": 0.1})
    n = 20000
    a = Link(pr, 7, "candidate", "agent0", "agent1")
    drops_a = [a.transmit(i * 1e-3, 100) is None for i in range(n)]
    assert binomial_ok(sum(drops_a), n, 0.1)
    again = Link(pr, 7, "candidate", "agent0", "agent1")
    assert [again.transmit(i * 1e-3, 100) is None for i in range(n)] == drops_a
    other = Link(pr, 7, "candidate", "agent0", "agent2")  # another receiver: independent draws
    drops_o = [other.transmit(i * 1e-3, 100) is None for i in range(n)]
    both = sum(x and y for x, y in zip(drops_a, drops_o))
    assert binomial_ok(both, n, 0.01)
    assert drops_o != drops_a


def test_gilbert_elliott_stationary_rate_and_burst_length():
    ge = {"model": "gilbert_elliott", "p_good_bad": 0.02, "p_bad_good": 0.25, "loss_good": 0.0, "loss_bad": 1.0}
    pr = profile(loss=ge)
    assert pr.loss.mean_rate == pytest.approx(0.02 / 0.27)
    ln = Link(pr, 3, "candidate", "agent0", "agent1")
    n = 200000
    lost = np.array([ln.transmit(i * 1e-4, 100) is None for i in range(n)])
    assert abs(lost.mean() - pr.loss.mean_rate) < 0.01
    # with loss_bad = 1 and loss_good = 0 a burst is a stay in the bad state: geometric, mean 1/p_bad_good
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]])))
    bursts = edges[1::2] - edges[::2]
    assert abs(bursts.mean() - 1 / 0.25) < 0.25
    # and much burstier than Bernoulli at the same rate
    assert bursts.mean() > 2.5


def test_invalid_profiles_name_the_problem():
    with pytest.raises(ValidationError, match="bandwidth_kbps"):
        profile(bandwidth_kbps=100, shared_medium={"capacity_kbps": 1000})
    with pytest.raises(ValidationError, match="p_good_bad"):
        profile(loss={"model": "gilbert_elliott", "p_good_bad": 0.0, "p_bad_good": 0.0})
    with pytest.raises(ValidationError, match="rate"):
        profile(loss={"model": "bernoulli", "rate": 1.5})
    with pytest.raises(ValidationError, match="delay_msec"):
        profile(delay_msec=3)


# -- delay, jitter, order -----------------------------------------------------------------------------
def test_fixed_delay_and_uniform_jitter_bounds():
    ln = Link(profile(delay_ms=20.0), 0, "pose", "sim", "agent0")
    assert ln.transmit(1.0, 100) == pytest.approx(1.020)
    jl = Link(profile(delay_ms=20.0, jitter_ms=5.0, reorder=True), 0, "pose", "sim", "agent0")
    lat = np.array([jl.transmit(float(i), 100) - i for i in range(5000)])
    assert lat.min() >= 0.015 - 1e-12 and lat.max() <= 0.025 + 1e-12
    assert abs(lat.mean() - 0.020) < 0.0003  # uniform ±5 ms: std of the mean ~41 µs
    assert lat.std() == pytest.approx(0.005 / math.sqrt(3), rel=0.05)


def test_links_stay_fifo_unless_reorder():
    fifo = Link(profile(delay_ms=10.0, jitter_ms=8.0), 1, "candidate", "agent0", "agent1")
    t = [fifo.transmit(i * 1e-3, 100) for i in range(2000)]
    assert all(b >= a for a, b in zip(t, t[1:]))
    free = Link(profile(delay_ms=10.0, jitter_ms=8.0, reorder=True), 1, "candidate", "agent0", "agent1")
    t = [free.transmit(i * 1e-3, 100) for i in range(2000)]
    assert any(b < a for a, b in zip(t, t[1:]))


# -- capacity -----------------------------------------------------------------------------------------
def test_bandwidth_cap_spaces_packets_by_their_airtime():
    rate_kbps, wire = 400.0, 480
    ln = Link(profile(bandwidth_kbps=rate_kbps), 0, "candidate", "agent0", "agent1")
    air = wire * 8 / (rate_kbps * 1e3)
    t = [ln.transmit(0.0, wire) for _ in range(50)]  # a burst at t = 0
    assert np.allclose(np.diff(t), air) and t[0] == pytest.approx(air)
    # throughput of the burst is the cap
    assert (len(t) - 1) * wire * 8 / (t[-1] - t[0]) == pytest.approx(rate_kbps * 1e3)
    # below the cap nothing waits
    calm = Link(profile(bandwidth_kbps=rate_kbps, delay_ms=5.0), 0, "candidate", "agent0", "agent1")
    assert calm.transmit(1.0, wire) == pytest.approx(1.0 + air + 0.005)
    assert calm.transmit(2.0, wire) == pytest.approx(2.0 + air + 0.005)


def test_queue_limit_tail_drops():
    ln = Link(profile(bandwidth_kbps=100.0, queue_packets=5), 0, "candidate", "agent0", "agent1")
    out = [ln.transmit(0.0, 1000) for _ in range(20)]
    delivered = [t for t in out if t is not None]
    assert len(delivered) == 6  # one in service + 5 waiting
    assert ln.stats.queue_dropped == 14 and ln.stats.delivered == 6
    # once the queue drained, packets pass again
    assert ln.transmit(10.0, 1000) is not None


def test_server_counts_waiting_packets_only():
    s = Server(8000.0, queue_packets=1)  # 1 byte per ms
    assert s.serve(0.0, 10) == pytest.approx(0.010)  # in service
    assert s.serve(0.0, 10) == pytest.approx(0.020)  # waits
    assert s.serve(0.0, 10) is None  # queue full
    assert s.serve(0.0105, 10) == pytest.approx(0.030)  # the second one started: room again


# -- shared medium ------------------------------------------------------------------------------------
def test_shared_medium_unicast_copies_and_saturation():
    sm = SharedMedium(capacity_kbps=1000.0, airtime_overhead_us=100.0)
    med = Medium(sm, None)
    wire = 500
    air = wire * 8 / 1e6 + 100e-6
    first, spacing = med.occupy(0.0, wire, receivers=3)
    assert [first + r * spacing for r in range(3)] == pytest.approx([air, 2 * air, 3 * air])
    # the next sender waits for all three copies
    assert med.occupy(0.0, wire, receivers=1)[0] == pytest.approx(4 * air)
    multi = Medium(SharedMedium(capacity_kbps=1000.0, multicast=True), None)
    first, spacing = multi.occupy(0.0, wire, receivers=3)
    assert spacing == 0.0 and first == pytest.approx(wire * 8 / 1e6)


def sample(src: int, k: int = 0, n: int = 352):
    """A candidate of robot ``src`` whose serialized size is ``n`` bytes."""
    return Candidate(sender=src, k=k, p=0, codec=1, model=0, code=bytes(n - 32))


def all_deliveries(net: Network) -> list:
    out = []
    while (nxt := net.next_time()) is not None:
        out += net.run_until(nxt)
    return out


def test_the_shared_medium_is_one_picture_for_every_sender_and_receiver():
    """Two senders offering 60 % of the capacity each, one copy per receiver: the medium carries exactly
    its capacity, one transmission at a time, whoever sends and whoever receives."""
    pr = profile(shared_medium={"capacity_kbps": 100.0})
    net = Network(pr, 0, Roster(3, 0), dt=0.25)
    payload = 500 - 116
    air = 500 * 8 / 1e5
    period = 2 * air / 0.6  # each sample goes out twice (to the two other agents)
    for i in range(300):
        for src in (0, 1):
            net.send(i * period, "candidate", f"agent{src}", sample(src, n=payload), payload)
    got = all_deliveries(net)
    times = np.array(sorted(d.t for d in got))
    assert len(got) == 1200 and np.all(np.diff(times) >= air - 1e-9)
    assert (len(times) - 1) * 500 * 8 / (times[-1] - times[0]) == pytest.approx(1e5, rel=0.01)
    st = net.stats()
    assert st["medium"]["samples"] == 600 and st["topics"]["candidate"]["delivered"] == 1200


def test_deliveries_come_out_in_time_order_and_topics_outside_the_profile_pass_through():
    net = Network(profile(delay_ms=50.0, topics=["candidate"]), 0, Roster(2, 0), dt=0.25)
    net.send(1.0, "candidate", "agent1", sample(1), 352)
    net.send(1.0, "pose", "sim", Pose(robot=0, k=4, x=0.0, y=0.0, theta=0.0), 40)
    assert net.next_time() == 1.0
    first = net.run_until(2.0)
    assert [(d.topic, d.dst, d.t) for d in first] == [("pose", "agent0", 1.0), ("pose", "agent1", 1.0)]
    assert net.run_until(1.04) == []  # not yet
    late = net.run_until(2.0)
    assert [(d.dst, d.t) for d in late] == [("agent0", pytest.approx(1.05))]


def test_per_link_overrides_and_event_windows_in_simulated_time():
    """links: robot 1's links are slow; events: robot 2 is cut off from 50 s to 60 s of simulated time,
    whatever the clock reads (a lock-step run goes faster than real time)."""
    pr = profile(delay_ms=1.0, links=[{"robot": 1, "delay_ms": 30.0}],
                 events=[{"start_s": 50, "end_s": 60, "robot": 2, "outage": True},
                         {"start_s": 10, "end_s": 20, "sender": 0, "receiver": 1, "delay_ms": 100}])
    net = Network(pr, 0, Roster(3, 0), dt=0.25)
    delays = {}
    for k in range(0, 400):  # steps 0..399: simulated 0..99.75 s; the clock runs 10x faster
        net.send(k * 0.025, "candidate", "agent0", sample(0, k), 352)
    for d in all_deliveries(net):
        delays.setdefault(d.dst, []).append((d.msg.k, d.t - d.t_send))
    got2 = {k for k, _ in delays["agent2"]}
    assert got2 == set(range(400)) - set(range(200, 240))  # steps of 50 s ≤ t < 60 s lost
    slow = dict(delays["agent1"])
    assert slow[10] == pytest.approx(0.030) and slow[40] == pytest.approx(0.100)
    assert slow[120] == pytest.approx(0.030)  # (just after the window the link is FIFO: it drains first)
    assert dict(delays["agent2"])[0] == pytest.approx(0.001)
    assert net.stats()["nodes"]["agent2"]["candidate"]["outage"] == 40


def test_events_and_links_refuse_nonsense():
    with pytest.raises(ValueError, match="end_s"):
        profile(events=[{"start_s": 5, "end_s": 5, "outage": True}])
    with pytest.raises(ValueError, match="changes something"):
        profile(events=[{"start_s": 0, "end_s": 5, "robot": 1}])
    with pytest.raises(ValueError, match="either robot or sender/receiver"):
        profile(links=[{"robot": 1, "sender": 0, "delay_ms": 1}])


def test_seed_streams_are_distinct():
    assert derive_seed(0, "loss", "candidate", "agent0", "agent1") != derive_seed(0, "loss", "candidate", "agent1", "agent0")
    assert derive_seed(0, "x") != derive_seed(1, "x")
    assert derive_seed(5, "x") == derive_seed(5, "x")


# -- shipped profiles ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["ideal", "lab_wifi", "congested_wifi", "bernoulli_10"])
def test_shipped_profiles_resolve_by_name(name):
    s = validate_scenario(scenario_doc("paper_example_n2", network=name, plant={"model": "exact_unicycle"}))
    raw = yaml.safe_load((ROOT / "configs" / "networks" / f"{name}.yaml").read_text())
    assert s.network.name == raw["name"] == name
    assert s.network.is_ideal == (name == "ideal")


def test_congested_wifi_mean_loss_matches_its_comment():
    s = validate_scenario(scenario_doc("paper_example_n2", network="congested_wifi",
                                       plant={"model": "exact_unicycle"}))
    assert s.network.loss.mean_rate == pytest.approx(0.0463, abs=5e-4)


def test_unknown_profile_name_is_a_config_error():
    with pytest.raises(ConfigError, match="no_such_net"):
        validate_scenario(scenario_doc("paper_example_n2", network="no_such_net"))
