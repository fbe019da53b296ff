"""One robot's controller: optimizer + codec, speaking in messages.

Both engines drive the same :class:`Agent`: the in-process engine calls its
methods for all agents phase by phase; the agent process (DDS engine) calls
them in a loop around a transport. Per time step::

    agent.start_step(k, poses)          # z(k) from the simulator
    for p in range(p̄):
        msg = agent.propose(p)          # encode own candidate, publish msg
        agent.receive(p, inbox)         # others' latest messages -> convex-like check
    inp = agent.finish_step()           # applied input u_i(k|k)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional

import numpy as np

from agents.codecs import Codec
from agents.gate import Gate
from agents.optimizer import DistributedOptimizer
from netem.messages import Candidate, Input


@dataclass
class MessageStats:
    """What this agent sent and what became of the messages it awaited."""

    sent: int = 0
    expected: int = 0  # (step, iteration, peer) messages this agent awaited
    received: int = 0  # ... of which the awaited one itself arrived in time
    newer: int = 0  # ... a newer one was used instead (the awaited one was skipped)
    stale: int = 0  # ... an older, not yet used one was used
    missing: int = 0  # ... nothing new: the step of that peer was taken as zero

    @property
    def received_fraction(self) -> float:
        return self.received / self.expected if self.expected else 1.0


class Agent:
    """Robot ``i``'s DMPC controller (Algorithm 1 plus encoding/decoding)."""

    def __init__(self, optimizer: DistributedOptimizer, codec: Codec):
        self.opt = optimizer
        self.codec = codec
        self.i, self.n = optimizer.i, optimizer.n
        self.gate = Gate(self.i, self.n, codec, optimizer.lower, optimizer.upper, optimizer.settings.iterations)
        self.k = -1
        self.stats = MessageStats()
        # newest candidate of each peer taken this step: (iteration p, decoded u_j)
        self._used: dict[int, tuple[int, np.ndarray]] = {}
        self._own: Optional[np.ndarray] = None
        self._wire = (codec.wire_id, codec.fingerprint)  # fixed for the run; derived anew per call

    def start_step(self, k: int, z: np.ndarray) -> None:
        """Begin step k at the measured formation state z(k), (N, 3)."""
        self._begin(k)
        self.opt.start_step(z)

    def _begin(self, k: int) -> None:
        self.k = k
        self._used.clear()

    def propose(self, p: int) -> Candidate:
        """Iteration p: compute, encode and return the own candidate message."""
        return self.proposed(p, self.opt.propose())

    def proposed(self, p: int, own: np.ndarray) -> Candidate:
        """The own candidate message of iteration p, whose candidate ``own`` (kept) was computed."""
        self._own = own
        self.stats.sent += 1
        wire_id, fingerprint = self._wire
        return Candidate(sender=self.i, k=self.k, p=p, codec=wire_id, model=fingerprint,
                         code=self.codec.pack(self._own))

    def admit(self, msgs) -> list[Candidate]:
        """The received candidates that pass this agent's gate (:mod:`agents.gate`); the rest counted."""
        return self.gate.admit(msgs, self.k)

    def receive(self, p: int, inbox: Mapping[int, Candidate]) -> None:
        """Finish iteration p with the newest admitted message per peer (the policy chose them).

        A message newer than the awaited (k, p) is used (paper section 5.3); an
        older one is used if it has not been used yet.
        """
        candidates: dict[int, Optional[np.ndarray]] = {self.i: self._own}
        for j in range(self.n):
            if j == self.i:
                continue
            self.stats.expected += 1
            candidates[j] = self._take(j, p, inbox.get(j))
        self.opt.update(candidates)

    def received_all(self, p: int) -> None:
        """Iteration p ended with every peer's candidate of (k, p), admitted (the lossless lock-step
        loop, cosim/engines/lossless.py, ran the check in C): count them."""
        self._count_all_received(1)

    def ran_exact_step(self, k: int, count: int) -> None:
        """Step k and its ``count`` iterations ran in C, every candidate exchanged exactly
        (cosim/engines/lossless.py): begin the step as :meth:`start_step` does and count the messages."""
        self._begin(k)
        self.stats.sent += count
        self._count_all_received(count)

    def _count_all_received(self, iterations: int) -> None:
        """``iterations`` iterations in which every awaited peer's candidate arrived on time."""
        self.stats.expected += iterations * (self.n - 1)
        self.stats.received += iterations * (self.n - 1)

    def _take(self, j: int, p: int, msg: Optional[Candidate]) -> Optional[np.ndarray]:
        prev = self._used.get(j)
        fresh = msg is not None and msg.k == self.k and (prev is None or msg.p > prev[0])
        if fresh and not self.gate.admitted(msg) and not self.gate.admit([msg], self.k):
            fresh = False  # handed in without passing the gate, and it does not pass it
        if fresh:
            prev = self._used[j] = (msg.p, self.gate.trajectory(msg))
        if prev is None or (prev[0] < p and not fresh):
            self.stats.missing += 1
            return None
        if prev[0] == p:
            self.stats.received += 1  # on time, or a newer one taken early and reused now
        elif prev[0] > p:
            self.stats.newer += 1
        else:
            self.stats.stale += 1
        return prev[1]

    def finish_step(self) -> Input:
        """Applied input u_i(k|k) with the agent's own view of the (unscaled) cost."""
        v, omega = self.opt.applied_input().tolist()
        return Input(robot=self.i, k=self.k, v=v, omega=omega,
                     cost=float(self.opt.unscaled_cost()))
