"""Many closed-loop runs on the in-process engine, in parallel, for the experiments.

Each job is a label and a raw scenario mapping; a worker validates it, runs it
and returns a :class:`Outcome` (the summary plus the time series the plots
need). The runs go through :func:`cosim.executor.run_tasks` (spawned worker
processes; the compiled cost and FMUs load per process); results come back in
job order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Outcome:
    """One finished run: its summary and the series behind the figures."""

    label: str
    summary: dict[str, Any]
    dt: float
    cost: np.ndarray  # agent 0's J at k = 0..K-1
    output_error: np.ndarray  # Δy(k) at k = 0..K
    poses: np.ndarray  # (K+1, N, 3)

    @property
    def t_cost(self) -> np.ndarray:
        return np.arange(len(self.cost)) * self.dt

    @property
    def t_poses(self) -> np.ndarray:
        return np.arange(len(self.poses)) * self.dt


def run_one(job: tuple[str, dict]) -> Outcome:
    """Validate and run one scenario mapping on the inproc engine."""
    from cosim.config import validate_scenario
    from cosim.engines.inproc import run_inproc
    from cosim.wiring import task_of

    label, doc = job
    s = validate_scenario({**doc, "engine": "inproc"})
    rec = run_inproc(s)
    kk = rec.steps_done
    task = task_of(s)
    err = np.array([task.output_error(z) for z in rec.poses[: kk + 1]])
    return Outcome(label, rec.summary(), s.controller.dt, rec.costs[:kk, 0].copy(), err,
                   rec.poses[: kk + 1].copy())


def run_batch(jobs: list[tuple[str, dict]], workers: int = 2, title: str = "runs") -> list[Outcome]:
    """Run every job (label, scenario mapping); a progress bar counts finished runs."""
    from cosim.executor import run_tasks

    return run_tasks(run_one, jobs, workers=workers, title=title)


def fmt(x: Any, spec: str = ".2e") -> str:
    """A table cell: '—' for missing values."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    return format(x, spec) if isinstance(x, (int, float)) else str(x)


def markdown_table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"
