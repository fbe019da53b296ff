"""The result of one run: trajectories, costs and the reports of every participant.

Time is the integer step k (t = k·δt). ``poses[k]`` is z(k) for k = 0..K,
``inputs[k]`` and ``costs[k]`` belong to control step k = 0..K-1, where
``costs[k, i]`` is J(z(k), u^[p̄](·|k)) unscaled, as agent i computes it from
its own view after its last iteration of step k. Its summary (``summary.json``)
is :func:`cosim.summary.summarise`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import numpy as np
import pandas as pd

from agents.report import AgentReport
from cosim.config import Scenario

if TYPE_CHECKING:
    from cosim.summary import RunSummary


@dataclass
class RunRecord:
    """Everything a run produced; arrays are pre-sized, ``steps_done`` says how far it got."""

    scenario: Scenario
    poses: np.ndarray  # (K+1, N, 3)
    inputs: np.ndarray  # (K, N, 2)
    costs: np.ndarray  # (K, N)
    steps_done: int = 0
    wall_time_s: float = 0.0
    error: Optional[str] = None
    agents: list[AgentReport] = field(default_factory=list)
    payload_bytes_per_message: int = 0
    emulated_runtime_s: Optional[float] = None  # inproc: virtual time the run took
    network: Optional[dict[str, Any]] = None  # the emulated network's counts (netem.network.Network.stats)
    rejected_inputs: dict[str, int] = field(default_factory=dict)  # the simulator's refused inputs by reason
    dds: Optional[dict[str, Any]] = None  # dds engine: how the processes ran
    recorder: Optional[dict[str, Any]] = None  # dds engine: the recorder's capture check
    faults: Optional[dict[str, Any]] = None  # dds engine: lost robots, held inputs, processes that died
    files: dict[str, Path] = field(default_factory=dict)  # run-directory name -> file/dir to move in
    scratch: Optional[Path] = None  # where an engine kept its working files (removed once written)

    @classmethod
    def empty(cls, s: Scenario) -> "RunRecord":
        k, n = s.steps, s.n
        nan = np.nan
        return cls(s, np.full((k + 1, n, 3), nan), np.full((k, n, 2), nan), np.full((k, n), nan))

    @property
    def complete(self) -> bool:
        """Every step ran, nothing failed, and every pose and cost stayed finite."""
        return self.failure() is None

    def nonfinite_step(self) -> Optional[int]:
        """The first step whose poses or agent 0's cost are not finite (a diverged run), if any."""
        kk = self.steps_done
        bad = ~np.isfinite(self.poses[: kk + 1]).all(axis=(1, 2))
        bad[:kk] |= ~np.isfinite(self.costs[:kk, 0])
        return int(np.argmax(bad)) if bad.any() else None

    def integrity(self) -> dict[str, Any]:
        """What was refused at the boundaries (the agents' gates, the simulator), and the conflicts:
        a second, different copy of a sample only a stranger publishing on the run's topics explains."""
        rejected: dict[str, int] = {}
        for counts in [a.get("rejected_by", {}) for a in self.agents] + [a.get("rejected_poses", {})
                                                                           for a in self.agents] + [self.rejected_inputs]:
            for reason, n in counts.items():
                rejected[reason] = rejected.get(reason, 0) + n
        return {"rejected": rejected, "conflicts": rejected.get("conflict", 0)}

    def fault_problems(self) -> list[str]:
        """A run with lost robots or held inputs is no clean run, even when every step ran."""
        f = self.faults or {}
        out = [f"robot {i} was lost" for i in f.get("lost_robots", [])]
        held = f.get("held_inputs") or []
        if sum(held):
            out.append("inputs held (not received in time) at " + ", ".join(
                f"{n} steps of robot {i}" for i, n in enumerate(held) if n))
        return out

    def failure(self) -> Optional[str]:
        """Why the run is not complete (None if it is)."""
        k = self.nonfinite_step()
        problems = [self.error] if self.error else []
        if k is not None:
            problems.append(f"the run diverged: non-finite pose or cost at step {k}")
        conflicts = self.integrity()["conflicts"]
        if conflicts:
            problems.append(f"{conflicts} samples conflict with ones already received: someone else publishes "
                            "on the run's topics, so the result cannot be trusted")
        problems += self.fault_problems()
        if problems:
            return "; ".join(problems)
        if self.steps_done != self.scenario.steps:
            return f"stopped after {self.steps_done} of {self.scenario.steps} steps"
        return None

    def times(self) -> np.ndarray:
        return np.arange(self.scenario.steps + 1) * self.scenario.controller.dt

    # -- tables -----------------------------------------------------------------------------
    def trajectory_frame(self) -> pd.DataFrame:
        """One row per (step, robot): pose z(k) and the input applied from k (NaN at k=K)."""
        s, n = self.scenario, self.scenario.n
        kk = self.steps_done + 1
        inputs = np.concatenate([self.inputs, np.full((1, n, 2), np.nan)])[:kk]
        steps = np.repeat(np.arange(kk), n)
        return pd.DataFrame({
            "step": steps,
            "t": steps * s.controller.dt,
            "robot": np.tile(np.arange(n), kk),
            "x": self.poses[:kk, :, 0].ravel(),
            "y": self.poses[:kk, :, 1].ravel(),
            "theta": self.poses[:kk, :, 2].ravel(),
            "v": inputs[:, :, 0].ravel(),
            "omega": inputs[:, :, 1].ravel(),
        })

    def cost_frame(self) -> pd.DataFrame:
        """One row per (step, agent): that agent's unscaled J at step k."""
        s, n, kk = self.scenario, self.scenario.n, self.steps_done
        steps = np.repeat(np.arange(kk), n)
        return pd.DataFrame({
            "step": steps,
            "t": steps * s.controller.dt,
            "agent": np.tile(np.arange(n), kk),
            "cost": self.costs[:kk].ravel(),
        })

    # -- summary ----------------------------------------------------------------------------
    def summary(self) -> "RunSummary":
        """The typed summary of this run (:func:`cosim.summary.summarise`)."""
        from cosim.summary import summarise

        return summarise(self)
