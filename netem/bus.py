"""The in-memory bus of the ``inproc`` engine: DDS semantics without the network.

Every candidate published by one endpoint reaches every other endpoint's queue,
in publication order, as a keyed DDS topic with enough history would deliver it
on loopback. Each endpoint has its own virtual clock, advanced only by waiting
in :meth:`BusEndpoint.poll_candidates`, so a waiting policy that would block
forever times out in virtual time instead of hanging the process.
"""

from __future__ import annotations

from collections import deque

from netem.messages import Candidate


class InMemoryBus:
    """Fan-out of candidate samples between the endpoints of one process."""

    def __init__(self) -> None:
        self._endpoints: dict[int, "BusEndpoint"] = {}

    def endpoint(self, owner: int) -> "BusEndpoint":
        ep = self._endpoints[owner] = BusEndpoint(self, owner)
        return ep

    def _deliver(self, msg: Candidate, sender: int) -> None:
        for owner, ep in self._endpoints.items():
            if owner != sender:
                ep.queue.append(msg)


class BusEndpoint:
    """One agent's side of the bus; a :class:`agents.policies.CandidateSource`."""

    def __init__(self, bus: InMemoryBus, owner: int):
        self.bus, self.owner = bus, owner
        self.queue: deque[Candidate] = deque()
        self.clock = 0.0
        self.published = 0

    def publish(self, msg: Candidate) -> None:
        self.published += 1
        self.bus._deliver(msg, self.owner)

    def poll_candidates(self, timeout_s: float) -> list[Candidate]:
        if not self.queue:
            self.clock += timeout_s  # nothing will arrive: waiting only passes time
            return []
        out = list(self.queue)
        self.queue.clear()
        return out

    def now(self) -> float:
        return self.clock

    def advance_to(self, t: float) -> None:
        """Engine pacing: no endpoint clock runs behind simulated time."""
        self.clock = max(self.clock, t)
