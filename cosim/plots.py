"""Figures of a run: trajectories with headings, cost over time (log axis)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.formation import FormationTask  # noqa: E402
from cosim.record import RunRecord  # noqa: E402


def plot_trajectories(rec: RunRecord, path: Path, arrows: int = 25) -> None:
    """Paths of all robots, heading arrows (opacity grows with time), goal poses."""
    s, kk = rec.scenario, rec.steps_done + 1
    z = rec.poses[:kk]
    goal = FormationTask.from_settings(s.formation).desired_poses()
    fig, ax = plt.subplots(figsize=(6.5, 6))
    span = float(np.nanmax(np.ptp(z[:, :, :2].reshape(-1, 2), axis=0))) if kk > 1 else 1.0
    length = 0.04 * max(span, 1.0)
    for i in range(s.n):
        (line,) = ax.plot(z[:, i, 0], z[:, i, 1], lw=1.5, label=f"robot {i}")
        marks = _even_along_path(z[:, i, :2], arrows)
        for m, k in enumerate(marks):
            x, y, th = z[k, i]
            ax.arrow(x, y, length * np.cos(th), length * np.sin(th), width=0.12 * length,
                     color=line.get_color(), alpha=0.15 + 0.85 * m / max(1, len(marks) - 1), lw=0)
        ax.plot(*goal[i, :2], marker="x", color=line.get_color(), ms=9, mew=2)
    ax.plot(s.formation.goal.x, s.formation.goal.y, marker="*", color="k", ms=10, ls="",
            label="goal centre")
    ax.set_xlabel("x in m")
    ax.set_ylabel("y in m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{s.name}: closed-loop trajectories")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _even_along_path(xy: np.ndarray, count: int) -> np.ndarray:
    """Step indices spaced evenly in arc length (a robot idles at its goal most of the run)."""
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    if arc[-1] <= 0.0:
        return np.array([0])
    return np.unique(np.searchsorted(arc, np.linspace(0.0, arc[-1], count)).clip(0, len(xy) - 1))


def plot_cost(rec: RunRecord, path: Path) -> None:
    """J over time on a log axis; robot 0 bold, the other agents' views faint (as in the paper)."""
    s, kk = rec.scenario, rec.steps_done
    t = np.arange(kk) * s.controller.dt
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i in range(s.n):
        ax.semilogy(t, np.maximum(rec.costs[:kk, i], 1e-300), lw=1.8 if i == 0 else 1.0,
                    alpha=1.0 if i == 0 else 0.35, label=f"agent {i}")
    ax.set_xlabel("time in s")
    ax.set_ylabel("cost J")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{s.name}: cost ({s.codec.name} codec)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
