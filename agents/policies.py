"""Communication policies (paper section 5.3): how long an agent waits for its peers.

A policy fills the agent's *inbox* (newest candidate per peer) for iteration
(k, p) from a :class:`CandidateSource`. Both policies use a message newer than
the awaited one when it comes first, and count what they skip.

- :class:`WaitPolicy` ("waiting"): wait until every peer's (k, p) or newer is in,
  re-sending the own message every R ms meanwhile; bounded by ``max_wait_s``.
- :class:`NoWaitPolicy` ("not waiting"): a deadline of δt/p̄ per iteration; move
  on with the latest information available.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Union

from agents.settings import ControllerSettings, PolicySettings
from netem.messages import Candidate


class CommunicationTimeout(TimeoutError):
    """A waiting agent did not hear from every peer within ``policy.max_wait_s``."""


class CandidateSource(Protocol):
    """Where an agent's candidate messages arrive (a DDS reader, the in-memory bus)."""

    def poll_candidates(self, timeout_s: float) -> list[Candidate]:
        """Samples arrived since the last call; block at most timeout_s if there are none."""

    def now(self) -> float:
        """Monotonic time in s (wall clock, or the engine's virtual clock)."""


@dataclass
class PolicyStats:
    resends: int = 0
    deadline_misses: int = 0  # iterations that ended without every awaited message
    late: int = 0  # samples of an earlier step that arrived after it ended (discarded)


Inbox = dict[int, Candidate]


def fold(inbox: Inbox, msg: Candidate, k: int, stats: PolicyStats) -> None:
    """Keep the newest sample per sender; drop samples of earlier steps."""
    if msg.k < k:
        stats.late += 1
        return
    old = inbox.get(msg.sender)
    if old is None or (msg.k, msg.p) > (old.k, old.p):
        inbox[msg.sender] = msg


def complete(inbox: Inbox, peers: list[int], k: int, p: int) -> bool:
    """Every peer's (k, p) or a newer one is in."""
    return all(j in inbox and (inbox[j].k, inbox[j].p) >= (k, p) for j in peers)


class WaitPolicy:
    """Wait for every awaited message, re-sending the own one every ``resend_ms``."""

    name = "wait"

    def __init__(self, settings: PolicySettings):
        self.resend_s = settings.resend_ms / 1000.0
        self.max_wait_s = settings.max_wait_s
        self.stats = PolicyStats()

    def gather(self, k: int, p: int, peers: list[int], inbox: Inbox, source: CandidateSource,
               resend: Callable[[], None], started: float) -> None:
        now = source.now()
        give_up, next_resend = now + self.max_wait_s, now + self.resend_s
        while not complete(inbox, peers, k, p):
            if now >= give_up:
                missing = [j for j in peers if j not in inbox or (inbox[j].k, inbox[j].p) < (k, p)]
                raise CommunicationTimeout(
                    f"no candidate (k={k}, p={p}) from robots {missing} within {self.max_wait_s} s"
                )
            if now >= next_resend:
                resend()
                self.stats.resends += 1
                next_resend = now + self.resend_s
            for msg in source.poll_candidates(max(0.0, min(next_resend, give_up) - now)):
                fold(inbox, msg, k, self.stats)
            now = source.now()


class NoWaitPolicy:
    """Keep the real-time budget: at most ``deadline_s`` (default δt/p̄) per iteration."""

    name = "no-wait"

    def __init__(self, settings: PolicySettings, controller: ControllerSettings):
        self.deadline_s = settings.deadline_s or controller.dt / controller.iterations
        self.stats = PolicyStats()

    def gather(self, k: int, p: int, peers: list[int], inbox: Inbox, source: CandidateSource,
               resend: Callable[[], None], started: float) -> None:
        deadline = started + self.deadline_s
        while True:
            now = source.now()
            done = complete(inbox, peers, k, p)
            if done or now >= deadline:
                break
            for msg in source.poll_candidates(deadline - now):
                fold(inbox, msg, k, self.stats)
        if not done:
            self.stats.deadline_misses += 1


Policy = Union[WaitPolicy, NoWaitPolicy]


def make_policy(settings: PolicySettings, controller: ControllerSettings) -> Policy:
    if settings.name == "wait":
        return WaitPolicy(settings)
    return NoWaitPolicy(settings, controller)
