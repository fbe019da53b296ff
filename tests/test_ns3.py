"""The ns-3 backend (issue 9, items 3 and 5): the inproc engine's frames through ns-3's 802.11 model.

Skipped only when the optional ``ns3`` package is not importable (``make test`` installs it).
ns-3 is one simulator per process: the tests run one channel at a time and close it.
"""

from __future__ import annotations

import math

import pytest

from cosim.config import ConfigError, validate_scenario
from cosim.engines.inproc import run_inproc
from cosim.summary import summarise
from netem.messages import Candidate, Pose
from netem.ns3_backend import available
from netem.settings import NetworkProfile
from netem.topology import Roster
from tests.conftest import scenario_doc

_WHY = available()
if _WHY is not None:
    print(f"test_ns3: skipped, {_WHY}")
pytestmark = [pytest.mark.skipif(_WHY is not None, reason=_WHY or ""), pytest.mark.slow]

#: an uncontended 802.11g channel, ad hoc, unicast at 54 Mbit/s
GOOD_WIFI = {"name": "good_wifi", "backend": "ns3", "topics": ["candidate"],
             "shared_medium": {"model": "wifi", "standard": "g", "data_rate_mbps": 54.0}}


def _summary(rec) -> dict:
    sm = summarise(rec)
    return sm if isinstance(sm, dict) else sm.__dict__


def test_paper_example_converges_over_ns3(paper_exact):
    """The two-robot example delivers its candidates through ns-3 and follows the ideal network's run: with
    sub-millisecond latency and no loss the cost trajectory is the ideal one's."""
    doc = scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"}, duration_s=25)
    ideal = _summary(run_inproc(validate_scenario(doc)))
    ns3 = _summary(run_inproc(validate_scenario({**doc, "network": GOOD_WIFI})))
    assert ns3["complete"], ns3["error"]
    assert ns3["received_fraction"] >= 0.99
    assert ns3["network"]["medium"]["model"] == "ns3" and ns3["network"]["medium"]["frames"] > 0
    lat = ns3["network"]["topics"]["candidate"]["mean_latency_ms"]
    assert 0.0 < lat < 2.0  # a 54 Mbit/s unicast frame of ~200 B takes ~0.1-0.4 ms on an idle channel
    assert ns3["final_cost"] == pytest.approx(ideal["final_cost"], rel=0.05)


def test_out_of_range_robot_loses_its_messages():
    """Robot 1 drives away from robot 0 (its station follows the published poses). By the link budget of
    the log-distance model (P_rx = P_tx - L0 - 10 n log10 d, ns-3 defaults 16.02 dBm, 46.68 dB, n = 3),
    every candidate arrives while the SNR is far above what 6 Mbit/s needs, and none once P_rx is below
    the -82 dBm at which ns-3 detects a preamble (ThresholdPreambleDetectionModel MinimumRssi default)."""
    from netem.ns3_backend import Ns3Network

    prof = NetworkProfile.model_validate(
        {**GOOD_WIFI, "shared_medium": {"model": "wifi", "data_rate_mbps": 6.0}, "ns3": {"scale": 10.0}})
    g = prof.ns3
    d_sensitivity = 10 ** ((g.tx_power_dbm - g.reference_loss_db + 82.0) / (10 * g.path_loss_exponent))
    # SNR of 20 dB over the thermal noise of 20 MHz (-101 dBm) plus ns-3's 7 dB noise figure
    d_good = 10 ** ((g.tx_power_dbm - g.reference_loss_db + 101.0 - 7.0 - 20.0) / (10 * g.path_loss_exponent))
    net = Ns3Network(prof, 0, Roster(2, recorders=0), dt=0.25)
    got: dict[int, float] = {}
    try:
        for k in range(160):  # robot 1 at 1 m ... 40 m in the robots' plane, 10 m ... 400 m on the air
            t = 0.25 * k
            x1 = 1.0 + 0.25 * k
            net.send(t, "pose", "sim", Pose(0, k, 0.0, 0.0, 0.0), 24)
            net.send(t, "pose", "sim", Pose(1, k, x1, 0.0, 0.0), 24)
            net.send(t + 1e-3, "candidate", "agent0", Candidate(0, k, 0, 0, 0, b"\0" * 40), 72)
            while arrived := net.run_until(t + 0.25):
                for d in arrived:
                    if d.topic == "candidate":
                        got[d.msg.k] = g.scale * (1.0 + 0.25 * d.msg.k)
    finally:
        net.close()
    near = [k for k in range(160) if g.scale * (1.0 + 0.25 * k) < d_good]
    far = [k for k in range(160) if g.scale * (1.0 + 0.25 * k) > d_sensitivity]
    assert len(near) > 5 and len(far) > 20
    assert all(k in got for k in near)
    assert not any(k in got for k in far)
    st = net.stats()["topics"]["candidate"]
    assert st["packets"] == 160 and st["delivered"] == len(got) < 160


def test_quick_validation_points_meet_the_bars():
    """The analytic channel (netem/wifi.py) against ns-3 on points of the quick grid that the full
    validation found within the bars (results/wifi_validation/table.md): 5 pp on delivery, 20 % on the
    median and p95 latency. The other points are reported there, not hidden."""
    from cosim.experiments.wifi_validation import BASE, compare

    for change in ({"phy_mbps": 6.0}, {"standard": "b", "phy_mbps": 11.0, "basic_mbps": 1.0}):
        row = compare({**BASE, **change}, duration=1.0)
        assert row["samples"] > 100
        assert row["delivery_ok"], row
        assert row["median_ms_ok"] and row["p95_ms_ok"], row
        # three copies per sample at 6 or 11 Mbit/s: ~0.3-1 ms per frame exchange
        assert math.isfinite(row["ns3_median_ms"]) and row["ns3_median_ms"] > 0.5


def test_an_idle_station_is_left_off_the_air_and_changes_nothing():
    """A station that neither sends nor reads a frame only costs ns-3 events (docs/ns3-backend.md, "Cost"):
    the simulator's is left out when no pose or input goes over the air, and with it or without it two
    contending stations' frames arrive at the same instants to the nanosecond."""
    from netem.ns3_backend import WARMUP_S, Ns3Channel, Ns3Network
    from netem.settings import Ns3Settings, WifiMedium

    def arrivals(stations: list[str]) -> list[tuple[float, int, int]]:
        positions = {n: (float(i), 0.0) for i, n in enumerate(stations)}
        ch = Ns3Channel(WifiMedium(standard="g", data_rate_mbps=54.0), stations, 3, None, Ns3Settings(), positions)
        try:
            ch.ch.stopOnRx = False
            for k in range(200):  # both at once, three frames each: backoff, collisions, retries
                for j in range(3):
                    ch.transmit_at(0.01 * k, "a", 300, "b", 6 * k + j)
                    ch.transmit_at(0.01 * k, "b", 300, "a", 6 * k + 3 + j)
            ch.ch.RunUntil(WARMUP_S + 3.0)
            return [(a.t, a.dst, a.id) for a in ch.ch.arrivals]
        finally:
            ch.close()

    alone, overheard = arrivals(["a", "b"]), arrivals(["a", "b", "listener"])
    assert len(alone) == 1200 and alone == overheard
    for topics, on_air in ((["candidate"], False), (["candidate", "pose"], True), (["input"], True)):
        net = Ns3Network(NetworkProfile.model_validate({**GOOD_WIFI, "topics": topics}), 0, Roster(2), dt=0.25)
        net.close()
        assert ("sim" in net.channel.stations) == on_air


def test_ns3_backend_is_inproc_only():
    """The DDS engine's medium relay runs the analytic channel: asking it for ns-3 is a config error."""
    doc = scenario_doc("paper_example_n2", engine="dds", network=GOOD_WIFI)
    with pytest.raises(ConfigError, match="inproc only"):
        validate_scenario(doc)
