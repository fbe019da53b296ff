"""The agent process's loop: one robot's controller around an injected transport.

Per time step k (docs/architecture.md, data flow; paper Algorithm 1 with the communication
of section 5.3)::

    z(k)  <- wait (bounded) for the poses of step k of every robot,
             re-sending the own input of step k-1 meanwhile (it may have been lost),
             and the own last candidate (a waiting peer may have lost it)
    agent.start_step(k, z)
    for p in 0..p̄-1:
        publish agent.propose(p)                    # own candidate u_i^[p+1]
        policy.gather(k, p, ...)                    # wait / no-wait, counts what it skips
        agent.receive(p, inbox)                     # newest message per peer
    publish agent.finish_step()                     # applied input u_i(k|k)

The transport is anything with the :class:`AgentLink` methods (the DDS
transport of :mod:`netem.dds`, or a test double); it raises whatever it raises
when the run is stopped, and this loop lets that through with its statistics
intact in :attr:`AgentLoop.stats`. Under ``realtime`` pacing an agent that fell
behind jumps to the newest step whose poses are all in (counted).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol

import numpy as np

from agents.agent import Agent
from agents.policies import CandidateSource, Inbox, Policy
from dmpc.errors import RunError
from netem.messages import Candidate, Input, Pose


class PoseTimeout(RunError, TimeoutError):
    """The poses of the next step did not arrive within the bound."""


class AgentLink(CandidateSource, Protocol):
    """What the agent loop needs from a transport."""

    def publish_candidate(self, msg: Candidate) -> None: ...

    def publish_input(self, msg: Input) -> None: ...

    def poll_poses(self, timeout_s: float) -> list[Pose]: ...


@dataclass
class LoopStats:
    """Per-agent figures of the process loop (beside the agent's and the policy's counters)."""

    steps: int = 0
    skipped_steps: int = 0  # realtime: steps whose poses were superseded before the agent got to them
    input_resends: int = 0
    candidate_resends: int = 0  # the last candidate of a step, re-sent while waiting for poses
    pose_wait_s: float = 0.0  # time spent waiting for poses (includes the others' computation)
    wall_time_s: float = 0.0
    round_s: list[float] = field(default_factory=list)  # per iteration: publish -> inbox complete/deadline


class AgentLoop:
    """Runs ``agent`` with ``policy`` over ``link`` for a run of ``steps`` steps."""

    def __init__(self, agent: Agent, policy: Policy, link: AgentLink, *, steps: int, iterations: int,
                 first_pose_timeout_s: float, pose_timeout_s: float, resend_s: Optional[float],
                 resend_input: bool = True, resend_candidate: bool = False):
        """While waiting for poses, every ``resend_s`` (backing off to 4x; None: never, the
        network loses nothing) re-send the own input (``resend_input``: the simulator may have
        lost it) and the own last candidate (``resend_candidate``: a peer still waiting for it
        would otherwise wait forever)."""
        self.agent, self.policy, self.link = agent, policy, link
        self.steps, self.iterations = steps, iterations
        self.first_pose_timeout_s, self.pose_timeout_s = first_pose_timeout_s, pose_timeout_s
        self.resend_s = resend_s
        self.resend_input, self.resend_candidate = resend_input, resend_candidate
        self._last_candidate: Optional[Candidate] = None
        self.peers = [j for j in range(agent.n) if j != agent.i]
        self.inbox: Inbox = {}
        self.stats = LoopStats()
        self._poses: dict[int, dict[int, Pose]] = {}  # step -> robot -> pose
        self._last_input: Optional[Input] = None

    def run(self) -> None:
        t0 = time.perf_counter()
        try:
            k = 0
            while k < self.steps:
                k, z = self._wait_poses(k)
                self._step(k, z)
                k += 1
        finally:
            self.stats.wall_time_s = time.perf_counter() - t0

    def _step(self, k: int, z: np.ndarray) -> None:
        a, link, pol = self.agent, self.link, self.policy
        a.start_step(k, z)
        for p in range(self.iterations):
            started = link.now()
            msg = a.propose(p)
            link.publish_candidate(msg)
            pol.gather(k, p, self.peers, self.inbox, link,
                       resend=lambda msg=msg: link.publish_candidate(msg), started=started)
            self.stats.round_s.append(link.now() - started)
            a.receive(p, self.inbox)
        self._last_candidate = msg
        inp = a.finish_step()
        link.publish_input(inp)
        self._last_input = inp
        self.stats.steps += 1

    def _wait_poses(self, k: int) -> tuple[int, np.ndarray]:
        """The newest step ≥ k whose poses of every robot are in, and z of that step."""
        link, n = self.link, self.agent.n
        t0 = link.now()
        bound = self.first_pose_timeout_s if self.stats.steps == 0 else self.pose_timeout_s
        resend = self.resend_s
        next_resend = t0 + resend if resend else float("inf")
        wait = 0.0
        while True:
            for pose in link.poll_poses(wait):
                if pose.k >= k and 0 <= pose.robot < n:
                    self._poses.setdefault(pose.k, {})[pose.robot] = pose
            full = [kk for kk, got in self._poses.items() if len(got) == n]
            if full:
                kk = max(full)
                got = self._poses[kk]
                self._poses = {s: v for s, v in self._poses.items() if s > kk}
                self.stats.skipped_steps += kk - k
                self.stats.pose_wait_s += link.now() - t0
                z = np.array([[got[r].x, got[r].y, got[r].theta] for r in range(n)], dtype=float)
                return kk, z
            now = link.now()
            if now - t0 >= bound:
                have = {s: sorted(v) for s, v in self._poses.items()}
                raise PoseTimeout(f"agent {self.agent.i}: no complete poses of step {k} within {bound:g} s "
                                  f"(robots heard per step: {have or 'none'})")
            if now >= next_resend and self._last_input is not None:
                self._resend_last()
                resend = min(2 * resend, 4 * self.resend_s)  # back off: the others may just be busy
                next_resend = now + resend
            wait = max(0.0, min(t0 + bound, next_resend) - now)

    def _resend_last(self) -> None:
        """Re-send what someone may still be waiting for: the own last input and candidate."""
        if self.resend_input:
            self.link.publish_input(self._last_input)
            self.stats.input_resends += 1
        if self.resend_candidate and self._last_candidate is not None:
            self.link.publish_candidate(self._last_candidate)
            self.stats.candidate_resends += 1

    def linger(self, wait_stop: Callable[[float], Optional[object]], bound_s: float) -> Optional[object]:
        """After the last step, until ``wait_stop(timeout)`` returns the STOP (bounded).

        The last input may have been lost on the way to the simulator, which waits
        for it: keep re-sending it (and the last candidate) meanwhile, as while
        waiting for poses.
        """
        end = self.link.now() + bound_s
        while True:
            left = end - self.link.now()
            if left <= 0.0:
                return None
            stop = wait_stop(min(left, self.resend_s) if self.resend_s else left)
            if stop is not None:
                return stop
            if self.resend_s and self._last_input is not None:
                self._resend_last()
