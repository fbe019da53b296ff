"""An analytic IEEE 802.11 DCF/EDCA channel at 2.4 GHz (``shared_medium: {model: wifi}``).

:class:`WifiChannel` answers, for one frame offered by one station at time t, when it
arrives at each receiver or that it is lost. It never reads a clock and every draw
comes from its own seeded generator, so the in-process engine (virtual time), the
DDS engine's medium relay (wall clock) and the ns-3 comparison drive the same code.
The equations and every constant's clause of IEEE 802.11-2020 are in
docs/channel-model.md; in short:

- airtime of a PPDU from the PHY's TXTIME formula (15.3.x DSSS, 16.3.x HR/DSSS,
  17.3.x/17.4.x OFDM with the ERP signal extension of Clause 18, 19.4.3 HT-mixed);
  an MPDU is MAC header (24 B, QoS 26 B) + LLC/SNAP 8 B + the IP datagram + FCS 4 B;
- one exchange: AIFS (QoS) or DIFS, backoff, DATA, and for an individually addressed
  frame SIFS + ACK at the control-response rate; group-addressed frames at the basic
  rate with no ACK and no retry (10.3.6, 10.6.6.2), unicast retried up to the retry
  limit with the contention window doubling (10.3.3, 10.3.4.4);
- contention: the stations with a frame queued when a frame reaches the head of the
  medium, plus the background stations that have one (binomial), are treated as
  saturated DCF stations for that frame (Bianchi 2000, with the finite retry limit):
  the fixed point gives each attempt's collision probability p and the channel time a
  frame is charged per attempt, E[virtual slot] / (expected foreground attempts per
  slot), which is the mean backoff plus the exchange for a lone station and makes the
  saturation throughput Bianchi's;
- background stations take ``background_load`` of the airtime: foreground frames are
  served in the rest (every attempt's channel time divided by 1 - load);
- infrastructure: every frame goes station -> AP (unicast, ACKed) and AP -> receivers
  (a group-addressed frame, or one unicast per receiver); the AP is a station.

Frames are served one at a time in the order they reach the medium (one FIFO picture
of the channel for every station); a station's interface queue holds ``queue_packets``
frames not yet started (tail drop).
"""

from __future__ import annotations

import functools
import math
import random
from bisect import bisect_right
from collections import deque
from dataclasses import dataclass
from typing import Optional

from netem.settings import DSSS_RATES, HT_RATES, HT_RATES_SGI, OFDM_RATES, WifiMedium

# -- PHY constants (IEEE 802.11-2020; the clause numbers are also 802.11-2016's unless noted) ----------
#: SIFS at 2.4 GHz, µs: DSSS (15.4.4, Table 15-4 "DSSS PHY characteristics"), ERP (Table 18-5 "ERP
#: characteristics"), HT at 2.4 GHz (Table 19-25 "HT PHY characteristics")
SIFS_US = 10.0
#: slot time, µs: DSSS/HR-DSSS 20 (Table 15-4, 16.3.4); ERP short slot 9, long 20 (Table 18-5); HT at
#: 2.4 GHz the same as ERP (Table 19-25)
SLOT_LONG_US, SLOT_SHORT_US = 20.0, 9.0
#: aCWmin: DSSS 31 (Table 15-4); ERP-OFDM 15 (Table 18-5), HT 15 (Table 19-25); aCWmax 1023 (all three)
CWMIN_DSSS, CWMIN_OFDM, CWMAX = 31, 15, 1023
#: DSSS PPDU: long preamble 144 µs + PHY header 48 µs (15.3.3); HR/DSSS short preamble 72 µs + header 24 µs
#: (16.2.2.3); TXTIME = preamble + header + ceil(8·LENGTH / rate) µs (16.3.4 / 15.3.x)
DSSS_LONG_PLCP_US, DSSS_SHORT_PLCP_US = 192.0, 96.0
#: OFDM: T_PREAMBLE 16 µs + T_SIGNAL 4 µs, T_SYM 4 µs (17.3.2.4, Table 17-5 "Timing-related parameters");
#: 16 SERVICE + 6 tail bits (17.3.5.2, 17.3.5.3); N_DBPS = 4 µs × rate (Table 17-4); TXTIME 17.4.3
OFDM_PLCP_US, OFDM_SYM_US = 20.0, 4.0
SERVICE_TAIL_BITS = 22
#: ERP-OFDM and HT at 2.4 GHz: aSignalExtension 6 µs after every OFDM PPDU (Table 18-5, Table 19-25)
SIGNAL_EXTENSION_US = 6.0
#: HT-mixed preamble, one spatial stream: L-STF 8 + L-LTF 8 + L-SIG 4 + HT-SIG 8 + HT-STF 4 + HT-LTF 4 µs
#: (Table 19-6 "Timing-related constants", TXTIME 19.4.3); HT symbol 4 µs, 3.6 µs with the short GI
HT_PLCP_US, HT_SYM_US, HT_SYM_SGI_US = 36.0, 4.0, 3.6
#: N_DBPS of HT MCS 0-7, 20 MHz, one spatial stream (19.5, Table 19-27)
HT_NDBPS = (26, 52, 78, 104, 156, 208, 234, 260)
#: aRxPHYStartDelay, µs: DSSS long 192, short 96 (Table 15-4, 16.3.4); OFDM 20 (Table 17-21 "OFDM PHY
#: characteristics", 20 MHz), ERP-OFDM 20 (Table 18-5); HT-mixed 28 (Table 19-25).
#: AckTimeout = aSIFSTime + aSlotTime + aRxPHYStartDelay (10.3.2.9 of 802.11-2016)
RX_START_DSSS_LONG_US, RX_START_DSSS_SHORT_US, RX_START_OFDM_US, RX_START_HT_US = 192.0, 96.0, 20.0, 28.0
#: mandatory rates a control response (ACK) may use: HR/DSSS 1, 2, 5.5, 11 (16.1.1); OFDM 6, 12, 24
#: (17.1.1); the ACK goes at the highest one not above the data frame's rate (10.6.6.5.2)
DSSS_MANDATORY, OFDM_MANDATORY = (1.0, 2.0, 5.5, 11.0), (6.0, 12.0, 24.0)

# -- MAC constants -------------------------------------------------------------------------------------
#: data frame header: frame control 2, duration 2, three addresses 18, sequence control 2 (9.3.2.1); the QoS
#: Control field adds 2 (9.2.4.5); FCS 4 (9.2.4.8); an Ack frame is 14 octets (9.3.1.4 of 802.11-2016)
MAC_HEADER_BYTES, QOS_HEADER_BYTES, FCS_BYTES, ACK_BYTES = 24, 26, 4, 14
#: LLC/SNAP header of an IP datagram in an MSDU: DSAP, SSAP, control, OUI 3, EtherType 2 (IEEE 802.2 with the
#: RFC 1042 encapsulation the 802.11 MAC carries)
LLC_SNAP_BYTES = 8
#: DIFS = aSIFSTime + 2 × aSlotTime (10.3.2.3.5); AIFS[AC] = AIFSN[AC] × aSlotTime + aSIFSTime (10.22.2.4), with
#: AC_BE of the default EDCA parameter set AIFSN 3, CWmin aCWmin, CWmax aCWmax (9.4.2.28, Table 9-155 of
#: 802.11-2020)
DIFS_SLOTS, AIFSN_BE = 2, 3


def ofdm_us(nbytes: int, rate_mbps: float, extension: bool) -> float:
    """TXTIME of an ERP-OFDM / Clause 17 PPDU of ``nbytes`` octets (eq. 17-29, + signal extension)."""
    ndbps = round(4.0 * rate_mbps)
    return (OFDM_PLCP_US + OFDM_SYM_US * math.ceil((SERVICE_TAIL_BITS + 8 * nbytes) / ndbps)
            + (SIGNAL_EXTENSION_US if extension else 0.0))


def dsss_us(nbytes: int, rate_mbps: float, short_preamble: bool) -> float:
    """TXTIME of a DSSS / HR-DSSS PPDU (16.3.4): preamble + PLCP header + ceil(8·LENGTH / rate) µs."""
    plcp = DSSS_SHORT_PLCP_US if short_preamble and rate_mbps > 1.0 else DSSS_LONG_PLCP_US
    return plcp + math.ceil(8 * nbytes / rate_mbps)


def ht_us(nbytes: int, rate_mbps: float, short_gi: bool) -> float:
    """TXTIME of an HT-mixed PPDU, one stream, 20 MHz, BCC (eq. 19-135 with the 2.4 GHz signal extension)."""
    ndbps = HT_NDBPS[(HT_RATES_SGI if short_gi else HT_RATES).index(rate_mbps)]
    nsym = math.ceil((SERVICE_TAIL_BITS + 8 * nbytes) / ndbps)
    if short_gi:  # 19.4.3: the short-GI symbols are rounded up to the 4 µs grid
        body = HT_SYM_US * math.ceil(HT_SYM_SGI_US * nsym / HT_SYM_US)
    else:
        body = HT_SYM_US * nsym
    return HT_PLCP_US + body + SIGNAL_EXTENSION_US


@dataclass(frozen=True)
class Phy:
    """The timing of one channel: what every airtime is computed from (µs)."""

    s: WifiMedium

    @property
    def slot_us(self) -> float:
        """The short slot needs a BSS that announces it: an AP whose stations all support it; a STA in an IBSS
        (ad hoc) sets the Short Slot Time subfield to 0 and uses the long slot (9.4.1.4 of 802.11-2016)."""
        long = self.s.standard == "b" or not self.s.short_slot or self.s.mode == "adhoc"
        return SLOT_LONG_US if long else SLOT_SHORT_US

    @property
    def cwmin(self) -> int:
        return CWMIN_DSSS if self.s.standard == "b" else CWMIN_OFDM

    @property
    def ifs_us(self) -> float:
        """AIFS[AC_BE] (QoS) or DIFS: the idle time before every backoff."""
        return SIFS_US + (AIFSN_BE if self.s.qos else DIFS_SLOTS) * self.slot_us

    def mpdu_bytes(self, ip_bytes: int) -> int:
        """MAC header + LLC/SNAP + the IP datagram + FCS."""
        return (QOS_HEADER_BYTES if self.s.qos else MAC_HEADER_BYTES) + LLC_SNAP_BYTES + ip_bytes + FCS_BYTES

    def ppdu_us(self, nbytes: int, rate_mbps: float) -> float:
        """TXTIME of ``nbytes`` octets at ``rate_mbps`` on this PHY (DSSS rates use the DSSS PPDU)."""
        if rate_mbps in DSSS_RATES:
            return dsss_us(nbytes, rate_mbps, self.s.short_preamble)
        if rate_mbps in OFDM_RATES:
            return ofdm_us(nbytes, rate_mbps, extension=True)
        return ht_us(nbytes, rate_mbps, self.s.short_gi)

    def ack_rate(self) -> float:
        """The control-response rate of an ACK to a data frame at the data rate (10.6.6.5.2): the highest rate
        of the BSSBasicRateSet (here the one basic rate) not above the data rate, else the highest mandatory
        rate not above it."""
        r = self.s.data_rate_mbps
        if self.s.basic_rate_mbps <= r:
            return self.s.basic_rate_mbps
        mandatory = DSSS_MANDATORY if self.s.standard == "b" else OFDM_MANDATORY
        return max((m for m in mandatory if m <= r), default=mandatory[0])

    def rx_start_us(self) -> float:
        if self.s.standard == "b":
            return RX_START_DSSS_SHORT_US if self.s.short_preamble else RX_START_DSSS_LONG_US
        return RX_START_HT_US if self.s.standard == "n" else RX_START_OFDM_US

    def data_us(self, ip_bytes: int, group: bool) -> float:
        """Airtime of the DATA PPDU alone: at the basic rate if group-addressed, else at the data rate."""
        return self.ppdu_us(self.mpdu_bytes(ip_bytes), self.s.basic_rate_mbps if group else self.s.data_rate_mbps)

    def ack_us(self) -> float:
        return self.ppdu_us(ACK_BYTES, self.ack_rate())

    def success_us(self, ip_bytes: int, group: bool) -> float:
        """One successful exchange without backoff: IFS + DATA (+ SIFS + ACK if individually addressed)."""
        tail = 0.0 if group else SIFS_US + self.ack_us()
        return self.ifs_us + self.data_us(ip_bytes, group) + tail

    def collision_us(self, ip_bytes: int, group: bool) -> float:
        """A collided exchange: IFS + DATA (+ the ACKTimeout the sender waits out, 10.3.2.9)."""
        timeout = 0.0 if group else SIFS_US + self.slot_us + self.rx_start_us()
        return self.ifs_us + self.data_us(ip_bytes, group) + timeout

    def mean_airtime_us(self, ip_bytes: int, group: bool) -> float:
        """A lone station's frame on an idle channel: IFS + mean backoff CWmin/2 slots + the exchange."""
        return self.success_us(ip_bytes, group) + self.cwmin / 2.0 * self.slot_us


# -- contention: Bianchi's fixed point with a retry limit --------------------------------------------
def attempt_probability(p: float, cwmin: int, retries: int) -> float:
    """τ: probability that a saturated station transmits in a slot, given each attempt fails with p.

    τ = Σ_{i=0..R} p^i / Σ_{i=0..R} p^i (W_i + 1)/2 with W_i = min(2^i (CWmin+1), CWmax+1): the expected
    attempts per frame over its expected backoff slots (Bianchi 2000 eq. 7 for R → ∞, the retry-limit form
    of Wu et al. 2002); group-addressed frames have R = 0.
    """
    num = den = 0.0
    pi = 1.0
    for w1 in _windows_plus_one(cwmin, retries):
        num += pi
        den += pi * w1 / 2.0
        pi *= p
    return num / den


@functools.lru_cache(maxsize=None)
def _windows_plus_one(cwmin: int, retries: int) -> tuple[int, ...]:
    """W_i + 1 for i = 0..R (the fixed point asks for them at every step)."""
    return tuple(min((cwmin + 1) << i, CWMAX + 1) + 1 for i in range(retries + 1))


@dataclass(frozen=True)
class Contention:
    """Fixed point of one contention picture: ``n`` foreground stations (this one included) of one frame class
    and ``k`` background stations (unicast): each one's τ and the foreground attempt's collision probability."""

    tau_f: float
    tau_b: float
    p_f: float

    @staticmethod
    def solve(n: int, k: int, cwmin: int, retries_f: int, retries_b: int, fer: float) -> "Contention":
        tau_f = tau_b = 2.0 / (cwmin + 2)
        for _ in range(2000):
            p_f = 1.0 - (1.0 - tau_f) ** (n - 1) * (1.0 - tau_b) ** k
            p_b = 1.0 - (1.0 - tau_f) ** n * (1.0 - tau_b) ** max(k - 1, 0)
            nf = attempt_probability(1.0 - (1.0 - p_f) * (1.0 - fer), cwmin, retries_f)
            nb = attempt_probability(1.0 - (1.0 - p_b) * (1.0 - fer), cwmin, retries_b)
            if abs(nf - tau_f) < 1e-13 and abs(nb - tau_b) < 1e-13:
                break
            tau_f, tau_b = 0.5 * (tau_f + nf), 0.5 * (tau_b + nb)
        p_f = 1.0 - (1.0 - tau_f) ** (n - 1) * (1.0 - tau_b) ** k
        return Contention(tau_f, tau_b, p_f)

    def attempt_us(self, n: int, k: int, slot: float, t_s: float, t_c: float, t_cb: float) -> float:
        """Channel time per foreground attempt: E[virtual slot] / (n τ_f), with background successes taking
        no time here (the background's share of the airtime is charged separately) and a collision that
        involves a background frame lasting ``t_cb``."""
        qf, qb = 1.0 - self.tau_f, 1.0 - self.tau_b
        idle = qf ** n * qb ** k
        succ_f = n * self.tau_f * qf ** (n - 1) * qb ** k
        succ_b = k * self.tau_b * qb ** (k - 1) * qf ** n if k else 0.0
        coll_f = qb ** k * (1.0 - qf ** n - n * self.tau_f * qf ** (n - 1))
        coll_b = 1.0 - idle - succ_f - succ_b - coll_f
        return (idle * slot + succ_f * t_s + coll_f * t_c + coll_b * t_cb) / (n * self.tau_f)


def saturation_throughput(n: int, payload_bits: float, slot: float, t_s: float, t_c: float,
                          cwmin: int, retries: int) -> float:
    """Bianchi's saturation throughput (bit/µs) of n identical stations: P_tr P_s E[P] / E[slot] (eq. 13)."""
    c = Contention.solve(n, 0, cwmin, retries, retries, 0.0)
    q = 1.0 - c.tau_f
    p_tr = 1.0 - q ** n
    p_s = n * c.tau_f * q ** (n - 1) / p_tr
    return p_tr * p_s * payload_bits / ((1.0 - p_tr) * slot + p_tr * p_s * t_s + p_tr * (1.0 - p_s) * t_c)


def _failures(q: float, u: float) -> int:
    """Failed attempts before the first success when each fails with q (geometric, P(≥ j) = q^j), from one
    uniform draw u in [0, 1)."""
    if q <= 0.0:
        return 0
    if q >= 1.0:
        return 1 << 30
    return int(math.log(1.0 - u) / math.log(q))


# -- the channel -------------------------------------------------------------------------------------
@dataclass
class WifiStats:
    """What the channel did (frames: every DATA frame put on the air, relays included)."""

    frames: int = 0
    attempts: int = 0
    retries: int = 0
    collisions: int = 0  # group-addressed frames that collided (lost for every receiver)
    failed: int = 0  # unicast frames that exhausted the retry limit
    errors: int = 0  # group-addressed receptions corrupted by noise (per receiver)
    queue_dropped: int = 0
    airtime_s: float = 0.0  # channel time charged to the foreground frames

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class WifiChannel:
    """One 802.11 channel shared by ``stations`` (node names; an AP is added in infrastructure mode).

    ``transmit`` puts one IP datagram of ``payload_bytes`` (RTPS + UDP + IPv4: :func:`netem.links.wire_bytes`
    with no link-layer overhead) on the air and returns, per destination, its arrival time or None (lost).
    """

    AP = "ap"

    def __init__(self, params: WifiMedium, stations: list[str], seed: int, queue_packets: Optional[int] = None):
        self.s, self.phy = params, Phy(params)
        self.infra = params.mode == "infrastructure"
        names = list(dict.fromkeys(stations)) + ([self.AP] if self.infra else [])
        self.stations = names
        self.rng = random.Random(seed)
        self.queue_packets = queue_packets
        self.free = -math.inf
        self.since: Optional[float] = None  # when the first frame started
        self.busy: dict[str, float] = {n: -math.inf for n in names}  # when each station's last frame ends
        # the same ends, ascending: a frame ends at the channel's free time, which never decreases, so the newest
        # end goes last and the stations busy after t are a tail found by bisection
        self._ends: list[float] = list(self.busy.values())
        self._starts: dict[str, deque] = {n: deque() for n in names}
        self.backoff: dict[str, float] = {n: -math.inf for n in names}  # when each one's post-backoff is over
        self.load = self._background_busy()
        self.stretch = 1.0 / (1.0 - self.load)
        self._aligned = params.qos or params.standard == "n"  # EDCA: 10.22.2.4 (HT STAs are QoS STAs, 10.2)
        self._ifs_s, self._slot_s = self.phy.ifs_us * 1e-6, self.phy.slot_us * 1e-6
        self._cw1 = self._wait_slots = self.phy.cwmin + 1  # a backoff is U{0..CWmin} slots (10.3.4.3)
        self._weights = self._background_weights()
        self._fixed: dict[tuple[int, int, bool], Contention] = {}
        self._tables: tuple[dict[int, tuple], dict[int, tuple]] = ({}, {})  # unicast, group: ip bytes -> table
        self._retries, self._fer = params.retry_limit, params.frame_error_rate
        self.stats = WifiStats()

    def stats_dict(self) -> dict:
        """The counts, and the span from the first frame's start to the last one's end (``span_s``: the
        channel's busy share is airtime_s / span_s)."""
        span = self.free - self.since if self.since is not None else 0.0
        return {**self.stats.as_dict(), "span_s": span}

    # -- the precomputed per-size tables ---------------------------------------------------------------
    def _background_weights(self) -> list[tuple[int, float]]:
        """P(k background stations have a frame) for k = 0.. (binomial, each busy with its share load/B)."""
        b, load = self.s.background_stations, self.s.background_load
        if b == 0 or load == 0.0:
            return [(0, 1.0)]
        u = load / b
        out, cum = [], 0.0
        for k in range(b + 1):
            w = math.comb(b, k) * u ** k * (1.0 - u) ** (b - k)
            out.append((k, w))
            cum += w
            if cum > 1.0 - 1e-12:
                break
        return out

    def _background_busy(self) -> float:
        """The share of time a background frame is on the air. ``background_load`` counts each background frame
        with a lone station's mean exchange, IFS and mean backoff included (:meth:`Phy.mean_airtime_us`, as
        netem/ns3_backend.py sizes its Poisson sources); the medium is busy only for DATA + SIFS + ACK of it."""
        phy, nbytes = self.phy, self.s.background_frame_bytes
        self._bg_busy_s = (phy.data_us(nbytes, False) + SIFS_US + phy.ack_us()) * 1e-6
        return self.s.background_load * self._bg_busy_s * 1e6 / phy.mean_airtime_us(nbytes, False)

    def _contention(self, n: int, k: int, group: bool) -> Contention:
        key = (n, k, group)
        c = self._fixed.get(key)
        if c is None:
            c = self._fixed[key] = Contention.solve(n, k, self.phy.cwmin, 0 if group else self.s.retry_limit,
                                                    self.s.retry_limit, self.s.frame_error_rate)
        return c

    def table(self, ip_bytes: int, group: bool) -> tuple[list[float], list[float], float, list[float], float]:
        """By the number of other foreground stations contending: the collision probability and the channel
        time per attempt (s); the time from the end of DATA to the end of the exchange (s); by contenders
        again, the probability that an attempt gets through (no collision, no error); the time a lone station's
        exchange takes once it has access (DATA + SIFS + ACK, s)."""
        tab = self._tables[group].get(ip_bytes)
        if tab is not None:
            return tab
        phy = self.phy
        t_s, t_c = phy.success_us(ip_bytes, group), phy.collision_us(ip_bytes, group)
        t_cb = max(t_c, phy.collision_us(self.s.background_frame_bytes, False))
        probs, times = [], []
        for others in range(len(self.stations)):
            p = a = 0.0
            for k, w in self._weights:
                c = self._contention(others + 1, k, group)
                p += w * c.p_f
                a += w * c.attempt_us(others + 1, k, phy.slot_us, t_s, t_c, t_cb)
            probs.append(p)
            times.append(a * self.stretch * 1e-6)
        tail = 0.0 if group else (SIFS_US + phy.ack_us()) * 1e-6
        first_ok = [(1.0 - p) * (1.0 - self.s.frame_error_rate) for p in probs]
        lone = phy.data_us(ip_bytes, group) * 1e-6 + tail
        tab = self._tables[group][ip_bytes] = (probs, times, tail, first_ok, lone)
        return tab

    # -- one frame ---------------------------------------------------------------------------------------
    def _frames(self, t: float, src: str, tab: tuple, group: bool, n: int = 1) -> tuple[list[Optional[float]], float]:
        """Serve ``n`` DATA frames of ``src`` (their :meth:`table` is ``tab``) offered at t, back to back: the end of each successful DATA (None:
        lost; a group-addressed frame is never retried, None means it collided) and the end of the last exchange.

        Contenders are the other stations with a frame not yet through at t. Without any the station is alone:
        a frame that finds the medium idle with no backoff pending goes once the medium has been idle for
        AIFS/DIFS (10.3.4.2, 10.22.2.2 a), with EDCA at the next slot boundary (10.22.2.4); one that finds a
        background frame on the air (probability :meth:`_background_busy`, the residual of that frame uniform)
        draws a backoff of U{0..CWmin} slots after the IFS (10.3.4.3); after each of its own exchanges the
        station draws such a backoff (post-backoff, 10.3.4.3), which the next frame waits out; background frames
        freeze a backoff for their share of the time. With contenders every attempt is charged Bianchi's channel
        time per attempt (:meth:`table`)."""
        st, busy, free, limit = self.stats, self.busy, self.free, self.queue_packets
        starts = None  # the start times of src's frames not yet started at t (kept only with a queue limit)
        if limit is not None:
            starts = self._starts[src]
            while starts and starts[0] <= t:
                starts.popleft()
            if len(starts) >= limit:  # the queue is full: all n tail-dropped
                st.queue_dropped += n
                return [None] * n, free
        others = 0
        if free > t:  # on an idle medium nobody has a frame; else those whose last frame ends after t
            ends = self._ends
            others = len(ends) - bisect_right(ends, t) - (busy[src] > t)
        probs, times, tail, first_ok, lone_s = tab
        draw, a, ok1 = self.rng.random, times[others], first_ok[others]
        lone = others == 0
        # a backoff is U·(CWmin + 1) // 1 whole slots: the value of int(), as a float, without its call
        ifs, wait, slot, pause, back = self._ifs_s, self._wait_slots, self._slot_s, self.stretch, self.backoff[src]
        load = self.load
        if lone and load > 0.0:
            u = draw()
            if u < load and back < t:  # a background frame on the air: its residual, then a backoff
                back = t + u / load * self._bg_busy_s + (ifs + draw() * wait // 1 * slot) * pause
        if self.since is None:
            self.since = max(t, free)
        aligned = self._aligned and free > -math.inf
        out = []
        frames, attempts_sum = n, 0  # frames: those put on the air (a tail-dropped one is taken off)
        airtime = st.airtime_s
        for _ in range(n):
            if starts is not None and len(starts) >= limit:
                st.queue_dropped += 1
                out.append(None)
                frames -= 1
                continue
            u = draw()
            if group:
                attempts, ok = 1, u >= probs[others]
                if not ok:
                    st.collisions += 1
            elif u < ok1:  # the first attempt went through (the common case: no logarithm)
                attempts, ok = 1, True
            else:
                attempts, ok = self._retried(ok1, u)
            if lone:
                start = free + ifs
                if back > start:
                    start = back
                if t > start:  # idle for the IFS already: at once, with EDCA at the next slot boundary
                    start = start + math.ceil((t - start) / slot - 1e-9) * slot if aligned else t
                end = start + lone_s + (attempts - 1) * a
            else:
                start = t if t > free else free
                end = start + attempts * a
            if starts is not None and start > t:
                starts.append(start)
            back = end + (ifs + draw() * wait // 1 * slot) * pause
            out.append(end - tail if ok else None)
            attempts_sum += attempts
            airtime += end - start
            free = end
        st.airtime_s = airtime
        st.frames += frames
        st.attempts += attempts_sum
        self._ends.remove(busy[src])
        self._ends.append(free)
        self.free = busy[src] = free
        self.backoff[src] = back
        return out, free

    def _retried(self, ok1: float, u: float) -> tuple[int, bool]:
        """(attempts, delivered) of a unicast frame whose first attempt failed (each gets through with ok1)."""
        retries, st = self._retries, self.stats
        fails = _failures(1.0 - ok1, u)
        ok = fails <= retries
        attempts = fails + 1 if ok else retries + 1
        st.retries += attempts - 1
        st.failed += not ok
        return attempts, ok

    def _group(self, t: float, src: str, tab: tuple, dsts: list[str]) -> list[Optional[float]]:
        """One group-addressed frame from ``src`` (its :meth:`table`: ``tab``): every receiver hears it unless
        it collided, each one losing it to noise with the frame error rate."""
        (arrival,), _ = self._frames(t, src, tab, True)
        if arrival is None:
            return [None] * len(dsts)
        fer = self._fer
        if fer == 0.0:
            return [arrival] * len(dsts)
        rng, out = self.rng, []
        for _ in dsts:
            if rng.random() < fer:
                self.stats.errors += 1
                out.append(None)
            else:
                out.append(arrival)
        return out

    def transmit(self, t: float, src: str, payload_bytes: int, dsts: list[str],
                 multicast: bool) -> list[Optional[float]]:
        """Arrival time at each of ``dsts`` of an IP datagram of ``payload_bytes`` offered by ``src`` at t
        (None: lost). ``multicast``: one group-addressed frame for all; else one unicast frame per receiver,
        in order. In infrastructure mode each goes to the AP first (individually addressed, ACKed), then
        from the AP to the receivers."""
        unicasts, groups = self._tables
        if multicast:
            group = groups.get(payload_bytes) or self.table(payload_bytes, True)
            if not self.infra:
                return self._group(t, src, group, dsts)
        unicast = unicasts.get(payload_bytes) or self.table(payload_bytes, False)
        if not self.infra:
            return self._frames(t, src, unicast, False, len(dsts))[0]
        # the AP queues the frame at the end of its DATA, the medium idle to it (its own ACK has not begun and a
        # frame addressed to it sets no NAV, 10.3.2.4): no backoff (10.22.2.2 a); it goes AIFS after its ACK
        if multicast:
            (up,), done = self._frames(t, src, unicast, False)
            if up is None:
                return [None] * len(dsts)
            return self._group(done, self.AP, group, dsts)
        out = []
        for _ in dsts:
            (up,), done = self._frames(t, src, unicast, False)
            out.append(None if up is None else self._frames(done, self.AP, unicast, False)[0][0])
        return out
