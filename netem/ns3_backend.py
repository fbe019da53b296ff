"""The ns-3 backend (``network: {backend: ns3}``): the in-process engine's frames through ns-3's 802.11 model.

:class:`Ns3Network` presents the interface of :class:`netem.network.Network` to
:class:`netem.bus.VirtualBus` (``send`` at t; ``run_until`` hands out the deliveries
in time order), but the channel is ns-3's (docs/ns3-backend.md): one Wi-Fi station
per agent, one for the simulator if it sends or reads an emulated topic (pose, input),
the profile's background stations and their sink if there is background load, and
in infrastructure mode an access point, all on one YANS channel with log-distance
path loss. A sample is one UDP datagram per RTPS packet (:func:`netem.links.wire_bytes`
minus the UDP/IPv4 headers, which ns-3 adds itself), broadcast once (``multicast``)
or sent once per reader; the profile's ``shared_medium`` (:class:`netem.settings.WifiMedium`)
gives standard, rates, QoS, retry limit, queue and background load, so one profile
means the same channel in both backends.

ns-3 cannot tell when the next delivery happens without simulating up to it:
``run_until(t)`` runs ns-3 until t or until the first reception (the receive
callback stops the simulator), whichever comes first. After the channel, each
link applies the profile's events, loss and delay (:class:`netem.links.Link`) as
on the analytic backend. Station positions follow the poses the simulator
publishes (every step): robot i stands at ``ns3.scale`` · (x, y) + ``ns3.offset``.

ns-3 is process-global (one simulator per process): one :class:`Ns3Network` at a
time; :meth:`Ns3Network.close` destroys it. The C++ half is ``netem/ns3_channel.cc``,
compiled by cppyy when first used (the optional extra ``ns3``: PyPI ``ns3`` 3.44).
"""

from __future__ import annotations

import heapq
import importlib.util
import itertools
import math
from pathlib import Path
from typing import Any, Optional

from dmpc.errors import ConfigError, RunError
from netem.links import IPV4_BYTES, UDP_BYTES, LinkStats, derive_seed, packets_of, wire_bytes
from netem.network import Delivery, LinkedNetwork, link_stats
from netem.settings import NetworkProfile, WifiMedium
from netem.topology import SIM, Roster

#: the ns-3 libraries the channel links against, in dependency order
_LIBRARIES = ("core", "network", "stats", "propagation", "antenna", "mobility", "spectrum", "energy",
              "traffic-control", "bridge", "internet", "wifi")
_VERSION = "3.44"
#: ns-3 time of the bus's t = 0: infrastructure stations associate with the AP first (beacons every
#: 102.4 ms, ns-3's ApWifiMac BeaconInterval default)
WARMUP_S = 1.0
#: with no bound from the bus, how long after the last send a frame may still arrive
MAX_FLIGHT_S = 10.0

_cpp: Any = None


def available() -> Optional[str]:
    """None if the ns3 package is importable, else why not (for skips and errors)."""
    if importlib.util.find_spec("ns3") is None and importlib.util.find_spec("ns") is None:
        return "the ns3 package is not installed (pip install 'dmpc-cosim[ns3]')"
    return None


def load() -> Any:
    """The C++ namespace of the channel (``dmpc_ns3``), compiled on first use (~10 s of CPU)."""
    global _cpp
    if _cpp is not None:
        return _cpp
    why = available()
    if why is not None:
        raise ConfigError(f"network.backend: ns3: {why}")
    import cppyy
    import libcppyy

    prefix = Path(list(importlib.util.find_spec("ns3").submodule_search_locations)[0])
    libcppyy.AddSmartPtrType("Ptr")
    cppyy.add_library_path(str(prefix / "lib64"))
    cppyy.add_include_path(str(prefix / "include"))
    for lib in _LIBRARIES:
        cppyy.load_library(f"libns{_VERSION}-{lib}.so")
    cppyy.cppdef((Path(__file__).with_name("ns3_channel.cc")).read_text())
    _cpp = cppyy.gbl.dmpc_ns3
    return _cpp


def _mode(standard: str, rate: float) -> str:
    """ns-3's WifiMode name of a PHY rate (src/wifi/model/{dsss,erp-ofdm,ht}-phy.cc)."""
    if rate in (1.0, 2.0, 5.5, 11.0):
        return f"DsssRate{rate:g}Mbps".replace(".", "_")
    if standard == "n" and rate not in (6.0, 9.0, 12.0, 18.0, 24.0, 36.0, 48.0, 54.0):
        from netem.settings import HT_RATES, HT_RATES_SGI

        return f"HtMcs{(HT_RATES_SGI if rate in HT_RATES_SGI else HT_RATES).index(rate)}"
    return f"{'Ofdm' if standard == 'n' else 'ErpOfdm'}Rate{rate:g}Mbps"


def background_rate(w: WifiMedium) -> float:
    """Frames per second of one background station so that together they take ``background_load`` of the
    airtime: each frame (unicast, ACKed) takes a lone station's mean airtime (netem.wifi.Phy)."""
    from netem.wifi import Phy

    air_s = Phy(w).mean_airtime_us(w.background_frame_bytes, False) * 1e-6
    return w.background_load / (w.background_stations * air_s)


class Ns3Channel:
    """One ns-3 802.11 channel of ``stations`` (foreground node names) plus the background of ``w``.

    ``transmit_at`` puts one IP datagram on the air at t; ``advance`` runs ns-3 to a time or the first
    reception. Times are the caller's (ns-3's minus :data:`WARMUP_S`).
    """

    def __init__(self, w: WifiMedium, stations: list[str], seed: int, queue_packets: Optional[int],
                 geometry, positions: dict[str, tuple[float, float]]):
        cpp = load()
        self.w, self.stations = w, list(stations)
        self.index = {name: i for i, name in enumerate(self.stations)}
        self.ch = ch = cpp.Channel()
        # background stations (and their sink) only with background traffic: idle, they would only listen
        n, b = len(self.stations), w.background_stations if w.background_load > 0.0 else 0
        ch.Build(n, b, w.mode == "infrastructure", w.standard, _mode(w.standard, w.data_rate_mbps),
                 _mode(w.standard, w.basic_rate_mbps), w.qos or w.standard == "n", w.short_slot, w.short_gi,
                 w.retry_limit + 1, queue_packets or 100_000, geometry.tx_power_dbm, geometry.path_loss_exponent,
                 geometry.reference_loss_db, w.frame_error_rate, 1 + seed % 2**31, 1 + (seed >> 31) % 2**31)
        for name, (x, y) in positions.items():
            ch.SetPosition(self.index[name], x, y)
        cx, cy = geometry.sim_position
        sink = n + b
        if b or w.mode == "infrastructure":
            ch.SetPosition(sink, cx, cy)
        for j in range(b):
            a = 2.0 * math.pi * j / b
            r = geometry.background_radius_m
            ch.SetPosition(n + j, cx + r * math.cos(a), cy + r * math.sin(a))
            ch.Background(n + j, sink, w.background_frame_bytes - UDP_BYTES - IPV4_BYTES, background_rate(w))
        self.now = 0.0
        if w.mode == "infrastructure":
            self._associate(n)

    def _associate(self, n: int) -> None:
        self.advance_to(0.0)
        missing = [self.stations[i] for i in range(n) if not self.ch.Associated(i)]
        if missing:
            raise RunError(f"ns-3: stations {missing} did not associate with the access point "
                           f"within {WARMUP_S:g} s (out of its range?)")

    def transmit_at(self, t: float, src: str, ip_bytes: int, dst: Optional[str], ident: int) -> None:
        """One IP datagram of ``ip_bytes`` from ``src`` at t to ``dst`` (None: broadcast)."""
        self.ch.Send(t + WARMUP_S, self.index[src], -1 if dst is None else self.index[dst],
                     max(8, ip_bytes - UDP_BYTES - IPV4_BYTES), ident)

    def move(self, t: float, name: str, x: float, y: float) -> None:
        self.ch.MovePosition(t + WARMUP_S, self.index[name], x, y)

    def advance_to(self, t: float) -> list[tuple[float, str, int]]:
        """Run ns-3 until t or the first reception: the receptions (time, receiver, frame id), [] if none."""
        n = self.ch.RunUntil(t + WARMUP_S)
        if not n:
            self.now = t
            return []
        out = [(a.t - WARMUP_S, self.stations[a.dst], a.id) for a in self.ch.arrivals]
        self.now = out[-1][0]
        return out

    def close(self) -> None:
        self.ch.Destroy()


class Ns3Network(LinkedNetwork):
    """The run's network on ns-3's channel: the interface of :class:`netem.network.Network`."""

    def __init__(self, profile: NetworkProfile, seed: int, roster: Roster, dt: float):
        if not isinstance(profile.shared_medium, WifiMedium):
            raise ConfigError("network.backend: ns3 needs shared_medium: {model: wifi, ...}")
        super().__init__(profile, seed, roster, dt)
        self.w = profile.shared_medium
        self.geometry = g = profile.ns3
        # the simulator's station only if it sends (pose) or reads (input) a frame: an idle listener changes
        # nothing on ns-3's channel (same receptions to the bit, tests/test_ns3.py) but costs a fifth of the
        # events of the paper's 4-robot run (docs/ns3-backend.md, "Cost")
        sim_on_air = bool(self.applies & {"pose", "input"})
        names = roster.agent_names() + ([SIM] if sim_on_air else [])
        self.channel = Ns3Channel(self.w, names, derive_seed(seed, "ns3") % 2**62, profile.queue_packets, g,
                                  {SIM: g.sim_position} if sim_on_air else {})
        self._ids = itertools.count()
        #: frame id -> (topic, src, item, t_send, t_sim, wire, {dst: fragments still to arrive})
        self._flight: dict[int, tuple[str, str, Any, float, float, int, dict[str, int]]] = {}
        self._last_send = -math.inf
        self._sent = 0

    def send(self, t: float, topic: str, src: str, msg: Any, payload_bytes: int, item: Any = None) -> None:
        """Offer one sample of ``topic`` from ``src`` at t (as :meth:`netem.network.Network.send`)."""
        item = msg if item is None else item
        if topic == "pose":
            g = self.geometry
            self.channel.move(t, f"agent{msg.robot}", g.scale * msg.x + g.offset[0], g.scale * msg.y + g.offset[1])
        dsts = self.roster.topology(topic, src)
        if topic not in self.applies:
            for dst in dsts:
                heapq.heappush(self._heap, Delivery(t, next(self._order), dst, topic, item, t))
            return
        wire = wire_bytes(payload_bytes, True, 0)
        packets = packets_of(payload_bytes)
        per_packet = -(-wire // packets)
        ident = next(self._ids)
        self._flight[ident] = (topic, src, item, t, msg.k * self.dt, wire, {d: packets for d in dsts})
        for dst in dsts:
            self.link(topic, src, dst)  # exists from the first send, so stats() counts what never arrives
        for _ in range(packets):
            if self.w.multicast:
                self.channel.transmit_at(t, src, per_packet, None, ident)
            else:
                for dst in dsts:
                    self.channel.transmit_at(t, src, per_packet, dst, ident)
        self._last_send = t
        self._sent += 1

    def _received(self, t: float, dst: str, ident: int) -> None:
        """One fragment of frame ``ident`` reached ``dst`` at t: with its last one, the sample goes to the link."""
        entry = self._flight.get(ident)
        if entry is None:
            return
        topic, src, item, t_send, t_sim, wire, left = entry
        if dst not in left:
            return  # a broadcast heard by a station that does not read the topic
        left[dst] -= 1
        if left[dst]:
            return
        del left[dst]
        if not left:
            del self._flight[ident]
        t_d = self.link(topic, src, dst).transmit(t_send, wire, t, t_sim)
        if t_d is not None:
            heapq.heappush(self._heap, Delivery(t_d, next(self._order), dst, topic, item, t_send))

    def run_until(self, t: float) -> list[Delivery]:
        """The deliveries of the earliest instant ≤ t, simulating ns-3 up to it; [] if there is none."""
        heap, ch = self._heap, self.channel
        while True:
            due = super().run_until(ch.now)  # what ns-3 has delivered by now
            if due:
                return due
            limit = min(t, heap[0][0]) if heap else t
            if limit == math.inf:
                if not self._flight:
                    return []
                limit = self._last_send + MAX_FLIGHT_S
            got = ch.advance_to(max(limit, ch.now))
            for t_rx, dst, ident in got:
                self._received(t_rx, dst, ident)
            if not got and not (heap and heap[0][0] <= limit):
                return []

    def stats(self) -> dict[str, Any]:
        """As :meth:`netem.network.Network.stats`; a copy ns-3 never delivered counts as lost."""
        lost: dict[tuple[str, str, str], int] = {}
        for topic, src, _, _, _, _, left in self._flight.values():
            for dst in left:
                lost[(topic, src, dst)] = lost.get((topic, src, dst), 0) + 1
        counts = []
        for key, ln in self._links.items():
            st = LinkStats()
            st.add(ln.stats)
            st.lost += lost.get(key, 0)
            counts.append((key, st))
        return {**link_stats(counts),
                "medium": {"model": "ns3", "frames": int(self.channel.ch.sent),
                           "background_frames": int(self.channel.ch.backgroundSent)}}

    def close(self) -> None:
        self.channel.close()
