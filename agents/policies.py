"""Communication policies (paper section 5.3): how long an agent waits for its peers.

A policy fills the agent's *inbox* (one candidate per peer) for iteration
(k, p) from what arrives on the candidate topic, and counts what it skips. Its
:meth:`gather` is a loop (:mod:`netem.io`): it yields ``Receive("candidate", t)``
and ``Send("candidate", own)`` (a re-send), so the same code waits on DDS and on
the in-process engine's virtual clock.

- :class:`WaitPolicy` ("waiting"): wait until every peer's (k, p) or a newer one
  is in, re-sending the own message every R ms meanwhile; bounded by ``max_wait_s``.
- :class:`NoWaitPolicy` ("not waiting"): a deadline of δt/p̄ per iteration; move
  on with the latest information available.

Which message of a peer goes into the inbox: the awaited (k, p) if it has
arrived; otherwise the newest one of step k that has (paper 5.3: "if robot î
waits for messages with number k ... but receives message numbered k+1 from
one, it uses this message"); otherwise nothing new (the agent counts it
missing). Messages newer than (k, p), of this step or later ones, are held for
their own iteration. So when a
peer's (k, p+1) overtakes another peer's (k, p) -- on a loaded host or through
jitter -- it is still used at iteration p+1, not p, and with a lossless network
every agent sees exactly the messages of its iteration whatever the arrival
order: the ``dds`` engine then reproduces ``inproc`` bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Optional, Union

from agents.settings import ControllerSettings, PolicySettings
from dmpc.errors import RunError
from netem.io import Clock, Loop, Receive, Send
from netem.messages import Candidate


class CommunicationTimeout(RunError, TimeoutError):
    """A waiting agent did not hear from every peer within ``policy.max_wait_s``."""


@dataclass
class PolicyStats:
    resends: int = 0
    deadline_misses: int = 0  # iterations that ended without every awaited message
    late: int = 0  # samples of an earlier step that arrived after it ended (discarded)


Inbox = dict[int, Candidate]
#: the agent's gate: which of the arrived samples may enter (agents.gate.Gate)
Admit = Callable[[list], list]


def _all(msgs: list) -> list:
    return msgs


class _Gathering:
    """The messages of each peer not yet used, by (k, p): the awaited one is preferred."""

    stats: PolicyStats

    def __init__(self) -> None:
        self._held: dict[int, dict[tuple[int, int], Candidate]] = {}

    def _take_in(self, arrivals: Iterable[Candidate], k: int, p: int) -> None:
        held = self._held
        for msg in arrivals:
            if msg.k < k:
                self.stats.late += 1
            elif msg.k > k or msg.p >= p:  # an older one of this step is of no use any more
                box = held.get(msg.sender)
                if box is None:
                    box = held[msg.sender] = {}
                box[(msg.k, msg.p)] = msg

    def _prune(self, k: int, p: int) -> None:
        """Forget what is older than (k, p) (the agent moved on, e.g. skipped steps)."""
        kp = (k, p)
        for held in self._held.values():
            if held:
                for key in [key for key in held if key < kp]:
                    del held[key]

    def _ready(self, peers: list[int], inbox: Inbox, k: int, p: int) -> bool:
        """Every peer's (k, p) or a newer one has arrived."""
        held = self._held
        for j in peers:
            if not held.get(j):
                m = inbox.get(j)
                if m is None or m.k < k or (m.k == k and m.p < p):
                    return False
        return True

    def _select(self, peers: list[int], inbox: Inbox, k: int, p: int) -> None:
        """Put each peer's awaited (k, p), else its newest, into the inbox; drop what is used up."""
        for j in peers:
            held = self._held.get(j)
            if not held:
                continue
            msg = held.get((k, p))
            if msg is None:
                same_step = [key for key in held if key[0] == k]
                if not same_step:  # only later steps' messages: they wait for their step
                    continue
                msg = held[max(same_step)]
            inbox[j] = msg
            used = max((msg.k, msg.p), (k, p + 1))  # a newer one used now makes the ones before it useless
            for key in [key for key in held if key < used]:
                del held[key]


class WaitPolicy(_Gathering):
    """Wait for every awaited message, re-sending the own one every ``resend_ms``."""

    name = "wait"

    def __init__(self, settings: PolicySettings):
        super().__init__()
        self.resend_s = settings.resend_ms / 1000.0
        self.max_wait_s = settings.max_wait_s
        self.stats = PolicyStats()

    def gather(self, k: int, p: int, peers: list[int], inbox: Inbox, now: Clock, own: Candidate,
               started: float, admit: Admit = _all) -> Loop:
        """Fill ``inbox`` for (k, p) with what ``admit`` lets in, re-sending ``own`` every R ms meanwhile."""
        self._prune(k, p)
        t = now()
        give_up, next_resend = t + self.max_wait_s, t + self.resend_s
        while not self._ready(peers, inbox, k, p):
            if t >= give_up:
                missing = [j for j in peers if not self._ready([j], inbox, k, p)]
                raise CommunicationTimeout(
                    f"no candidate (k={k}, p={p}) from robots {missing} within {self.max_wait_s} s"
                )
            if t >= next_resend:
                yield Send("candidate", own)
                self.stats.resends += 1
                next_resend = t + self.resend_s
            self._take_in(admit((yield Receive("candidate", max(0.0, min(next_resend, give_up) - t)))), k, p)
            t = now()
        self._select(peers, inbox, k, p)


class NoWaitPolicy(_Gathering):
    """Keep the real-time budget: at most ``deadline_s`` (default τ/p̄, τ the step's tick) per iteration."""

    name = "no-wait"

    def __init__(self, settings: PolicySettings, controller: ControllerSettings, tick_s: Optional[float] = None):
        """``tick_s``: the clock time of a step (default δt; less in a run faster than real time)."""
        super().__init__()
        self.deadline_s = settings.deadline_s or (tick_s or controller.dt) / controller.iterations
        self.stats = PolicyStats()

    def gather(self, k: int, p: int, peers: list[int], inbox: Inbox, now: Clock, own: Candidate,
               started: float, admit: Admit = _all) -> Loop:
        """Fill ``inbox`` for (k, p) with what ``admit`` lets in before ``started`` + the deadline."""
        self._prune(k, p)
        deadline = started + self.deadline_s
        done = self._ready(peers, inbox, k, p)
        while not done:
            t = now()
            if t >= deadline:
                break
            self._take_in(admit((yield Receive("candidate", deadline - t))), k, p)
            done = self._ready(peers, inbox, k, p)
        if not done:
            self.stats.deadline_misses += 1
        self._select(peers, inbox, k, p)


Policy = Union[WaitPolicy, NoWaitPolicy]


def make_policy(settings: PolicySettings, controller: ControllerSettings, tick_s: Optional[float] = None) -> Policy:
    if settings.name == "wait":
        return WaitPolicy(settings)
    return NoWaitPolicy(settings, controller, tick_s)
