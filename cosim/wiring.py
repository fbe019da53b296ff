"""Builds the controller objects of a scenario (shared by both engines and the agent process)."""

from __future__ import annotations

import numpy as np

from agents.agent import Agent
from agents.codecs import make_codec
from agents.costfn import CompiledCost
from agents.formation import FormationTask
from agents.optimizer import DistributedOptimizer
from cosim.config import Scenario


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
