"""The link models: pure, clock-agnostic (what kernel netem would do), composed by :mod:`netem.network`.

Given a packet's send time and size, a link answers with its delivery time or a
drop; it never reads a clock itself, so the same objects run on the wall clock
(the DDS engine's medium relay) and on the virtual clock of the in-process
engine. Per packet, in this order:

1. capacity: a FIFO server, either the link's own (``bandwidth_kbps``) or the
   shared half-duplex medium (``shared_medium``) that every transmission of every
   node occupies; a packet that finds ``queue_packets`` others waiting is dropped
   (tail drop, like a full interface queue);
2. loss: Bernoulli or Gilbert-Elliott, drawn per link (a loss hits one receiver);
   a lost packet has still used the capacity;
3. delay: fixed delay plus jitter (uniform ±jitter or normal), each link FIFO
   unless ``reorder`` (a later packet is never delivered before an earlier one).

Sizes are on-wire: :func:`wire_bytes` adds the measured RTPS (+heartbeat when
reliable), UDP and IPv4 headers and the profile's link-layer overhead to every
packet; payloads above one RTPS fragment travel in several packets.

Every random draw comes from a generator seeded by (scenario seed, topic, sender,
receiver), so a run is reproducible and links are independent.
"""

from __future__ import annotations

import math
import random
import zlib
from collections import deque
from dataclasses import dataclass
from typing import Optional

import numpy as np

from netem.settings import BernoulliLoss, GilbertElliottLoss, NetworkProfile, SharedMedium

#: measured per-sample overheads on the wire (docs/wire.md)
RTPS_BYTES = 56
HEARTBEAT_BYTES = 32  # piggy-backed on reliable data
UDP_BYTES = 8
IPV4_BYTES = 20
#: Cyclone's default RTPS fragment size: a larger payload is sent as several packets
FRAGMENT_BYTES = 1344


def packets_of(payload_bytes: int) -> int:
    """Number of packets a serialized payload of this size travels in."""
    return max(1, math.ceil(payload_bytes / FRAGMENT_BYTES))


def wire_bytes(payload_bytes: int, reliable: bool = True, mac_overhead_bytes: int = 0) -> int:
    """On-wire size of one sample: payload plus per-packet RTPS/UDP/IP/link-layer headers."""
    per_packet = RTPS_BYTES + (HEARTBEAT_BYTES if reliable else 0) + UDP_BYTES + IPV4_BYTES
    return payload_bytes + packets_of(payload_bytes) * (per_packet + mac_overhead_bytes)


def derive_seed(seed: int, *labels: str) -> int:
    """A 64-bit seed for one random stream, from the scenario seed and stream labels."""
    words = [int(seed) & 0xFFFFFFFF, (int(seed) >> 32) & 0xFFFFFFFF]
    words += [zlib.crc32(label.encode()) for label in labels]
    return int(np.random.SeedSequence(words).generate_state(1, np.uint64)[0])


# -- loss -----------------------------------------------------------------------------------------
class Loss:
    """Loss process of one link: ``lost()`` is drawn once per packet (``draws``: it takes a random draw;
    without one the link need not call it)."""

    draws = False

    def lost(self) -> bool:
        return False


class Bernoulli(Loss):
    draws = True

    def __init__(self, rate: float, rng: random.Random):
        self.rate, self.rng, self._draw = rate, rng, rng.random

    def lost(self) -> bool:
        return self._draw() < self.rate


class GilbertElliott(Loss):
    """Two-state Markov chain; starts in its stationary distribution."""

    draws = True

    def __init__(self, s: GilbertElliottLoss, rng: random.Random):
        self.s, self.rng = s, rng
        self.bad = rng.random() < s.bad_fraction
        # the settings as plain floats: read per packet
        self._p_bad_good, self._p_good_bad, self._loss_bad, self._loss_good = (
            s.p_bad_good, s.p_good_bad, s.loss_bad, s.loss_good)

    def lost(self) -> bool:
        r = self.rng.random
        self.bad = bad = (r() >= self._p_bad_good) if self.bad else (r() < self._p_good_bad)
        return r() < (self._loss_bad if bad else self._loss_good)


def make_loss(profile: NetworkProfile, rng: random.Random) -> Loss:
    s = profile.loss
    if isinstance(s, BernoulliLoss):
        return Bernoulli(s.rate, rng) if s.rate > 0.0 else Loss()
    if isinstance(s, GilbertElliottLoss):
        return GilbertElliott(s, rng)
    return Loss()


# -- capacity -------------------------------------------------------------------------------------
class Server:
    """A FIFO transmitter of fixed rate: ``serve`` returns when each packet ends, or None (queue full).

    ``queue_packets`` bounds the packets waiting (not yet started) when a new one arrives.
    """

    def __init__(self, rate_bps: float, queue_packets: Optional[int] = None, per_packet_s: float = 0.0):
        self.rate_bps, self.queue_packets, self.per_packet_s = rate_bps, queue_packets, per_packet_s
        self.free = -math.inf  # when the transmitter is idle again
        self._starts: deque[float] = deque()  # start times of packets not yet started (if limited)

    def airtime(self, wire: int) -> float:
        return wire * 8.0 / self.rate_bps + self.per_packet_s

    def serve(self, t: float, wire: int, copies: int = 1) -> Optional[float]:
        """Transmit ``copies`` back-to-back packets of ``wire`` bytes offered at t; end of the first."""
        return self.serve_airtime(t, self.airtime(wire), copies)

    def serve_airtime(self, t: float, air: float, copies: int = 1) -> Optional[float]:
        """As :meth:`serve`, for packets of ``air`` seconds each (a caller that knows the airtime)."""
        queue, free = self.queue_packets, self.free
        if queue is not None:
            starts = self._starts
            while starts and starts[0] <= t:
                starts.popleft()
            if len(starts) + copies > queue + (0 if t < free else 1):
                return None
        start = free if free > t else t
        self.free = start + copies * air
        if queue is not None:
            for c in range(copies):
                begin = start + c * air
                if begin > t:
                    starts.append(begin)
        return start + air


# -- one link -------------------------------------------------------------------------------------
@dataclass
class LinkStats:
    """What one link (or a set of links) did: each packet offered to it, once, as its outcome."""

    delivered: int = 0
    lost: int = 0
    queue_dropped: int = 0
    outage: int = 0  # dropped because an outage window of the link was open
    wire_bytes: int = 0
    latency_sum_s: float = 0.0

    @property
    def packets(self) -> int:
        """The packets offered: every one was delivered, lost, tail-dropped or dropped by an outage (a sum,
        not a counter: one update less per packet)."""
        return self.delivered + self.lost + self.queue_dropped + self.outage

    def add(self, other: "LinkStats") -> None:
        for f in ("delivered", "lost", "queue_dropped", "outage", "wire_bytes", "latency_sum_s"):
            setattr(self, f, getattr(self, f) + getattr(other, f))

    def as_dict(self) -> dict:
        return {
            "packets": self.packets,
            "delivered": self.delivered,
            "lost": self.lost,
            "queue_dropped": self.queue_dropped,
            "outage": self.outage,
            "wire_bytes": self.wire_bytes,
            "mean_latency_ms": 1e3 * self.latency_sum_s / self.delivered if self.delivered else None,
            "delivered_fraction": self.delivered / self.packets if self.packets else None,
        }


@dataclass
class Window:
    """A time window of one link: an outage, or another loss process or delay (:class:`LinkEvent`)."""

    start: float
    end: float
    outage: bool
    loss: Optional[Loss]
    delay_s: Optional[float]


def link_windows(profile: NetworkProfile, seed: int, topic: str, src: str, dst: str) -> list[Window]:
    """The event windows of the link src -> dst, in simulated time."""
    out = []
    for n, e in enumerate(profile.events):
        if not e.matches(src, dst):
            continue
        loss = None
        if e.loss is not None:
            loss = make_loss(profile.model_copy(update={"loss": e.loss}),
                             random.Random(derive_seed(seed, "event", str(n), topic, src, dst)))
        out.append(Window(e.start_s, e.end_s, e.outage, loss,
                          None if e.delay_ms is None else e.delay_ms / 1e3))
    return out


class Link:
    """Sender -> receiver link of one topic (capacity unless shared, loss, delay, jitter, events).

    ``profile`` is the network profile; the link's own conditions are
    ``profile.for_link(src, dst)`` (the per-link overrides applied), and the event
    windows that select it change them for a while, by the sample's simulated time.
    """

    def __init__(self, profile: NetworkProfile, seed: int, topic: str, src: str, dst: str):
        self.windows = link_windows(profile, seed, topic, src, dst)
        profile = profile.for_link(src, dst)
        self.profile = profile
        self.loss = make_loss(profile, random.Random(derive_seed(seed, "loss", topic, src, dst)))
        self._jitter_rng = random.Random(derive_seed(seed, "jitter", topic, src, dst))
        self._jitter_draw = self._jitter_rng.random
        self.delay_s = profile.delay_ms / 1e3
        self.jitter_s = profile.jitter_ms / 1e3
        self._normal = profile.jitter_distribution == "normal"
        self._uniform = self.jitter_s != 0.0 and not self._normal  # the common jitter: one test per packet
        # uniform jitter as random.uniform(-j, j) draws it, a + (b - a)·U, without its call per packet
        self._jitter_low, self._jitter_span = -self.jitter_s, self.jitter_s - -self.jitter_s
        self.reorder = profile.reorder
        self.server = (Server(profile.bandwidth_kbps * 1e3, profile.queue_packets)
                       if profile.bandwidth_kbps is not None else None)
        self.reliable = True
        self.last = -math.inf
        self.stats = LinkStats()
        # nothing to emulate but the bookkeeping (ideal profile): the cheap path of transmit
        self._pass = (self.server is None and type(self.loss) is Loss and self.delay_s == 0.0
                      and self.jitter_s == 0.0 and not self.windows)

    def transmit(self, t_send: float, wire: int, t_sent: Optional[float] = None,
                 t_sim: Optional[float] = None) -> Optional[float]:
        """Delivery time of a packet of ``wire`` bytes sent at t_send, or None if dropped.

        ``t_sent``: when its transmission ended on a shared medium (computed by the
        caller, :class:`Medium`); None means this link's own capacity (or none).
        ``t_sim``: the sample's simulated time, which the event windows are in
        (default: ``t_send``).
        """
        st = self.stats
        st.wire_bytes += wire
        if self._pass:  # (after a shared medium: from the end of the packet's transmission)
            st.delivered += 1
            t = t_send if t_sent is None or t_sent < t_send else t_sent
            last = self.last
            if not t > last:
                t = last
            self.last = t
            st.latency_sum_s += t - t_send
            return t
        if t_sent is None:
            t_sent = t_send
            if self.server is not None:
                end = self.server.serve(t_send, wire)
                if end is None:
                    st.queue_dropped += 1
                    return None
                t_sent = end
        loss, delay = self.loss, self.delay_s
        if self.windows:
            when = t_send if t_sim is None else t_sim
            for w in self.windows:
                if w.start <= when < w.end:
                    if w.outage:
                        st.outage += 1
                        return None
                    loss = w.loss if w.loss is not None else loss
                    delay = w.delay_s if w.delay_s is not None else delay
        if loss.draws and loss.lost():
            st.lost += 1
            return None
        if self._uniform:
            jitter = self._jitter_low + self._jitter_span * self._jitter_draw()
        else:
            jitter = self._jitter_rng.gauss(0.0, self.jitter_s) if self.jitter_s else 0.0
        # max(t_send, ...) and max(t, last), written out: each returns its first argument unless the second is larger
        t = t_sent + delay + jitter
        if not t > t_send:
            t = t_send
        if not self.reorder:
            last = self.last
            if last > t:
                t = last
            self.last = t
        st.delivered += 1
        st.latency_sum_s += t - t_send
        return t


class Medium:
    """The shared half-duplex channel: every transmission of every node takes its airtime."""

    def __init__(self, s: SharedMedium, queue_packets: Optional[int]):
        self.s = s
        self.multicast = s.multicast
        self.server = Server(s.capacity_kbps * 1e3, queue_packets, s.airtime_overhead_us * 1e-6)
        self._airtimes: dict[int, float] = {}  # wire bytes -> airtime of one copy
        self.samples = 0
        self.dropped = 0

    def occupy(self, t_send: float, wire: int, receivers: int) -> tuple[Optional[float], float]:
        """Put one sample for ``receivers`` nodes on the air: (end of the first copy, spacing of the
        copies), the copy for receiver rank r ending at first + r·spacing; (None, 0) if the queue was full."""
        multicast = self.multicast
        copies = 1 if multicast or receivers < 1 else receivers
        self.samples += 1
        air = self._airtimes.get(wire)
        if air is None:
            air = self._airtimes[wire] = self.server.airtime(wire)
        first_end = self.server.serve_airtime(t_send, air, copies)
        if first_end is None:
            self.dropped += 1
            return None, 0.0
        return first_end, 0.0 if multicast else air
