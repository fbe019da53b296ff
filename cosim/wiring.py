"""Builds a scenario's controller and simulator objects: one place, for both engines and the processes."""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from agents.agent import Agent
from agents.codecs import make_codec
from agents.costfn import CompiledCost
from agents.formation import FormationTask
from agents.optimizer import DistributedOptimizer
from agents.policies import make_policy
from agents.process import AgentLoop
from cosim.config import Scenario
from cosim.plants import Plant
from cosim.sim_process import Simulator
from netem.io import Clock

#: slack on top of the policies' own bounds before a step counts as lost, s
STEP_SLACK_S = 10.0


def task_of(s: Scenario) -> FormationTask:
    return FormationTask.from_settings(s.formation)


def initial_poses(s: Scenario) -> np.ndarray:
    return np.array([[r.x, r.y, r.theta] for r in s.robots], dtype=float)


def make_cost(s: Scenario, scale: float | None = None) -> CompiledCost:
    """The compiled J of the scenario (scaled by ``controller.cost_scale`` unless given)."""
    c = s.controller
    params = task_of(s).cost_parameters(c.weights, c.cost_scale if scale is None else scale)
    return CompiledCost(s.n, c.horizon, c.dt, c.cost_variant, params)


def make_agent(s: Scenario, i: int) -> Agent:
    """Robot i's controller: optimizer over its own compiled cost, and the codec."""
    c = s.controller
    opt = DistributedOptimizer(i=i, n=s.n, cost=make_cost(s), settings=c)
    return Agent(opt, make_codec(s.codec, c.horizon, c.bounds))


def step_bound_s(s: Scenario) -> float:
    """How long one step may take before a loop gives up waiting for it."""
    return s.controller.iterations * s.policy.max_wait_s + STEP_SLACK_S


def make_agent_loop(s: Scenario, i: int, now: Clock, start_bound_s: float = 0.0) -> AgentLoop:
    """Robot i's control loop (``start_bound_s``: extra time the first poses may take, e.g. start-up)."""
    net = s.network
    return AgentLoop(
        make_agent(s, i), make_policy(s.policy, s.controller, s.tick_s), now, steps=s.steps,
        iterations=s.controller.iterations, first_pose_timeout_s=start_bound_s + step_bound_s(s),
        pose_timeout_s=step_bound_s(s), linger_s=step_bound_s(s),
        # while waiting for the next poses, re-send only what someone may be stuck on:
        # lock-step and realtime-wait, the simulator waits for every input (realtime: it holds the
        # last one); with "wait", a peer waits for our last candidate (no-wait peers have deadlines)
        resend_s=(s.policy.resend_ms / 1e3) if net.can_lose else None,
        resend_input="input" in net.topics and s.pacing != "realtime",
        resend_candidate="candidate" in net.topics and s.policy.name == "wait",
    )


def make_simulator(s: Scenario, plant: Plant, now: Clock, input_timeout_s: Optional[float] = None,
                   on_step: Optional[Callable[[int], None]] = None) -> Simulator:
    """The simulator loop of a scenario over ``plant``."""
    net, b = s.network, s.controller.bounds
    bounds = (np.array([b.v[0], b.omega[0]]), np.array([b.v[1], b.omega[1]]))
    return Simulator(plant, now, n=s.n, steps=s.steps, dt=s.controller.dt, pacing=s.pacing,
                     input_timeout_s=input_timeout_s or step_bound_s(s),
                     pose_resend_s=(s.policy.resend_ms / 1e3) if net.can_lose and "pose" in net.topics else None,
                     on_step=on_step, input_bounds=bounds, faults=s.faults, max_runtime_s=s.max_runtime_s,
                     tick_s=s.tick_s)
