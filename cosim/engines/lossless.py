"""The lossless lock-step loop: the in-process engine on an ideal network, without the event machinery.

On an ideal network (nothing delayed, lost or rate-limited) with lock-step pacing, every
message of the event-driven engine (:mod:`cosim.engines.inproc`) arrives the instant it
is sent and its virtual clock never moves: every agent receives every peer's candidate
of (k, p) at iteration p, every input reaches the simulator, nothing is re-sent. What is
left of the bus, the policies and the gate is Algorithm 1 run synchronously, which this
loop runs directly on the same :class:`~agents.agent.Agent` objects, optimizers, codecs
and plant::

    z(k) from the plant; every agent: start_step(k, z)
    for p in 0..p̄-1:
        every agent proposes (one C call for the formation); each candidate is packed and
        decoded once (its N - 1 peers receive the same bytes), through the gate's checks
        every agent runs its convex-like check on its view and the decoded candidates (one C call)
    every agent's u_i(k|k) -> the plant

Runs are bit for bit those of the event-driven engine, counters included
(tests/test_lossless.py). With an exact codec (``Codec.exact``: the identity in float64,
every candidate decodes to itself bit for bit) the N agents hold the same view at the
same state and receive the same candidates, so their descent directions (eq. 13) are one
computation on the same numbers, and so are their convex-like checks (eq. 17-20): the
whole step then runs in one C call that does each once and hands the result to every
agent, each agent still running its own Armijo search (``dmpc_lossless_step``,
agents/iteration.c; docs/algorithm.md, "The lossless lock-step loop"). A step this loop
does not reproduce (a candidate the gate would refuse, an input the simulator would, a
non-finite pose) makes the engine rerun the scenario on the event-driven path from the
start (:class:`NotLossless`).
"""

from __future__ import annotations

import time
from typing import Callable, Optional

import numpy as np

from agents.costfn import LosslessIterations
from agents.policies import make_policy
from agents.process import LoopStats
from cosim.config import Scenario
from cosim.plants import Plant
from cosim.sim_process import Simulator
from cosim.wiring import make_agent, make_simulator
from netem.messages import Input

Progress = Callable[[int], None]


class NotLossless(Exception):
    """The run left what this loop reproduces (the reason says where): run it event-driven."""


def applies(s: Scenario) -> bool:
    """Whether the scenario's run is the lossless lock-step one (ideal network, lock-step pacing)."""
    return s.network.is_ideal and s.pacing == "lockstep"


def _zero_clock() -> float:
    return 0.0  # the event-driven engine's virtual clock in a lock-step run on an ideal network


class LosslessLoop:
    """The run of ``s`` on ``plant``: the same objects the event-driven engine reports from."""

    def __init__(self, s: Scenario, plant: Plant):
        self.s = s
        self.agents = [make_agent(s, i) for i in range(s.n)]
        self.policies = [make_policy(s.policy, s.controller, s.tick_s) for _ in range(s.n)]  # for the reports
        self.loop_stats = [LoopStats() for _ in range(s.n)]
        self.sim = make_simulator(s, plant, _zero_clock)  # its result and its input checks, not its loop

    def run(self, progress: Optional[Progress] = None) -> None:
        """Every step; :class:`NotLossless` if one leaves the lossless case. A plant or cost failure
        propagates with the steps done kept in ``sim.result``, as on the event-driven engine."""
        t0 = time.perf_counter()
        try:
            self._steps(progress)
        finally:
            res, wall = self.sim.result, time.perf_counter() - t0
            res.wall_time_s = wall
            for st in self.loop_stats:
                st.steps = res.steps_done
                st.round_s = [0.0] * (st.steps * self.s.controller.iterations)  # no virtual time passes
                st.wall_time_s = wall

    def _steps(self, progress: Optional[Progress]) -> None:
        s, sim, agents = self.s, self.sim, self.agents
        res, iterations = sim.result, s.controller.iterations
        batch = LosslessIterations([a.opt.iteration for a in agents], *agents[0].gate.bounds)
        exact = agents[0].codec.exact
        decoded = np.empty((s.n, s.controller.horizon, 2))
        z = sim.plant.reset()
        res.poses[0] = z
        for k in range(s.steps):
            zk = _poses(z, k)
            if exact:  # one C call for the step (see the module docstring)
                _c(batch.step(zk, iterations), k, "dmpc_lossless_step")
                for a in agents:
                    a.ran_exact_step(k, iterations)
            else:
                for a in agents:
                    a.start_step(k, zk)
                for p in range(iterations):
                    self._iteration(batch, k, p, decoded)
            u = np.empty((s.n, 2))
            for a in agents:
                inp = a.finish_step()
                _check_input(sim, inp, k)
                u[a.i] = (inp.v, inp.omega)
                res.costs[k, a.i] = inp.cost
            res.inputs[k] = u
            z = sim.plant.step(k, u)
            res.poses[k + 1] = z
            res.steps_done = k + 1
            res.step_wall_s.append(0.0)
            if progress is not None:
                progress(k + 1)

    def _iteration(self, batch: LosslessIterations, k: int, p: int, decoded: np.ndarray) -> None:
        """Iteration p of every agent with a codec that is not exact: each candidate packed and decoded
        once, through the gate's checks, every agent's own check on its own view."""
        _c(batch.propose_all(), k, "dmpc_propose_all")
        for j, (a, own) in enumerate(zip(self.agents, batch.owns)):
            msg = a.proposed(p, own.copy())
            u = a.gate.check_code(msg)
            if type(u) is str:
                raise NotLossless(f"the gate refuses robot {a.i}'s candidate (k={k}, p={p}): {u}")
            decoded[j] = u
        _c(batch.check_all(decoded), k, "dmpc_check_all")
        for a in self.agents:
            a.received_all(p)


def _c(code: int, k: int, call: str) -> None:
    """A nonzero code of the C loop: a cost evaluation failed or a candidate would be refused, which the
    event-driven run reports in its own words."""
    if code:
        raise NotLossless(f"step {k}: {call} stopped with code {code} (agents/iteration.c)")


def _poses(z: np.ndarray, k: int) -> np.ndarray:
    """z(k) as the agents take it from the simulator's pose messages (float64 rows), all finite."""
    zk = np.array(z, dtype=float)
    if not np.isfinite(zk).all():
        raise NotLossless(f"a non-finite pose at step {k}: the agents refuse it")
    return zk


def _check_input(sim: Simulator, inp: Input, k: int) -> None:
    reason = sim.refuse(inp, k)
    if reason is not None:
        raise NotLossless(f"the simulator refuses robot {inp.robot}'s input of step {k}: {reason}")
