"""The result of one run and its machine-readable summary (the schema of ``summary.json``).

Time is the integer step k (t = k·δt). ``poses[k]`` is z(k) for k = 0..K,
``inputs[k]`` and ``costs[k]`` belong to control step k = 0..K-1, where
``costs[k, i]`` is J(z(k), u^[p̄](·|k)) unscaled, as agent i computes it from
its own view after its last iteration of step k.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import pandas as pd

from cosim.config import Scenario
from cosim.wiring import task_of

#: thresholds of ``time_to_cost_below``
COST_THRESHOLDS = (1e-4, 1e-8, 1e-12)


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
    agent_stats: list[dict[str, Any]] = field(default_factory=list)
    payload_bytes_per_message: int = 0
    extra: dict[str, Any] = field(default_factory=dict)  # engine-specific summary entries
    files: dict[str, Path] = field(default_factory=dict)  # run-directory name -> file/dir to move in

    @classmethod
    def empty(cls, s: Scenario) -> "RunRecord":
        k, n = s.steps, s.n
        nan = np.nan
        return cls(s, np.full((k + 1, n, 3), nan), np.full((k, n, 2), nan), np.full((k, n), nan))

    @property
    def complete(self) -> bool:
        return self.error is None and self.steps_done == self.scenario.steps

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
    def summary(self) -> dict[str, Any]:
        s = self.scenario
        dt, kk = s.controller.dt, self.steps_done
        task = task_of(s)
        z_end = self.poses[kk]
        goal = task.desired_poses()
        cost0 = self.costs[:kk, 0]
        sent = sum(a.get("sent", 0) for a in self.agent_stats)
        expected = sum(a.get("expected", 0) for a in self.agent_stats)
        received = sum(a.get("received", 0) for a in self.agent_stats)
        out = {
            "scenario": s.name,
            "engine": s.engine,
            "complete": self.complete,
            "error": self.error,
            "steps": kk,
            "sim_time_s": kk * dt,
            "wall_time_s": self.wall_time_s,
            "real_time_factor": (kk * dt / self.wall_time_s) if self.wall_time_s > 0 else None,
            "final_cost": _num(cost0[-1]) if kk else None,
            "final_cost_per_agent": [_num(c) for c in self.costs[kk - 1]] if kk else [],
            "final_position_error_m": [_num(e) for e in np.hypot(*(z_end[:, :2] - goal[:, :2]).T)],
            "final_heading_error_rad": [_num(e) for e in np.abs(z_end[:, 2] - goal[:, 2])],
            "time_to_cost_below": {f"{th:g}": time_below(cost0, th, dt) for th in COST_THRESHOLDS},
            "messages_sent": sent,
            "messages_expected": expected,
            "messages_received": received,
            "received_fraction": received / expected if expected else None,
            "payload_bytes_per_message": self.payload_bytes_per_message,
            "codec": s.codec.name,
            "agents": self.agent_stats,
        }
        out.update(self.extra)
        return out


def time_below(cost: np.ndarray, threshold: float, dt: float) -> Optional[float]:
    """First t = kδt from which the cost stays below ``threshold`` to the end; None if never."""
    above = np.flatnonzero(~(cost < threshold))
    if len(cost) == 0 or (len(above) and above[-1] == len(cost) - 1):
        return None
    return float((above[-1] + 1) * dt) if len(above) else 0.0


def _num(x: float) -> Optional[float]:
    return float(x) if np.isfinite(x) else None
