"""The medium relay: the DDS engine's one picture of the emulated network.

When a run's network is emulated, every data writer publishes into the run's tx
partition and every reader reads only its own rx partition
(:mod:`netem.dds`). The relay is the process in between: it takes every sample
as sent (reliable, keep-all), offers it to the run's
:class:`netem.network.Network` at its source time, and publishes each delivery,
the sample's own bytes, into the receiver's partition at its delivery time on
the wall clock. So the links and the shared medium are modelled once for all
nodes, exactly as the in-process engine's virtual bus does: contention between
senders is real, not a per-receiver approximation.

The relay adds one loopback hop (~0.1-0.3 ms) to every sample; a delivery is
published when it is due or, on a loaded host, later (never earlier). Samples
offered out of source-time order (two senders within a fraction of a
millisecond) are served by the shared medium in their arrival order.
"""

from __future__ import annotations

import time
from typing import Any, Optional

from netem.dds import Node, clock, rx_partition, take_bytes, tx_partition
from netem.dds_types import DATA_QOS, RECORDER_QOS
from netem.ddsconfig import DdsNetwork
from netem.messages import DATA_TOPICS
from netem.messages import TOPICS as PLAIN
from netem.network import Network
from netem.settings import NetworkProfile
from netem.topology import MEDIUM, Roster
from netem.wire import decode

#: after STOP, keep delivering what is in flight for at most this long, s
DRAIN_S = 2.0


class MediumRelay(Node):
    """Takes every sample from the tx partition and delivers it through the network model."""

    raise_on_stop = False

    def __init__(self, roster: Roster, profile: NetworkProfile, seed: int, dt: float, *, domain_id: int,
                 run_id: str, network: Optional[DdsNetwork] = None):
        super().__init__(MEDIUM, 0, roster, domain_id=domain_id, run_id=run_id, network=network, relayed=True)
        self.model = Network(profile, seed, roster, dt)
        self.offered = 0
        self.delivered = 0
        self.lag_max_s = 0.0  # how late a delivery was published at worst (host load)
        tx = tx_partition(run_id)
        writers = {"candidate": roster.agents, "pose": 1, "input": roster.agents}
        self._in = {}
        for topic in DATA_TOPICS:
            rd = self._in[topic] = self.reader(topic, RECORDER_QOS, tx)
            self.expect(f"{topic} reader (tx) <- writers", rd, writers[topic])
        self._out = {}
        for topic in DATA_TOPICS:
            for dst in sorted({d for src in self._sources(topic) for d in roster.topology(topic, src)}):
                w = self._out[(topic, dst)] = self.writer(topic, DATA_QOS, rx_partition(run_id, dst),
                                                          key=f"{topic}>{dst}")
                self.expect(f"{topic} writer (rx) -> {dst}", w, 1)
        self.expect("control reader <- simulator", self._control_r, 1)
        self.add_pump(self._offer)

    def _sources(self, topic: str) -> list[str]:
        return ["sim"] if topic == "pose" else self.roster.agent_names()

    def _offer(self) -> None:
        """Every sample that arrived in the tx partition, into the network model at its source time."""
        now = clock()
        for topic, rd in self._in.items():
            kind = PLAIN[topic]
            for data, info in take_bytes(rd):
                msg = decode(kind, data)
                t_send = min(self.to_local(info.source_timestamp), now)
                self.model.send(t_send, topic, Roster.sender(topic, msg), msg, len(data), item=data)
                self.offered += 1

    def _deliver(self) -> None:
        """Publish every delivery that is due, each into its receiver's partition."""
        now = clock()
        while True:
            due = self.model.run_until(now)
            if not due:
                return
            for d in due:
                self.lag_max_s = max(self.lag_max_s, now - d.t)
                self.write_bytes(self._out[(d.topic, d.dst)], d.msg, d.topic)
                self.delivered += 1

    def serve(self, bound_s: float) -> Optional[str]:
        """Relay until STOP (then drain what is in flight), at most ``bound_s``; returns an error or None."""
        end = clock() + bound_s
        while self.stop is None:
            if clock() >= end:
                return f"no STOP within {bound_s:.0f} s"
            self.pump()
            self._deliver()
            nxt = self.model.next_time()
            left = min(end, nxt if nxt is not None else end) - clock()
            if left > 0.0:
                self.wait(min(left, 0.05))
        drain = clock() + DRAIN_S
        while self.model.next_time() is not None and clock() < drain:
            self.pump()
            self._deliver()
            time.sleep(max(0.0, min(0.01, (self.model.next_time() or clock()) - clock())))
        return None

    def stats(self) -> dict[str, Any]:
        return {**self.model.stats(), "relay": {"offered": self.offered, "delivered": self.delivered,
                                                "lag_max_ms": 1e3 * self.lag_max_s}}

