"""The DDS transport: generated configuration, handshake, stop, and the accuracy of the
emulated delay, bandwidth and loss measured with our own traffic across processes on loopback
(sender process -> medium relay process -> receiver, as in an emulated DDS run).

Each DDS test leases its own domain id (and its own partition).
"""

from __future__ import annotations

import struct
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from netem.ddsconfig import DdsConfigError, DdsNetwork, DomainLease, check_domain_id
from netem.links import wire_bytes
from netem.settings import NetworkProfile

# -- configuration (no DDS) -------------------------------------------------------------------------


def test_loopback_configuration_is_loopback_only():
    root = ET.fromstring(DdsNetwork.loopback(12).xml())
    assert [e.get("name") for e in root.iter("NetworkInterface")] == ["lo"]
    assert root.find("./Domain/General/AllowMulticast").text == "false"
    assert [p.get("address") for p in root.iter("Peer")] == ["127.0.0.1"]
    assert root.find("./Domain/Discovery/MaxAutoParticipantIndex").text == "11"
    assert root.find("./Domain/Discovery/ParticipantIndex").text == "auto"
    assert root.find("./Domain/Discovery/LeaseDuration").text == "30 s"
    assert root.find("./Domain/Internal/Watermarks/WhcHigh").text == "32 MB"
    assert root.find("./Domain/Internal/WriterLingerDuration").text == "50 ms"


def test_robot_configuration_lists_the_peers_on_the_named_interface():
    net = DdsNetwork.on_interface("wlan0", ["192.168.1.10", "192.168.1.11", "robot-3.local"])
    root = ET.fromstring(net.xml())
    assert [e.get("name") for e in root.iter("NetworkInterface")] == ["wlan0"]
    assert [p.get("address") for p in root.iter("Peer")] == ["192.168.1.10", "192.168.1.11", "robot-3.local"]
    assert root.find("./Domain/General/AllowMulticast").text == "false"


@pytest.mark.parametrize("kwargs, match", [
    (dict(interface='lo"/><x', peers=("127.0.0.1",)), "interface"),
    (dict(interface="eth0", peers=()), "peer"),
    (dict(interface="eth0", peers=("bad host!",)), "peer"),
])
def test_invalid_network_settings_are_refused(kwargs, match):
    with pytest.raises(DdsConfigError, match=match):
        DdsNetwork(**kwargs)


def test_domain_ids_and_leases():
    with pytest.raises(DdsConfigError, match="233"):
        check_domain_id(233)
    with DomainLease() as any_free:
        taken = any_free.domain_id
        with pytest.raises(DdsConfigError, match="in use"):
            DomainLease(taken)
    DomainLease(taken).release()  # free again
    a, b = DomainLease(), DomainLease()
    assert a.domain_id != b.domain_id and 100 <= a.domain_id <= 229
    a.release(), b.release()


# -- DDS in one process ------------------------------------------------------------------------------


@pytest.fixture
def domain():
    """A domain id of its own per test: any free one on this host (another test session may run beside)."""
    lease = DomainLease()
    yield lease.domain_id
    lease.release()


@pytest.mark.dds
def test_handshake_timeout_names_what_is_missing(domain):
    from netem.dds import AgentTransport, HandshakeTimeout
    from netem.topology import Roster

    with AgentTransport(0, Roster(2, 1), domain_id=domain, run_id="t31") as tr:
        with pytest.raises(HandshakeTimeout, match=r"pose reader <- simulator matched 0 of 1"):
            tr.wait_matched(0.3)


@pytest.mark.dds
def test_handshake_then_stop_interrupts_a_wait(domain):
    from netem.dds import AgentTransport, RunStopped, SimTransport
    from netem.messages import CommandKind, ReadyState
    from netem.topology import Roster

    roster = Roster(2, 0)
    sim = SimTransport(roster, domain_id=domain, run_id="t32")
    agents = [AgentTransport(i, roster, domain_id=domain, run_id="t32") for i in range(2)]
    # another run in the same domain (other partition) is invisible
    stranger = AgentTransport(0, roster, domain_id=domain, run_id="other")
    try:
        for node in [sim] + agents:
            node.wait_matched(5.0)
        for a in agents:
            a.announce(ReadyState.READY)
        assert sim.wait_ready([("agent", 0), ("agent", 1)], 5.0) < 5.0
        assert stranger.inputs["candidate"].reader.get_subscription_matched_status().current_count == 0
        t0 = time.monotonic()
        sim.command(CommandKind.STOP, 7, "done")
        with pytest.raises(RunStopped, match="done"):
            agents[1].receive("candidate", 5.0)
        assert time.monotonic() - t0 < 2.0
    finally:
        for node in [sim, stranger] + agents:
            node.close()


# -- across processes --------------------------------------------------------------------------------

DEAD_READER = textwrap.dedent("""
    import sys, time
    from netem.dds import AgentTransport
    from netem.topology import Roster
    tr = AgentTransport(1, Roster(2, 0), domain_id=int(sys.argv[1]), run_id=sys.argv[2])
    r, end = tr.inputs["candidate"].reader, time.monotonic() + 30.0
    while r.get_subscription_matched_status().current_count < 1 and time.monotonic() < end:
        time.sleep(0.01)
    print("matched", flush=True)
    time.sleep(600)
""")


@pytest.mark.dds
@pytest.mark.slow
def test_a_killed_reader_never_blocks_a_live_writer_and_its_lease_drops_it(domain):
    """A SIGKILLed reader acknowledges nothing yet looks matched until its participant lease ends. The
    writers' watermark (netem/ddsconfig.py) holds a lease of samples for it, so a live writer at 1000
    samples/s never blocks; at Cyclone's 30 kB default one write stalled until the lease ended (29.9 s, seen)."""
    from netem.dds import AgentTransport
    from netem.ddsconfig import PARTICIPANT_LEASE_S
    from netem.dds_types import WRITE_BLOCKING_S
    from netem.messages import Candidate
    from netem.topology import Roster

    assert WRITE_BLOCKING_S > PARTICIPANT_LEASE_S  # a block for a dead reader ends before the bound
    run_id = f"dead{domain}"
    tx = AgentTransport(0, Roster(2, 0), domain_id=domain, run_id=run_id)
    reader = subprocess.Popen([sys.executable, "-c", DEAD_READER, str(domain), run_id], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert reader.stdout.readline().strip() == "matched"
        w = tx._writers["candidate"]
        end = time.monotonic() + 30.0
        while w.get_publication_matched_status().current_count < 1 and time.monotonic() < end:
            time.sleep(0.01)
        reader.kill()
        reader.wait(10)
        t_kill, worst, dropped_after, i = time.monotonic(), 0.0, None, 0
        while time.monotonic() - t_kill < PARTICIPANT_LEASE_S + 3.0:
            t = time.monotonic()
            tx.send("candidate", Candidate(sender=0, k=i, p=0, codec=1, model=0, code=bytes(320)))
            worst, i = max(worst, time.monotonic() - t), i + 1
            if dropped_after is None and w.get_publication_matched_status().current_count == 0:
                dropped_after = time.monotonic() - t_kill
            time.sleep(0.001)
    finally:
        if reader.poll() is None:
            reader.kill()
        tx.close()
    print(f"{i} writes after the kill, the slowest {worst * 1e3:.1f} ms; the dead reader dropped after "
          f"{dropped_after} s")
    assert i > 2000 and worst < 1.0
    assert dropped_after is not None and dropped_after <= PARTICIPANT_LEASE_S + 2.0


# -- across processes: accuracy of the layer ---------------------------------------------------------

SENDER = textwrap.dedent("""
    import struct, sys, time
    from netem.dds import AgentTransport
    from netem.messages import Candidate
    from netem.topology import Roster
    domain, run_id, rate_hz, count = int(sys.argv[1]), sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
    tr = AgentTransport(0, Roster(2, 0), domain_id=domain, run_id=run_id, relayed=True)
    w = tr._writers["candidate"]
    end = time.monotonic() + 10
    while w.get_publication_matched_status().current_count < 1 and time.monotonic() < end:
        time.sleep(0.005)
    time.sleep(0.2)
    t_next = time.monotonic()
    for i in range(count):
        while time.monotonic() < t_next:
            pass
        t_next += 1.0 / rate_hz
        code = struct.pack("<q", time.time_ns()) + bytes(312)  # send time inside the payload
        tr.send("candidate", Candidate(sender=0, k=i, p=0, codec=1, model=0, code=code))
    tr.flush(5.0)
    tr.close()
""")

RELAY = textwrap.dedent("""
    import json, sys
    from netem.relay import MediumRelay
    from netem.settings import NetworkProfile
    from netem.topology import Roster
    domain, run_id, profile = int(sys.argv[1]), sys.argv[2], NetworkProfile.model_validate_json(sys.argv[3])
    relay = MediumRelay(Roster(2, 0), profile, 11, 0.25, domain_id=domain, run_id=run_id)
    error = relay.serve(60.0)  # until the test's STOP, then drain
    print(json.dumps({"error": error, **relay.stats()}), flush=True)
    relay.flush(5.0)
    relay.close()
""")


def receive_from_sender(profile: NetworkProfile, domain: int, rate_hz: float, count: int, wait_s: float):
    """Sender and medium relay in processes of their own; returns (one-way latencies s, receive times s,
    the relay's network counts)."""
    import json

    from netem.dds import AgentTransport, LauncherNode
    from netem.messages import CommandKind
    from netem.topology import Roster

    run_id = f"acc{domain}"
    rx = AgentTransport(1, Roster(2, 0), domain_id=domain, run_id=run_id, relayed=True)
    stopper = LauncherNode(Roster(2, 0), domain_id=domain, run_id=run_id)
    relay = subprocess.Popen([sys.executable, "-c", RELAY, str(domain), run_id, profile.model_dump_json()],
                             stdout=subprocess.PIPE, text=True)
    proc = subprocess.Popen([sys.executable, "-c", SENDER, str(domain), run_id, str(rate_hz), str(count)])
    lat, times = [], []
    try:
        end = time.monotonic() + wait_s
        last = time.monotonic()
        # until everything came, or the sender is gone and nothing came for a second (drops)
        while time.monotonic() < end and len(times) < count:
            if proc.poll() is not None and time.monotonic() - last > 1.0:
                break
            for m in rx.receive("candidate", 0.1):
                t = time.time_ns()
                lat.append((t - struct.unpack("<q", bytes(m.code[:8]))[0]) * 1e-9)
                times.append(t * 1e-9)
                last = time.monotonic()
    finally:
        proc.wait(20)
        stopper.command(CommandKind.STOP, -1, "test done")
        out, _ = relay.communicate(timeout=30)
        stopper.close()
        rx.close()
    assert proc.returncode == 0 and relay.returncode == 0
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["error"] is None
    return np.array(lat), np.array(times), {**stats["topics"], "relay": stats["relay"]}


@pytest.mark.dds
def test_emulated_delay_is_accurate(domain):
    """The emulation holds each sample 50 ms from its send time: never less, and no more than that
    plus the host's scheduling delay, which on a loaded host only ever adds. So the lower quartile
    (the samples whose receiver was running) is held to 5 %, and nothing may come early."""
    lat, _, stats = receive_from_sender(NetworkProfile(name="d", delay_ms=50.0), domain, 20.0, 40, 15.0)
    assert len(lat) == 40
    q25 = np.percentile(lat, 25)
    assert abs(q25 - 0.050) <= 0.05 * 0.050, f"lower quartile {q25 * 1e3:.3f} ms, mean {lat.mean() * 1e3:.3f} ms"
    assert lat.min() >= 0.050 - 1e-4  # never early
    assert stats["candidate"]["delivered"] == 40


@pytest.mark.dds
def test_emulated_bandwidth_cap_is_accurate(domain):
    """Offered 2.4x the cap: the receiver gets exactly the cap (on-wire bytes), and a full queue drops."""
    cap_kbps, count = 400.0, 240
    prof = NetworkProfile(name="b", bandwidth_kbps=cap_kbps, queue_packets=60)
    lat, times, stats = receive_from_sender(prof, domain, 250.0, count, 20.0)
    st = stats["candidate"]
    wire = wire_bytes(4 + 4 + 4 + 4 + (1 + 3) + 4 + 4 + 320 + 4)  # the CDR layout of this candidate
    assert st["wire_bytes"] == st["packets"] * wire
    span = times[-1] - times[0]
    thr = (len(times) - 1) * wire * 8 / span
    # the model spaces the deliveries exactly; what the receiver sees can differ only by how late the relay
    # got to publish the first and last of them on a loaded host (its largest lag, which it reports)
    slack = 0.02 + 2 * stats["relay"]["lag_max_ms"] * 1e-3 / span
    assert abs(thr - cap_kbps * 1e3) <= slack * cap_kbps * 1e3, \
        f"throughput {thr / 1e3:.1f} kbit/s, relay lag up to {stats['relay']['lag_max_ms']:.1f} ms"
    assert st["queue_dropped"] == count - len(times) > 0
    assert st["delivered"] == len(times)


@pytest.mark.dds
def test_emulated_loss_on_dds_matches_the_profile(domain):
    prof = NetworkProfile(name="l", loss={"model": "bernoulli", "rate": 0.2})
    n = 600
    lat, times, stats = receive_from_sender(prof, domain, 400.0, n, 15.0)
    got = len(times)
    assert stats["candidate"]["packets"] == n and stats["candidate"]["lost"] == n - got
    assert abs(got - 0.8 * n) <= 5 * np.sqrt(n * 0.16)
