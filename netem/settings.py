"""Validated network profiles (``configs/networks/*.yaml`` or inline in a scenario).

A profile says how the emulated network treats every packet of the data topics
(:mod:`netem.links` implements it). It is applied per link on the receiving side:
the link from sender ``s`` to receiver ``r`` has its own delay, loss process and
(unless the medium is shared) its own bandwidth queue, so a loss hits one receiver.

Sizes are real on-wire sizes: the serialized payload plus the RTPS, UDP and IPv4
headers (measured, docs/wire.md) plus ``mac_overhead_bytes`` per packet; airtime on a
shared medium adds ``airtime_overhead_us`` per packet (preamble, inter-frame
spaces, backoff, link-layer acknowledgement).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, model_validator

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

Probability = Annotated[float, Field(ge=0.0, le=1.0)]


class NoLoss(BaseModel):
    """No packet is lost."""

    model_config = _STRICT
    model: Literal["none"] = "none"

    @property
    def mean_rate(self) -> float:
        return 0.0


class BernoulliLoss(BaseModel):
    """Every packet is lost independently with probability ``rate``."""

    model_config = _STRICT
    model: Literal["bernoulli"] = "bernoulli"
    rate: Probability = Field(description="loss probability of each packet")

    @property
    def mean_rate(self) -> float:
        return self.rate


class GilbertElliottLoss(BaseModel):
    """Two-state Markov loss (bursts): a good and a bad state with their own loss rates.

    Per packet the state changes good -> bad with ``p_good_bad`` and bad -> good with
    ``p_bad_good``; the stationary loss rate is π_B·loss_bad + (1-π_B)·loss_good with
    π_B = p_good_bad / (p_good_bad + p_bad_good); the mean burst length is 1/p_bad_good.
    """

    model_config = _STRICT
    model: Literal["gilbert_elliott"] = "gilbert_elliott"
    p_good_bad: Probability = Field(description="P(good -> bad) per packet")
    p_bad_good: Probability = Field(description="P(bad -> good) per packet")
    loss_good: Probability = Field(0.0, description="loss probability in the good state")
    loss_bad: Probability = Field(1.0, description="loss probability in the bad state")

    @model_validator(mode="after")
    def _ergodic(self) -> "GilbertElliottLoss":
        if self.p_good_bad + self.p_bad_good <= 0.0:
            raise ValueError("p_good_bad + p_bad_good must be > 0 (otherwise the state never changes)")
        return self

    @property
    def bad_fraction(self) -> float:
        return self.p_good_bad / (self.p_good_bad + self.p_bad_good)

    @property
    def mean_rate(self) -> float:
        pb = self.bad_fraction
        return pb * self.loss_bad + (1.0 - pb) * self.loss_good


LossSettings = Annotated[Union[NoLoss, BernoulliLoss, GilbertElliottLoss], Field(discriminator="model")]


class SharedMedium(BaseModel):
    """All nodes share one half-duplex channel (Wi-Fi): one transmission at a time.

    Every packet of every node occupies the medium for its airtime,
    ``wire_bits / capacity + airtime_overhead_us``. With ``multicast: false`` (as the
    DDS configuration of this project: unicast to each reader) a sample is sent once
    per receiver; with ``multicast: true`` once for all.
    """

    model_config = _STRICT
    model: Literal["fifo"] = "fifo"
    capacity_kbps: float = Field(gt=0.0, description="channel capacity in kbit/s (1 kbit = 1000 bit)")
    airtime_overhead_us: float = Field(0.0, ge=0.0, description="fixed airtime per packet in µs")
    multicast: bool = Field(False, description="one transmission per sample for all receivers")


#: PHY data rates in Mbit/s (IEEE 802.11-2020): DSSS 1, 2 (15.1) and HR/DSSS 5.5, 11 (16.1); ERP-OFDM (the
#: Clause 17 OFDM rates at 2.4 GHz, 18.1) Table 17-4; HT 20 MHz, one spatial stream, MCS 0-7 (Table 19-27;
#: long GI, and the short GI in HT_RATES_SGI)
DSSS_RATES = (1.0, 2.0, 5.5, 11.0)
OFDM_RATES = (6.0, 9.0, 12.0, 18.0, 24.0, 36.0, 48.0, 54.0)
HT_RATES = (6.5, 13.0, 19.5, 26.0, 39.0, 52.0, 58.5, 65.0)
HT_RATES_SGI = (7.2, 14.4, 21.7, 28.9, 43.3, 57.8, 65.0, 72.2)


class WifiMedium(BaseModel):
    """An IEEE 802.11 DCF/EDCA channel at 2.4 GHz, computed from the standard (:mod:`netem.wifi`,
    docs/channel-model.md): airtime per frame at the PHY rate, backoff, ACK and retries, collisions
    between the stations that contend, infrastructure relaying and background stations."""

    model_config = _STRICT
    model: Literal["wifi"] = "wifi"
    standard: Literal["b", "g", "n"] = Field("g", description="802.11b (HR/DSSS), g (ERP-OFDM), n (HT, 20 MHz)")
    data_rate_mbps: float = Field(54.0, description="PHY rate of individually addressed data frames")
    basic_rate_mbps: float = Field(
        6.0, description="rate of group-addressed frames (multicast, broadcast): one of the BSS basic rates"
    )
    short_gi: bool = Field(False, description="802.11n: 400 ns guard interval")
    short_slot: bool = Field(True, description="g/n: 9 µs slot (false: 20 µs, a BSS with 802.11b stations)")
    short_preamble: bool = Field(False, description="DSSS: short PPDU format (not at 1 Mbit/s)")
    qos: bool = Field(True, description="QoS (WMM) data frames: 26-B header, AIFS and CW of AC_BE")
    mode: Literal["adhoc", "infrastructure"] = Field(
        "adhoc", description="stations talk directly (IBSS) or every frame goes through the access point"
    )
    multicast: bool = Field(
        False, description="one group-addressed frame per sample (LCM, UDP multicast) or one unicast per reader (DDS)"
    )
    retry_limit: int = Field(
        7, ge=0, le=255, description="retransmissions of a unicast frame (dot11ShortRetryLimit, default 7)"
    )
    background_stations: int = Field(0, ge=0, le=500, description="other stations on the channel")
    background_load: float = Field(
        0.0, ge=0.0, le=0.95, description="share of the airtime the background stations take"
    )
    background_frame_bytes: int = Field(
        1500, ge=1, le=2304, description="MSDU size of a background frame (collision length)"
    )
    frame_error_rate: Probability = Field(
        0.0, description="probability that noise or interference corrupts one attempt at one receiver"
    )

    @model_validator(mode="after")
    def _rates(self) -> "WifiMedium":
        data = {"b": DSSS_RATES, "g": OFDM_RATES, "n": HT_RATES_SGI if self.short_gi else HT_RATES}[self.standard]
        if self.data_rate_mbps not in data:
            raise ValueError(f"data_rate_mbps={self.data_rate_mbps:g} is not an 802.11{self.standard} rate "
                             f"(one of {', '.join(f'{r:g}' for r in data)})")
        basic = DSSS_RATES if self.standard == "b" else DSSS_RATES + OFDM_RATES
        if self.basic_rate_mbps not in basic:
            raise ValueError(f"basic_rate_mbps={self.basic_rate_mbps:g} is not a basic rate of 802.11"
                             f"{self.standard} (one of {', '.join(f'{r:g}' for r in basic)})")
        if self.short_preamble and self.standard == "b" and self.data_rate_mbps == 1.0:
            raise ValueError("short_preamble: 1 Mbit/s has only the long PPDU format (IEEE 802.11 16.2.2.3)")
        if self.background_load > 0.0 and self.background_stations == 0:
            raise ValueError("background_load > 0 needs background_stations > 0")
        return self


def _medium_model(v: Any) -> str:
    return (v.get("model", "fifo") if isinstance(v, dict) else getattr(v, "model", "fifo"))


#: ``shared_medium:`` is a FIFO server (``model: fifo``, the default) or the 802.11 channel (``model: wifi``)
MediumSettings = Annotated[Union[Annotated[SharedMedium, Tag("fifo")], Annotated[WifiMedium, Tag("wifi")]],
                           Discriminator(_medium_model)]


Topic = Literal["pose", "candidate", "input"]
#: a link end: a robot's index (its agent) or the simulator
Endpoint = Union[Annotated[int, Field(ge=0)], Literal["sim"]]


class LinkSelector(BaseModel):
    """Which links a setting applies to: those of one robot (to and from it), one sender -> receiver
    pair, every link from a sender or into a receiver, or (nothing given) every link."""

    model_config = _STRICT
    robot: Optional[Annotated[int, Field(ge=0)]] = Field(None, description="every link to or from this robot")
    sender: Optional[Endpoint] = Field(None, description="links from this robot index or 'sim'")
    receiver: Optional[Endpoint] = Field(None, description="links into this robot index or 'sim'")

    @model_validator(mode="after")
    def _one_way(self) -> "LinkSelector":
        if self.robot is not None and (self.sender is not None or self.receiver is not None):
            raise ValueError("give either robot or sender/receiver, not both")
        return self

    def matches(self, src: str, dst: str) -> bool:
        """Whether the link from node ``src`` to node ``dst`` (``agent3``, ``sim``) is selected."""
        def name(end) -> str:
            return "sim" if end == "sim" else f"agent{end}"
        if self.robot is not None:
            return name(self.robot) in (src, dst)
        return ((self.sender is None or name(self.sender) == src)
                and (self.receiver is None or name(self.receiver) == dst))

    def robots(self) -> list[int]:
        return [r for r in (self.robot, self.sender, self.receiver) if isinstance(r, int)]


class LinkOverride(LinkSelector):
    """Conditions of the selected links that differ from the profile, for the whole run."""

    delay_ms: Optional[float] = Field(None, ge=0.0, description="fixed one-way delay in ms")
    jitter_ms: Optional[float] = Field(None, ge=0.0, description="jitter in ms")
    loss: Optional[LossSettings] = Field(None, description="the loss process of these links")


class LinkEvent(LinkSelector):
    """A window of time in which the selected links change: an outage, a loss rate, a delay."""

    start_s: float = Field(ge=0.0, description="simulated time the window opens, s")
    end_s: float = Field(gt=0.0, description="simulated time the window closes, s")
    outage: bool = Field(False, description="every packet on these links is lost")
    loss: Optional[LossSettings] = Field(None, description="the loss process during the window")
    delay_ms: Optional[float] = Field(None, ge=0.0, description="the one-way delay during the window, ms")

    @model_validator(mode="after")
    def _window(self) -> "LinkEvent":
        if self.end_s <= self.start_s:
            raise ValueError(f"end_s={self.end_s} must be after start_s={self.start_s}")
        if not self.outage and self.loss is None and self.delay_ms is None:
            raise ValueError("an event changes something: give outage, loss or delay_ms")
        return self


Point = tuple[float, float]


class Ns3Settings(BaseModel):
    """Where the stations stand in ns-3 (``backend: ns3``, docs/ns3-backend.md): robot i's station at
    ``scale`` · (x_i, y_i) + ``offset`` (metres), moved with every pose the simulator publishes; the
    simulator's station, the access point or background sink and the background stations near it."""

    model_config = _STRICT
    scale: float = Field(1.0, gt=0.0, description="radio metres per metre of the robots' plane")
    offset: Point = Field((0.0, 0.0), description="radio position of the robots' origin, m")
    sim_position: Point = Field((0.0, 0.0), description="the simulator's station (and the AP or sink), m")
    background_radius_m: float = Field(5.0, gt=0.0, description="background stations on a circle this wide")
    # ns-3's LogDistancePropagationLossModel and YansWifiPhy defaults (ns-3.44 attribute defaults)
    path_loss_exponent: float = Field(3.0, gt=0.0, description="log-distance path-loss exponent")
    reference_loss_db: float = Field(46.6777, description="path loss at 1 m, dB (Friis at 2.4 GHz)")
    tx_power_dbm: float = Field(16.0206, description="transmit power of every station, dBm")


class NetworkProfile(BaseModel):
    """How the emulated network treats every message (ideal: lossless, no delay)."""

    model_config = _STRICT
    name: str = Field("ideal", description="profile name, for reports")
    delay_ms: float = Field(0.0, ge=0.0, description="fixed one-way delay of every packet in ms")
    jitter_ms: float = Field(0.0, ge=0.0, description="jitter in ms (half-width if uniform, std if normal)")
    jitter_distribution: Literal["uniform", "normal"] = "uniform"
    reorder: bool = Field(
        False, description="let jitter reorder packets of one link (false: each link stays FIFO)"
    )
    loss: LossSettings = NoLoss()
    bandwidth_kbps: Optional[float] = Field(
        None, gt=0.0, description="per-link capacity in kbit/s (None: unlimited)"
    )
    queue_packets: Optional[int] = Field(
        None, ge=1, description="packets that may wait for the link/medium; more are dropped (None: unlimited)"
    )
    shared_medium: Optional[MediumSettings] = Field(
        None, description="one shared half-duplex channel instead of per-link bandwidth (model: fifo | wifi)"
    )
    mac_overhead_bytes: int = Field(0, ge=0, description="link-layer bytes added to every packet")
    topics: tuple[Topic, ...] = Field(
        ("pose", "candidate", "input"), description="data topics the emulation applies to"
    )
    timebase: Literal["source", "arrival"] = Field(
        "source",
        description="delays count from the sender's source timestamp (same-clock hosts) "
        "or from the arrival at the receiver (hosts without synchronised clocks)",
    )
    links: tuple[LinkOverride, ...] = Field((), description="per-robot or per-pair conditions")
    events: tuple[LinkEvent, ...] = Field((), description="windows of time in which links change")
    backend: Literal["analytic", "ns3"] = Field(
        "analytic", description="who computes the channel: netem's models, or ns-3's 802.11 (inproc engine)"
    )
    ns3: Ns3Settings = Field(Ns3Settings(), description="station geometry of the ns3 backend")

    @model_validator(mode="after")
    def _one_capacity(self) -> "NetworkProfile":
        if self.shared_medium is not None and self.bandwidth_kbps is not None:
            raise ValueError("give either bandwidth_kbps (per link) or shared_medium, not both")
        if isinstance(self.shared_medium, WifiMedium) and self.mac_overhead_bytes:
            raise ValueError("mac_overhead_bytes: the wifi medium adds the 802.11 framing itself; leave it 0")
        if self.backend == "ns3" and not isinstance(self.shared_medium, WifiMedium):
            raise ValueError("backend: ns3 simulates an 802.11 channel: give shared_medium: {model: wifi, ...}")
        return self

    @property
    def can_lose(self) -> bool:
        """Packets may be dropped (a loss model, a queue limit, a lossy link or an event): senders
        must re-send."""
        return (self.loss.mean_rate > 0.0 or self.queue_packets is not None
                or any(o.loss is not None and o.loss.mean_rate > 0.0 for o in self.links)
                or any(e.outage or (e.loss is not None and e.loss.mean_rate > 0.0) for e in self.events))

    @property
    def is_ideal(self) -> bool:
        """Nothing is delayed, lost or rate-limited, anywhere, at any time."""
        return (self.delay_ms == 0.0 and self.jitter_ms == 0.0 and self.loss.mean_rate == 0.0
                and self.bandwidth_kbps is None and self.shared_medium is None and not self.links
                and not self.events)

    def for_link(self, src: str, dst: str) -> "NetworkProfile":
        """The profile of one link: this one with the overrides that select it applied in order."""
        update: dict = {}
        for o in self.links:
            if o.matches(src, dst):
                update.update({k: getattr(o, k) for k in ("delay_ms", "jitter_ms", "loss")
                               if getattr(o, k) is not None})
        return self.model_copy(update=update) if update else self
