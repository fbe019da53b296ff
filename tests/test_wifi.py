"""The analytic 802.11 channel (netem/wifi.py, docs/channel-model.md).

Expectations are independent of the code under test: airtimes computed by hand from the
standard's TXTIME formulas, a Monte-Carlo simulation of the DCF backoff for the saturation
throughput, binomial bounds for loss, and a run of the paper's example against its ideal twin.
"""

from __future__ import annotations

import argparse
import csv
import math
import random

import pytest
import yaml

from cosim.config import ConfigError, network_mapping, validate_scenario
from cosim.experiments import embedded
from cosim.experiments.batch import run_one
from netem.network import Network
from netem.settings import NetworkProfile, SharedMedium, WifiMedium
from netem.topology import Roster
from netem.wifi import Phy, WifiChannel, saturation_throughput
from tests.conftest import ROOT

G54 = WifiMedium(standard="g", data_rate_mbps=54.0, basic_rate_mbps=6.0, qos=False)
STATIONS = ["a", "b", "c", "d"]


def binomial_ok(k: int, n: int, p: float, sigmas: float = 5.0) -> bool:
    return abs(k - n * p) <= sigmas * math.sqrt(n * p * (1 - p)) + 1


def spaced(ch: WifiChannel, n: int, multicast: bool, gap_s: float = 0.01, size: int = 100) -> list[list]:
    """n frames from station a to b, c, d, each on an idle channel (gap ≫ airtime)."""
    return [[None if x is None else round(x - j * gap_s, 12)
             for x in ch.transmit(j * gap_s, "a", size, ["b", "c", "d"], multicast)] for j in range(n)]


# -- airtime against the standard's formulas ---------------------------------------------------------
def test_airtime_of_a_unicast_frame_at_54_mbits_is_the_hand_calculation():
    # 802.11g (ERP-OFDM), 54 Mbit/s, non-QoS, an IP datagram of 100 B:
    #   MPDU = MAC header 24 + LLC/SNAP 8 + 100 + FCS 4 = 136 B
    #   PSDU bits = 16 SERVICE + 8·136 + 6 tail = 1110; N_DBPS(54) = 216 -> ceil(5.14) = 6 symbols
    #   DATA = 16 preamble + 4 SIGNAL + 6·4 + 6 signal extension = 50 µs
    #   ACK: 14 B at the basic rate 6 Mbit/s (the highest BSSBasicRateSet rate <= 54, 10.6.6.5.2):
    #        ceil((16 + 112 + 6) / 24) = 6 symbols -> 20 + 24 + 6 = 50 µs
    #   ad hoc (IBSS): the long slot 20 µs (9.4.1.4 of 802.11-2016); DIFS = SIFS 10 + 2 · 20 = 50 µs;
    #   mean backoff CWmin/2 · slot = 7.5 · 20 = 150 µs
    #   mean exchange after a backoff = 50 + 150 + 50 + 10 + 50 = 310 µs; a frame that finds the medium
    #   idle (no backoff pending) goes at once (10.3.4.2): it is received at the end of its DATA, 50 µs
    phy = Phy(G54)
    assert phy.data_us(100, group=False) == 50.0
    assert phy.ack_us() == 50.0
    assert phy.mean_airtime_us(100, group=False) == 310.0
    assert Phy(G54.model_copy(update={"mode": "infrastructure"})).slot_us == 9.0  # the AP announces the short slot
    ch = WifiChannel(G54, STATIONS, seed=1)
    assert ch.transmit(1.0, "a", 100, ["b"], multicast=False)[0] == pytest.approx(1.0 + 50e-6, abs=1e-12)


def test_airtime_of_dsss_and_ht_frames_is_the_hand_calculation():
    # 802.11b 11 Mbit/s, long preamble: DATA = 192 + ceil(8·136 / 11) = 192 + 99 = 291 µs;
    # ACK at the basic rate 1 Mbit/s (10.6.6.5.2): 192 + 112 = 304 µs; DIFS = 10 + 2·20 = 50; backoff 31/2 · 20 = 310
    b11 = Phy(WifiMedium(standard="b", data_rate_mbps=11.0, basic_rate_mbps=1.0, qos=False))
    assert b11.data_us(100, group=False) == 291.0
    assert b11.mean_airtime_us(100, group=False) == 50 + 310 + 291 + 10 + 304
    # group frame at 1 Mbit/s: 192 + 8·136 = 1280 µs, no ACK
    assert b11.mean_airtime_us(100, group=True) == 50 + 310 + 1280
    # 802.11n MCS 7 (65 Mbit/s, N_DBPS 260), QoS header 26: MPDU 138 B, bits 22 + 1104 = 1126 -> 5 symbols;
    # HT-mixed preamble 36 µs + 20 + signal extension 6 = 62 µs; AIFS[BE] = 10 + 3·9 = 37 µs in a BSS with
    # the short slot, 10 + 3·20 = 70 µs ad hoc
    n65 = Phy(WifiMedium(standard="n", data_rate_mbps=65.0, basic_rate_mbps=6.0, mode="infrastructure"))
    assert n65.data_us(100, group=False) == 62.0
    assert n65.ifs_us == 37.0
    assert Phy(n65.s.model_copy(update={"mode": "adhoc"})).ifs_us == 70.0


# -- saturation: the model's throughput against a Monte-Carlo DCF ------------------------------------------
def monte_carlo_dcf(n: int, slot: float, t_s: float, t_c: float, cwmin: int, retries: int, slots: int,
                    seed: int = 0) -> float:
    """Successful frames per µs of n saturated stations running the binary exponential backoff slot by
    slot (each picks its counter in [0, CW_i], CW doubling per collision up to 1023, reset after
    ``retries`` retransmissions)."""
    rng = random.Random(seed)
    stage = [0] * n
    counter = [rng.randint(0, cwmin) for _ in range(n)]
    time = ok = 0.0
    for _ in range(slots):
        tx = [i for i in range(n) if counter[i] == 0]
        if not tx:
            time += slot
            counter = [c - 1 for c in counter]
            continue
        if len(tx) == 1:
            time += t_s
            ok += 1
            stage[tx[0]] = 0
        else:
            time += t_c
            for i in tx:
                stage[i] = 0 if stage[i] >= retries else stage[i] + 1
        for i in range(n):
            if counter[i] == 0:
                counter[i] = rng.randint(0, min((cwmin + 1) << stage[i], 1024) - 1)
            else:
                counter[i] -= 1
    return ok / time


@pytest.mark.parametrize("n", [2, 5, 10])
def test_saturation_throughput_matches_a_monte_carlo_dcf(n):
    ip = 1500
    phy = Phy(G54)
    t_s, t_c = phy.success_us(ip, False), phy.collision_us(ip, False)
    mc = monte_carlo_dcf(n, phy.slot_us, t_s, t_c, phy.cwmin, G54.retry_limit, slots=60_000)
    closed = saturation_throughput(n, 1.0, phy.slot_us, t_s, t_c, phy.cwmin, G54.retry_limit)
    assert closed == pytest.approx(mc, rel=0.03)
    # the channel driven by n stations that always have a frame: the same throughput
    ch = WifiChannel(G54, [f"s{i}" for i in range(n)], seed=2)
    delivered = 0
    for j in range(2000 * n):
        got = ch.transmit(0.0, f"s{j % n}", ip, ["s0" if j % n else "s1"], multicast=False)
        delivered += got[0] is not None
    assert delivered / (ch.free * 1e6) == pytest.approx(mc, rel=0.04)


# -- group-addressed against unicast ------------------------------------------------------------------
def crowded(**kw) -> WifiMedium:
    return G54.model_copy(update={"background_stations": 10, "background_load": 0.5, **kw})


def test_multicast_goes_at_the_basic_rate_once_with_no_retry():
    ch = WifiChannel(G54, STATIONS, seed=3)
    (lat,) = {x for row in spaced(ch, 50, multicast=True) for x in row}  # one arrival for all
    # 6 Mbit/s, 136 B: ceil(1110 / 24) = 47 symbols -> 20 + 188 + 6 = 214 µs, no ACK; on an idle medium with
    # no backoff pending it goes at once (10.3.4.2)
    assert lat == pytest.approx(214e-6, abs=1e-12)
    ch = WifiChannel(crowded(), STATIONS, seed=3)
    rows = spaced(ch, 4000, multicast=True)
    lost = sum(row[0] is None for row in rows)
    assert all(len(set(row)) == 1 for row in rows)  # a collision loses it for every receiver
    assert ch.stats.retries == 0 and ch.stats.attempts == ch.stats.frames == 4000
    p = ch.table(100, True)[0][0]  # the contention model's collision probability with no foreground peer
    assert 0.01 < p and binomial_ok(lost, 4000, p)


def test_unicast_retries_reduce_loss():
    n = 4000
    no_retry = WifiChannel(crowded(retry_limit=0), STATIONS, seed=4)
    lost0 = sum(x is None for row in spaced(no_retry, n, multicast=False) for x in row)
    p = no_retry.table(100, False)[0][0]
    assert p > 0.01 and binomial_ok(lost0, 3 * n, p)
    retried = WifiChannel(crowded(retry_limit=7), STATIONS, seed=4)
    lost7 = sum(x is None for row in spaced(retried, n, multicast=False) for x in row)
    assert lost7 <= 2 and retried.stats.retries > 0  # p^8 ~ 1e-9 of 12000 copies


def test_background_load_raises_latency_by_the_airtime_it_takes():
    quiet = WifiChannel(G54, STATIONS, seed=5)
    busy = WifiChannel(G54.model_copy(update={"background_stations": 10, "background_load": 0.5}), STATIONS, 5)
    q = [row[0] for row in spaced(quiet, 500, multicast=False)]
    b = [row[0] for row in spaced(busy, 500, multicast=False) if row[0] is not None]
    # the load counts a 1500-B background frame with its mean exchange (as the ns-3 backend sizes its sources):
    #   DATA 54 Mbit/s: MPDU 1536 B, ceil((22 + 12288) / 216) = 57 symbols -> 20 + 228 + 6 = 254 µs;
    #   on the air DATA + SIFS + ACK = 254 + 10 + 50 = 314 µs; mean exchange DIFS 50 + backoff 150 + 314 = 514 µs
    # a frame finds a background frame on the air with the probability 0.5 · 314 / 514 (Poisson arrivals see
    # time averages): then it backs off and waits, else it goes at once with the quiet latency (DATA, 50 µs)
    assert q[0] == pytest.approx(50e-6, abs=1e-12)
    at_once = sum(x == pytest.approx(q[0], abs=1e-12) for x in b)
    assert binomial_ok(at_once, len(b), 1.0 - 0.5 * 314 / 514)
    assert all(x >= q[0] + busy.phy.ifs_us * 1e-6 for x in b if x != pytest.approx(q[0], abs=1e-12))


def test_infrastructure_multicast_takes_an_uplink_and_a_downlink():
    adhoc = WifiChannel(G54.model_copy(update={"data_rate_mbps": 6.0}), STATIONS, seed=6)
    infra = WifiChannel(G54.model_copy(update={"data_rate_mbps": 6.0, "mode": "infrastructure"}), STATIONS, 6)
    (t_adhoc,) = set(spaced(adhoc, 1, multicast=True)[0])
    (t_infra,) = set(spaced(infra, 1, multicast=True)[0])
    phy = infra.phy
    # station -> AP (unicast DATA + SIFS + ACK, at once on the idle medium), then AP -> all: the AP got the
    # frame while the medium was busy (its own ACK), so it backs off DIFS + U{0..15} slots (10.3.4.3)
    up_us = phy.data_us(100, False) + 10.0 + phy.ack_us()
    wait_slots = (t_infra * 1e6 - up_us - t_adhoc * 1e6 - phy.ifs_us) / phy.slot_us
    assert 0 <= round(wait_slots) <= 15 and wait_slots == pytest.approx(round(wait_slots), abs=1e-6)
    assert t_infra >= 2.0 * t_adhoc  # at equal rates the relayed multicast takes twice the airtime and more
    assert infra.stats.frames == 2 and "ap" in infra.stations


def test_a_seed_fixes_every_draw():
    def run(seed):
        ch = WifiChannel(crowded(frame_error_rate=0.05), STATIONS, seed)
        return [ch.transmit(j * 1e-4, STATIONS[j % 4], 200, ["b", "c"], multicast=j % 2 == 0) for j in range(3000)]
    assert run(7) == run(7)
    assert run(7) != run(8)


# -- settings and the network ------------------------------------------------------------------------
def test_fifo_stays_the_default_and_bad_rates_name_their_field():
    sm = NetworkProfile.model_validate({"shared_medium": {"capacity_kbps": 1000}}).shared_medium
    assert isinstance(sm, SharedMedium) and sm.model == "fifo"
    doc = yaml.safe_load((ROOT / "configs" / "scenarios" / "paper_example_n2.yaml").read_text())
    doc["network"] = {"shared_medium": {"model": "wifi", "standard": "g", "data_rate_mbps": 65}}
    with pytest.raises(ConfigError, match="data_rate_mbps=65 is not an 802.11g rate"):
        validate_scenario(doc)
    doc["network"] = {"mac_overhead_bytes": 38, "shared_medium": {"model": "wifi"}}
    with pytest.raises(ConfigError, match="mac_overhead_bytes"):
        validate_scenario(doc)


def test_the_paper_profile_is_one_channel_for_every_node():
    prof = NetworkProfile.model_validate(network_mapping("paper_wifi"))
    net = Network(prof, 0, Roster(4, 0), dt=0.25)
    assert isinstance(net.channel, WifiChannel) and net.medium is None
    assert net.channel.stations == ["agent0", "agent1", "agent2", "agent3", "sim", "ap"]


@pytest.mark.slow
def test_the_paper_example_over_a_quiet_channel_runs_as_over_an_ideal_network():
    doc = yaml.safe_load((ROOT / "configs" / "scenarios" / "paper_example_n2.yaml").read_text())
    doc.update(duration_s=10.0, plant={"model": "exact_unicycle"})
    ideal = run_one(("ideal", doc)).summary
    wifi = {"name": "quiet_g", "shared_medium": {"model": "wifi", "standard": "g", "data_rate_mbps": 54.0}}
    sm = run_one(("wifi", {**doc, "network": wifi})).summary
    # two stations and a simulator, a few hundred µs per frame, far below the deadline of δt/p̄ = 83 ms:
    # every candidate arrives in its iteration, so the controllers compute exactly what they do without a network
    assert sm["complete"] and sm["received_fraction"] == 1.0
    assert sm["final_cost"] == pytest.approx(ideal["final_cost"], rel=1e-9)
    medium = sm["network"]["medium"]
    assert medium["model"] == "wifi" and medium["frames"] >= sm["messages_sent"]
    latency = sm["network"]["topics"]["candidate"]["mean_latency_ms"]
    assert 0.1 < latency < 2.0


@pytest.mark.slow
def test_embedded_quick_writes_the_eight_rows_with_the_papers_numbers(tmp_path):
    out = tmp_path / "embedded"
    # a smoke test of the path: a waiting run that cannot get through gives up after 2 s instead of 30, and
    # the exact unicycle stands in for the FMU
    args = argparse.Namespace(quick=True, duration=None, backend="analytic", out=out, workers=2, force=False,
                              overrides=["policy.max_wait_s=2", "plant={model: exact_unicycle}"])
    assert embedded.main(args) == 0
    rows = list(csv.DictReader((out / "table.csv").open()))
    assert [c for c in embedded.COLUMNS[:7]] == list(rows[0])[:7]
    assert {(r["p"], r["type"]) for r in rows} == {(str(p), t) for p, t in embedded.PAPER}
    fc10 = next(r for r in rows if r["p"] == "10" and r["type"] == "FC (not waiting)")
    assert float(fc10["paper_received_pct"]) == 0.0 and float(fc10["runtime_s"]) >= embedded.QUICK_DURATION_S
    assert "Expected shape" in (out / "table.md").read_text()


def test_embedded_refuses_an_unknown_backend():
    with pytest.raises(ConfigError, match="--backend"):
        embedded.backends_of("analytic,omnet")


def test_embedded_shape_takes_a_run_stopped_at_the_limit_as_a_lower_bound_on_its_runtime_only():
    T = 200.0
    stopped = {"complete": False, "runtime_limited": True, "runtime_s": embedded.RUNTIME_LIMIT_T * T,
               "received_pct": 100.0}
    rows = [{"backend": "b", "p": p, "type": kind, **stopped} for p, kind in embedded.PAPER]
    holds = {text: ok for _, text, ok in embedded.shape(rows, T)}
    assert holds["p̄=10 FC (waiting): runtime ≥ 1.8 T"]  # it ran at least 5 T: more than 1.8 T
    assert not holds["p̄=10 RC (waiting): runtime ≤ 1.15 T"] and not holds["p̄=3 FC (waiting): runtime ≤ 1.05 T"]
    assert not any(ok for text, ok in holds.items() if "received" in text)  # counts of a stopped run hold nothing
    done = [{**r, "complete": True, "runtime_limited": False, "runtime_s": T} for r in rows]
    holds = {text: ok for _, text, ok in embedded.shape(done, T)}
    assert not holds["p̄=10 FC (waiting): runtime ≥ 1.8 T"] and holds["p̄=10 RC (waiting): runtime ≤ 1.15 T"]
