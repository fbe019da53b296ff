"""Random formation tasks as in the paper's test set (section 5.1).

Centre start and goal uniform in [-e, e)² × [-π, π); N offsets equally spaced on a
circle (random phase), so the consistency condition holds by construction; robots
start at their desired placement around the start centre, plus optional
Gaussian placement noise (the paper's 1e-4 m / 1e-4 rad).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.formation import placement


def circle_offsets(n: int, radius: float = 1.0, phase: float = 0.0) -> np.ndarray:
    """N offsets equally spaced on a circle; they sum to zero (eq. 7)."""
    a = phase + 2.0 * math.pi * np.arange(n) / n
    off = radius * np.column_stack([np.cos(a), np.sin(a)])
    return off - off.mean(axis=0)  # remove the rounding residue of the sum


def random_task(seed: int, n: int, extent: float = 20.0, duration_s: float = 200.0,
                radius: float = 1.0, noise: tuple[float, float] = (1e-4, 1e-4),
                goal: tuple[float, float, float] | None = None) -> dict[str, Any]:
    """A raw scenario mapping (validate with :func:`cosim.config.validate_scenario`)."""
    rng = np.random.default_rng(seed)
    draw = lambda: (*rng.uniform(-extent, extent, 2), rng.uniform(-math.pi, math.pi))  # noqa: E731
    start = draw()
    goal = goal if goal is not None else draw()
    offsets = circle_offsets(n, radius, rng.uniform(0.0, 2.0 * math.pi))
    z0 = placement(start, offsets)
    z0[:, :2] += rng.normal(0.0, noise[0], (n, 2))
    z0[:, 2] += rng.normal(0.0, noise[1], n)
    return {
        "name": f"random_n{n}_s{seed}",
        "seed": seed,
        "duration_s": duration_s,
        "robots": [dict(x=float(x), y=float(y), theta=float(t)) for x, y, t in z0],
        "formation": {
            "goal": dict(x=float(goal[0]), y=float(goal[1]), theta=float(goal[2])),
            "offsets": offsets.tolist(),
        },
    }
