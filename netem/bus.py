"""The in-memory bus of the ``inproc`` engine: DDS semantics without the network.

Every candidate published by one endpoint reaches every other endpoint's queue,
in publication order, as a keyed DDS topic with enough history would deliver it
on loopback. Each endpoint has its own virtual clock, advanced only by waiting
in :meth:`BusEndpoint.poll_candidates`, so a waiting policy that would block
forever times out in virtual time instead of hanging the process.

With a network profile (``InMemoryBus(network=profile, seed=s)``) every
candidate goes through the same link models as on DDS (:mod:`netem.links`), on
the virtual clocks: sent at the sender's clock, held until its delivery time,
lost or queued per link; with a shared medium, one medium for all endpoints.
Without one (the default) nothing changes: delivery is immediate and lossless.

Re-sending (``repeat_s``): the engine steps the agents phase by phase, so a
peer cannot re-send while another agent waits. Instead the bus repeats a
candidate that a link dropped every ``repeat_s`` of virtual time, on that link,
until it gets through or ``max_repeats`` is used up: what the DDS agents do by
re-sending while anyone may wait for them (the ``wait`` policy). The repeats are
counted as the sender's re-sends.
"""

from __future__ import annotations

from collections import deque
from typing import Optional

from netem.delivery import DeliveryQueue
from netem.links import Medium, NodeEmulator, wire_bytes
from netem.messages import Candidate
from netem.settings import NetworkProfile
from netem.wire import payload_size


def _name(owner: int) -> str:
    return f"agent{owner}"


class InMemoryBus:
    """Fan-out of candidate samples between the endpoints of one process."""

    def __init__(self, network: Optional[NetworkProfile] = None, seed: int = 0,
                 repeat_s: Optional[float] = None, max_repeats: int = 0) -> None:
        self._endpoints: dict[int, "BusEndpoint"] = {}
        self.repeat_s, self.max_repeats = repeat_s, max_repeats
        self.network = network if network is not None and "candidate" in network.topics else None
        self.seed = seed
        self.medium: Optional[Medium] = None
        if self.network is not None and self.network.shared_medium is not None:
            self.medium = Medium(self.network.shared_medium, self.network.queue_packets)

    def endpoint(self, owner: int) -> "BusEndpoint":
        ep = self._endpoints[owner] = BusEndpoint(self, owner)
        if self.network is not None:
            ep.emulator = NodeEmulator(self.network, self.seed, _name(owner),
                                       topology=lambda topic, src: [], medium=self.medium)
        return ep

    def _deliver(self, msg: Candidate, sender: int) -> None:
        if self.network is None:
            for owner, ep in self._endpoints.items():
                if owner != sender:
                    ep.queue.append(msg)
            return
        t = self._endpoints[sender].clock
        wire = wire_bytes(payload_size(msg), True, self.network.mac_overhead_bytes)
        receivers = [ep for owner, ep in sorted(self._endpoints.items()) if owner != sender]
        slot = None
        if self.medium is not None:
            slot = self.medium.occupy(t, wire, len(receivers))
        for rank, ep in enumerate(receivers):
            link = ep.emulator.link("candidate", _name(sender))
            if self.medium is not None and slot is None:  # the sender's queue was full
                link.stats.packets += 1
                link.stats.queue_dropped += 1
                t_deliver = None
            else:
                t_deliver = link.transmit(t, wire, slot(rank) if slot is not None else None)
            if t_deliver is None and self.repeat_s:
                t_deliver = self._repeat(link, t, wire, sender)
            if t_deliver is not None:
                ep.pending.push(t_deliver, t, msg)

    def _repeat(self, link, t: float, wire: int, sender: int) -> Optional[float]:
        """Delivery time of the first repeat of a dropped packet that gets through, if any."""
        for m in range(1, self.max_repeats + 1):
            t_m = t + m * self.repeat_s
            self._endpoints[sender].repeats += 1
            slot = self.medium.occupy(t_m, wire, 1) if self.medium is not None else None
            if self.medium is not None and slot is None:
                link.stats.packets += 1
                link.stats.queue_dropped += 1
                continue
            t_deliver = link.transmit(t_m, wire, slot(0) if slot is not None else None)
            if t_deliver is not None:
                return t_deliver
        return None


class BusEndpoint:
    """One agent's side of the bus; a :class:`agents.policies.CandidateSource`."""

    def __init__(self, bus: InMemoryBus, owner: int):
        self.bus, self.owner = bus, owner
        self.queue: deque[Candidate] = deque()
        self.pending: DeliveryQueue = DeliveryQueue()  # emulated network: held until delivery
        self.emulator: Optional[NodeEmulator] = None
        self.clock = 0.0
        self.published = 0
        self.repeats = 0  # dropped candidates of this sender repeated by the bus

    def publish(self, msg: Candidate) -> None:
        self.published += 1
        self.bus._deliver(msg, self.owner)

    def poll_candidates(self, timeout_s: float) -> list[Candidate]:
        if self.emulator is not None:
            return self._poll_emulated(timeout_s)
        if not self.queue:
            self.clock += timeout_s  # nothing will arrive: waiting only passes time
            return []
        out = list(self.queue)
        self.queue.clear()
        return out

    def _poll_emulated(self, timeout_s: float) -> list[Candidate]:
        due = self.pending.pop_due(self.clock)
        if due:
            return due
        nxt = self.pending.next_time()
        if nxt is not None and nxt <= self.clock + timeout_s:
            self.clock = max(self.clock, nxt)  # wait exactly until the next delivery
            return self.pending.pop_due(self.clock)
        self.clock += timeout_s
        return []

    def now(self) -> float:
        return self.clock

    def advance_to(self, t: float) -> None:
        """Engine pacing: no endpoint clock runs behind simulated time."""
        self.clock = max(self.clock, t)

    def netem_stats(self) -> dict:
        return self.emulator.stats() if self.emulator is not None else {}
