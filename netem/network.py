"""The emulated network of one run: one picture of every link and of the shared medium, for every node.

Both engines drive the same :class:`Network`: the in-process engine from its
virtual-time scheduler (:class:`netem.bus.VirtualBus`), the DDS engine from the
medium relay process (:mod:`netem.relay`) on the wall clock, which every data
sample passes through. A sender's sample is offered once (:meth:`Network.send`)
with its send time; the network decides, per receiver, whether and when it
arrives, and hands the deliveries out in time order (:meth:`Network.run_until`).
It never reads a clock.

Per sample, in this order (the link models are :mod:`netem.links`):

1. capacity: the shared medium (one FIFO server that every transmission of every
   node occupies; unicast: one copy per receiver, multicast: one for all), the
   802.11 channel of :mod:`netem.wifi` (``model: wifi``: airtime, contention,
   retries and collisions of every station's frames, docs/channel-model.md) or
   each link's own bandwidth;
2. per link: event windows (an outage drops everything), loss, delay and jitter,
   with the profile's per-link overrides (``links:``) applied.

Which topics are emulated is the profile's ``topics``; a sample of another topic
arrives at once. Receivers are the roster's topology (:mod:`netem.topology`);
the recorder is an observer outside the network.
"""

from __future__ import annotations

import itertools
from heapq import heappop, heappush
from typing import Any, Iterable, NamedTuple, Optional

from netem.links import Link, LinkStats, Medium, derive_seed, packets_of, wire_bytes
from netem.settings import NetworkProfile, WifiMedium
from netem.topology import SIM, Roster
from netem.wifi import WifiChannel


class Delivery(NamedTuple):
    """One sample arriving at one node. The pending ones are a heap of these themselves, in (t, order):
    ``order`` is when it was offered (ties of t go out in that order)."""

    t: float  # arrival time at ``dst``
    order: int
    dst: str
    topic: str
    msg: Any
    t_send: float


#: ``_delivery(Delivery, (t, order, dst, topic, msg, t_send))``: a Delivery without the generated __new__ (a
#: Python call per delivery, more than the rest of its making)
_delivery = tuple.__new__


class LinkedNetwork:
    """What every network backend keeps: the run's links (made on first use) and its pending deliveries."""

    def __init__(self, profile: NetworkProfile, seed: int, roster: Roster, dt: float):
        """``dt``: the sampling time δt; a sample of step k is at simulated time k·δt, which is what the
        event windows of the profile are in (whatever the clock: virtual, or the wall clock of a
        lock-step DDS run that goes faster than real time)."""
        self.profile, self.seed, self.roster, self.dt = profile, seed, roster, dt
        self.applies = frozenset(profile.topics)
        self._links: dict[tuple[str, str, str], Link] = {}
        self._heap: list[Delivery] = []  # pending deliveries, in (t, order)
        self._order = itertools.count()

    def link(self, topic: str, src: str, dst: str) -> Link:
        key = (topic, src, dst)
        ln = self._links.get(key)
        if ln is None:
            ln = self._links[key] = Link(self.profile, self.seed, topic, src, dst)
        return ln

    def next_time(self) -> Optional[float]:
        """When the next known delivery happens (None: none pending)."""
        return self._heap[0][0] if self._heap else None

    def run_until(self, t: float) -> list[Delivery]:
        """The known deliveries of the earliest instant ≤ ``t`` (all of them, in order), or [] if none."""
        heap = self._heap
        if not heap:
            return []
        first = heap[0][0]
        if first > t:
            return []
        out = [heappop(heap)]
        while heap and heap[0][0] == first:
            out.append(heappop(heap))
        return out


class Network(LinkedNetwork):
    """The links and the medium of one run (``profile`` for every data topic it lists)."""

    def __init__(self, profile: NetworkProfile, seed: int, roster: Roster, dt: float):
        super().__init__(profile, seed, roster, dt)
        sm = profile.shared_medium
        self.medium = Medium(sm, profile.queue_packets) if sm is not None and sm.model == "fifo" else None
        #: the 802.11 channel (docs/channel-model.md): every agent and the simulator are stations on it
        self.channel = (WifiChannel(sm, roster.agent_names() + [SIM], derive_seed(seed, "wifi"),
                                    profile.queue_packets) if isinstance(sm, WifiMedium) else None)
        self._multicast = self.channel is not None and self.channel.s.multicast
        # per (topic, src), made on first use: the receivers in order, each with its link, and their names
        self._routes: dict[tuple[str, str], tuple[list[tuple[str, Link]], list[str]]] = {}
        self._mac = profile.mac_overhead_bytes
        self._sizes: dict[int, tuple[int, int, int]] = {}  # payload bytes -> (on-wire bytes, packets, per packet)

    def _route(self, topic: str, src: str) -> tuple[list[tuple[str, Link]], list[str]]:
        dsts = self.roster.topology(topic, src)
        route = self._routes[(topic, src)] = ([(dst, self.link(topic, src, dst)) for dst in dsts], dsts)
        return route

    def _size(self, payload_bytes: int) -> tuple[int, int, int]:
        packets = packets_of(payload_bytes)
        wire = wire_bytes(payload_bytes, True, self._mac)
        size = self._sizes[payload_bytes] = (wire, packets, -(-wire // packets))
        return size

    def send(self, t: float, topic: str, src: str, msg: Any, payload_bytes: int, item: Any = None) -> None:
        """Offer one sample of ``topic`` from node ``src`` at time ``t`` to every receiver of the topology.

        ``msg`` is the message (its step ``k`` places it in simulated time); what is delivered is
        ``item`` (default: ``msg``; the relay passes the sample's bytes).
        """
        links, dsts = self._routes.get((topic, src)) or self._route(topic, src)
        heap, order, item = self._heap, self._order, msg if item is None else item
        if topic not in self.applies:
            for dst in dsts:
                heappush(heap, _delivery(Delivery, (t, next(order), dst, topic, item, t)))
            return
        t_sim = msg.k * self.dt
        wire, packets, per_packet = self._sizes.get(payload_bytes) or self._size(payload_bytes)
        if self.channel is not None:
            self._on_air(t, t_sim, topic, src, item, wire, packets, per_packet, links, dsts)
            return
        medium = self.medium
        if medium is None:  # each link's own capacity, or none
            for dst, ln in links:
                t_d = ln.transmit(t, wire, None, t_sim)
                if t_d is not None:
                    heappush(heap, _delivery(Delivery, (t_d, next(order), dst, topic, item, t)))
            return
        first, spacing = medium.occupy(t, wire, len(links))
        if first is None:  # the sender's queue for the medium was full
            for _, ln in links:
                st = ln.stats
                st.wire_bytes += wire
                st.queue_dropped += 1
            return
        for rank, (dst, ln) in enumerate(links):
            t_d = ln.transmit(t, wire, first + rank * spacing, t_sim)
            if t_d is not None:
                heappush(heap, _delivery(Delivery, (t_d, next(order), dst, topic, item, t)))

    def _on_air(self, t: float, t_sim: float, topic: str, src: str, item: Any, wire: int, packets: int,
                per_packet: int, links: list[tuple[str, Link]], dsts: list[str]) -> None:
        """A sample through the 802.11 channel (each of its packets, one frame or one per receiver), then per
        link the profile's events, loss and delay from the end of its reception."""
        channel, multicast = self.channel, self._multicast
        arrivals = channel.transmit(t, src, per_packet, dsts, multicast)
        if packets > 1:  # a fragmented sample arrives with its last packet, if every one does
            arrivals = self._fragments(t, src, per_packet, dsts, packets, arrivals)
        heap, order = self._heap, self._order
        for (dst, ln), t_air in zip(links, arrivals):
            if t_air is None:
                st = ln.stats
                st.wire_bytes += wire
                st.lost += 1
                continue
            t_d = ln.transmit(t, wire, t_air, t_sim)
            if t_d is not None:
                heappush(heap, _delivery(Delivery, (t_d, next(order), dst, topic, item, t)))

    def _fragments(self, t: float, src: str, per_packet: int, dsts: list[str], packets: int,
                   arrivals: list[Optional[float]]) -> list[Optional[float]]:
        """The arrivals of a sample whose first packet arrived at ``arrivals``: its other packets, each on the
        air after it, and the sample's arrival with its last one (None if any was lost)."""
        for _ in range(packets - 1):
            more = self.channel.transmit(t, src, per_packet, dsts, self._multicast)
            arrivals = [None if a is None or b is None else max(a, b) for a, b in zip(arrivals, more)]
        return arrivals

    def stats(self) -> dict[str, Any]:
        """Per receiving node and topic: totals over the links into it; and the medium's counts."""
        out = link_stats((key, ln.stats) for key, ln in self._links.items())
        if self.medium is not None:
            out["medium"] = {"samples": self.medium.samples, "dropped": self.medium.dropped}
        if self.channel is not None:
            out["medium"] = {"model": "wifi", **self.channel.stats_dict()}
        return out


def link_stats(links: Iterable[tuple[tuple[str, str, str], LinkStats]]) -> dict[str, Any]:
    """The summary's ``nodes`` (per receiver and topic) and ``topics`` totals over (topic, src, dst) counts."""
    per: dict[str, dict[str, LinkStats]] = {}
    for (topic, _src, dst), st in sorted(links, key=lambda kv: kv[0]):
        per.setdefault(dst, {}).setdefault(topic, LinkStats()).add(st)
    totals: dict[str, LinkStats] = {}
    for topics in per.values():
        for topic, st in topics.items():
            totals.setdefault(topic, LinkStats()).add(st)
    return {"nodes": {n: {t: st.as_dict() for t, st in topics.items()} for n, topics in per.items()},
            "topics": {t: st.as_dict() for t, st in totals.items()}}
