"""One robot's control loop over a run: the same code on DDS and on the in-process engine.

Per time step k (docs/architecture.md, data flow; paper Algorithm 1 with the
communication of section 5.3)::

    z(k)  <- wait (bounded) for the poses of step k of every robot,
             re-sending the own input of step k-1 meanwhile (it may have been lost),
             and the own last candidate (a waiting peer may have lost it)
    agent.start_step(k, z)
    for p in 0..p̄-1:
        send agent.propose(p)                       # own candidate u_i^[p+1]
        policy.gather(k, p, ...)                    # wait / no-wait, counts what it skips
        agent.receive(p, inbox)                     # newest message per peer
    send agent.finish_step()                        # applied input u_i(k|k)

after the last step, until STOP: keep re-sending the last input (the simulator
waits for it and it may have been lost).

:meth:`AgentLoop.run` is a loop in the sense of :mod:`netem.io`: it yields
``Send``/``Receive`` on the topics ``candidate``, ``pose``, ``input`` and
``control`` and never touches a transport, so DDS (:func:`netem.dds.drive`) and
the virtual-time bus (:class:`netem.bus.VirtualBus`) run exactly this code.
Whatever the driver throws in (a stopped run) passes through with the
statistics intact in :attr:`AgentLoop.stats`. Under ``realtime`` pacing an agent
that fell behind jumps to the newest step whose poses are all in (counted).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from agents.agent import Agent
from agents.policies import Inbox, Policy
from dmpc.errors import RunError
from netem.io import Clock, Loop, Receive, Send
from netem.messages import Candidate, CommandKind, Input, Pose


class PoseTimeout(RunError, TimeoutError):
    """The poses of the next step did not arrive within the bound."""


@dataclass
class LoopStats:
    """Per-agent figures of the process loop (beside the agent's and the policy's counters)."""

    steps: int = 0
    skipped_steps: int = 0  # realtime: steps whose poses were superseded before the agent got to them
    input_resends: int = 0
    candidate_resends: int = 0  # the last candidate of a step, re-sent while waiting for poses
    pose_wait_s: float = 0.0  # time spent waiting for poses (includes the others' computation)
    rejected_poses: dict = field(default_factory=dict)  # reason -> count: unknown_robot, non_finite, conflict
    wall_time_s: float = 0.0  # the host's time the loop took (not the driver's clock)
    round_s: list[float] = field(default_factory=list)  # per iteration: publish -> inbox complete/deadline


class AgentLoop:
    """Runs ``agent`` with ``policy`` for a run of ``steps`` steps, on the driver's clock ``now``."""

    def __init__(self, agent: Agent, policy: Policy, now: Clock, *, steps: int, iterations: int,
                 first_pose_timeout_s: float, pose_timeout_s: float, resend_s: Optional[float],
                 resend_input: bool = True, resend_candidate: bool = False, linger_s: float = 0.0):
        """While waiting for poses, every ``resend_s`` (backing off to 4x; None: never, the
        network loses nothing) re-send the own input (``resend_input``: the simulator may have
        lost it) and the own last candidate (``resend_candidate``: a peer still waiting for it
        would otherwise wait forever). After the last step wait up to ``linger_s`` for STOP."""
        self.agent, self.policy, self.now = agent, policy, now
        self.steps, self.iterations = steps, iterations
        self.first_pose_timeout_s, self.pose_timeout_s = first_pose_timeout_s, pose_timeout_s
        self.resend_s = resend_s
        self.resend_input, self.resend_candidate = resend_input, resend_candidate
        self.linger_s = linger_s
        self.peers = [j for j in range(agent.n) if j != agent.i]
        self.inbox: Inbox = {}
        self.stats = LoopStats()
        self._poses: dict[int, dict[int, Pose]] = {}  # step -> robot -> pose
        self._last_input: Optional[Input] = None
        self._last_candidate: Optional[Candidate] = None
        self.stopped: Optional[str] = None  # the STOP reason, once seen

    def run(self) -> Loop:
        """Every step of the run, then linger until STOP (bounded)."""
        t0 = time.perf_counter()
        try:
            k = 0
            while k < self.steps:
                k, z = yield from self._wait_poses(k)
                yield from self._step(k, z)
                k += 1
            yield from self._linger()
        finally:
            self.stats.wall_time_s = time.perf_counter() - t0

    def _step(self, k: int, z: np.ndarray) -> Loop:
        a, pol, now = self.agent, self.policy, self.now
        a.start_step(k, z)
        for p in range(self.iterations):
            started = now()
            msg = a.propose(p)
            yield Send("candidate", msg)
            yield from pol.gather(k, p, self.peers, self.inbox, now, msg, started, a.admit)
            self.stats.round_s.append(now() - started)
            a.receive(p, self.inbox)
        self._last_candidate = msg
        inp = a.finish_step()
        yield Send("input", inp)
        self._last_input = inp
        self.stats.steps += 1

    def _wait_poses(self, k: int) -> Loop:
        """The newest step ≥ k whose poses of every robot are in, and z of that step."""
        n, now = self.agent.n, self.now
        t0 = now()
        bound = self.first_pose_timeout_s if self.stats.steps == 0 else self.pose_timeout_s
        resend = self.resend_s
        next_resend = t0 + resend if resend else float("inf")
        wait = 0.0
        while True:
            for pose in (yield Receive("pose", wait)):
                self._take_pose(pose, k)
            full = [kk for kk, got in self._poses.items() if len(got) == n]
            if full:
                kk = max(full)
                got = self._poses[kk]
                self._poses = {s: v for s, v in self._poses.items() if s > kk}
                self.stats.skipped_steps += kk - k
                self.stats.pose_wait_s += now() - t0
                return kk, np.array([[got[r].x, got[r].y, got[r].theta] for r in range(n)], dtype=float)
            t = now()
            if t - t0 >= bound:
                have = {s: sorted(v) for s, v in self._poses.items()}
                raise PoseTimeout(f"agent {self.agent.i}: no complete poses of step {k} within {bound:g} s "
                                  f"(robots heard per step: {have or 'none'})")
            if t >= next_resend:  # (before the first step there is nothing to re-send yet)
                if self._last_input is not None:
                    yield from self._resend_last()
                resend = min(2 * resend, 4 * self.resend_s)  # back off: the others may just be busy
                next_resend = t + resend
            wait = max(0.0, min(t0 + bound, next_resend) - t)

    def _take_pose(self, pose: Pose, k: int) -> None:
        """Keep a pose of step ≥ k; refuse (and count) what no simulator of the run sends."""
        reason = None
        if type(pose) is not Pose or not 0 <= pose.robot < self.agent.n:
            reason = "unknown_robot"
        elif not (math.isfinite(pose.x) and math.isfinite(pose.y) and math.isfinite(pose.theta)):
            reason = "non_finite"
        elif pose.k >= k:
            step = self._poses.setdefault(pose.k, {})
            first = step.setdefault(pose.robot, pose)
            if (first.x, first.y, first.theta) != (pose.x, pose.y, pose.theta):
                reason = "conflict"  # two publishers of the same pose: a stranger on the domain
        if reason is not None:
            self.stats.rejected_poses[reason] = self.stats.rejected_poses.get(reason, 0) + 1

    def _resend_last(self) -> Loop:
        """Re-send what someone may still be waiting for: the own last input and candidate."""
        if self.resend_input:
            yield Send("input", self._last_input)
            self.stats.input_resends += 1
        if self.resend_candidate and self._last_candidate is not None:
            yield Send("candidate", self._last_candidate)
            self.stats.candidate_resends += 1

    def _linger(self) -> Loop:
        """After the last step, until STOP (at most ``linger_s``): the last input may have been lost
        on the way to the simulator, which waits for it, so keep re-sending it meanwhile."""
        now = self.now
        end = now() + self.linger_s
        while True:
            left = end - now()
            if left <= 0.0:
                return
            for cmd in (yield Receive("control", min(left, self.resend_s) if self.resend_s else left)):
                if cmd.kind == CommandKind.STOP:
                    self.stopped = cmd.reason
                    return
            if self.resend_s and self._last_input is not None:
                yield from self._resend_last()
