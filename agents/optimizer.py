"""The distributed nonconvex optimizer of Stewart et al. (2011), paper Algorithm 1.

One :class:`DistributedOptimizer` per agent. It holds the agent's own *view* of
every robot's candidate input trajectory: under full communication all views
are bit-identical; with a lossy codec or lost messages they differ, and each
agent does its own convex-like check on its own view (docs/algorithm.md).

One iteration is split in two so that the communication can happen between:
:meth:`propose` (projected gradient, Armijo backtracking, weighted candidate,
eq. 13-16) and :meth:`update` (recover the others' steps, convex-like check with
worst-direction elimination, eq. 17-20).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Optional

import numpy as np

from agents.costfn import CompiledCost
from agents.settings import ControllerSettings


@dataclass
class IterationStats:
    """Counters over the life of one optimizer (reported in the run summary)."""

    iterations: int = 0
    armijo_failures: int = 0  # no sufficient decrease within max_backtracks -> γ_i = 0
    eliminations: int = 0  # directions removed by the convex-like check
    backtracks: int = 0


@dataclass
class DistributedOptimizer:
    """Algorithm 1 for agent ``i`` of ``n``, over the compiled scaled cost."""

    i: int
    n: int
    cost: CompiledCost
    settings: ControllerSettings
    stats: IterationStats = field(default_factory=IterationStats)

    def __post_init__(self) -> None:
        s = self.settings
        self.horizon = s.horizon
        self.lower = np.array([s.bounds.v[0], s.bounds.omega[0]])
        self.upper = np.array([s.bounds.v[1], s.bounds.omega[1]])
        self.view = np.zeros((self.n, self.horizon, 2))  # u^[p] of every robot, as seen here
        self.last_cost = np.nan  # scaled J̃ of the view after the latest update
        self._started = False
        self._gamma = np.zeros_like(self.view)
        self._cand = np.zeros_like(self.view)
        self._heard = np.zeros(self.n, dtype=bool)
        self._trial = np.zeros_like(self.view)

    # -- time step -------------------------------------------------------------------------
    def start_step(self, z: np.ndarray) -> None:
        """Bind the measured state z(t) and warm-start the view (eq. 21)."""
        self.cost.set_state(z)
        if not self._started:
            # u^[0](·|0) ≠ 0 helps convergence (paper section 3.2).
            self.view[:] = self.settings.initial_guess_fraction * self.upper
            self._started = True
        else:
            self.view[:, :-1] = self.view[:, 1:]
            self.view[:, -1] = 0.0

    def applied_input(self) -> np.ndarray:
        """u_i(t|t): the first input of the agent's own candidate."""
        return self.view[self.i, 0].copy()

    def unscaled_cost(self) -> float:
        """J (eq. 12, without the solver scale) of the current view at the bound state."""
        return self.last_cost / self.cost.scale

    # -- one iteration ---------------------------------------------------------------------
    def propose(self) -> np.ndarray:
        """Own candidate u_i^[p+1] = u_i^[p] + w_i α_i ν_i with w_i = 1/N (eq. 13-16)."""
        i, u = self.i, self.view
        j0, grad = self.cost.value_and_gradient(u)
        g = grad[i]
        nu = np.minimum(np.maximum(u[i] - g, self.lower), self.upper) - u[i]  # ν = P(u - ∇_i J̃) - u
        slope = float(np.vdot(g, nu))  # ∇_i J̃ᵀν ≤ 0
        self.last_cost = j0
        alpha = self._armijo(j0, nu, slope)
        self.stats.iterations += 1
        return u[i] + (alpha / self.n) * nu

    def _armijo(self, j0: float, nu: np.ndarray, slope: float) -> float:
        """Largest α = ᾱβ^q with J̃(u) - J̃(u_i + αν) ≥ -σ α ∇J̃ᵀν (eq. 14), else 0."""
        s = self.settings
        if slope >= 0.0:  # already stationary within the bounds
            return 0.0
        trial = self._trial
        np.copyto(trial, self.view)
        alpha = s.alpha_bar
        for q in range(s.max_backtracks):
            trial[self.i] = self.view[self.i] + alpha * nu
            if j0 - self.cost.value(trial) >= -s.sigma * alpha * slope:
                self.stats.backtracks += q
                return alpha
            alpha *= s.beta
        self.stats.armijo_failures += 1
        self.stats.backtracks += s.max_backtracks
        return 0.0

    def update(self, candidates: Mapping[int, Optional[np.ndarray]]) -> None:
        """Take everyone's (decoded) candidate and run the convex-like check (eq. 17-20).

        ``candidates[j]`` is robot j's candidate u_j^[p+1] as received (own one
        included), or None if nothing new arrived: then γ_j = 0 and the view of
        u_j stays. Received candidates are clipped to the bounds; each step is
        recovered from this agent's own view, γ_j = (u_j^[p+1] - u_j^[p]) / w_j.
        """
        n, u, gamma, cand = self.n, self.view, self._gamma, self._cand
        heard = self._heard
        for j in range(n):
            c = candidates.get(j)
            heard[j] = c is not None
            if heard[j]:
                cand[j] = c
        np.maximum(cand, self.lower, out=cand)
        np.minimum(cand, self.upper, out=cand)
        np.subtract(cand, u, out=gamma)
        gamma *= n
        gamma[~heard] = 0.0
        w = np.full(n, 1.0 / n)
        costs = self.cost.convex_costs(u, gamma, w)
        j_single, j_new = costs[:n], costs[n]  # J̃(ũ_j): only robot j takes its full step
        active = np.ones(n, dtype=bool)
        while active.sum() > 1 and j_new > float(w @ j_single):
            worst = int(np.argmax(np.where(active, j_single, -np.inf)))
            active[worst] = False
            w[worst] = 0.0
            w /= w.sum()
            self.stats.eliminations += 1
            j_new = self.cost.value(u + w[:, None, None] * gamma)
        u += w[:, None, None] * gamma
        self.last_cost = j_new
