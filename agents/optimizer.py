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

import math
from dataclasses import dataclass
from typing import Mapping, Optional

import numpy as np

from agents.costfn import CompiledCost, CompiledIteration
from agents.settings import ControllerSettings

#: unit roundoff of float64 (IEEE 754 binary64: 2^-52)
EPS = float(np.finfo(float).eps)


@dataclass
class IterationStats:
    """Counters over the life of one optimizer (reported in the run summary)."""

    iterations: int = 0
    armijo_failures: int = 0  # no sufficient decrease within max_backtracks -> γ_i = 0
    unresolved: int = 0  # searches ended because no decrease could be resolved above J's rounding -> γ_i = 0
    eliminations: int = 0  # directions removed by the convex-like check
    backtracks: int = 0


@dataclass
class DistributedOptimizer:
    """Algorithm 1 for agent ``i`` of ``n``, over the compiled scaled cost.

    The iteration itself runs in C (agents/iteration.c, bound by
    :class:`agents.costfn.CompiledIteration`): this class keeps the view and the
    time step, and hands the iteration its candidates.
    """

    i: int
    n: int
    cost: CompiledCost
    settings: ControllerSettings

    def __post_init__(self) -> None:
        s = self.settings
        self.horizon = s.horizon
        self.lower = np.array([s.bounds.v[0], s.bounds.omega[0]])
        self.upper = np.array([s.bounds.v[1], s.bounds.omega[1]])
        self.view = np.zeros((self.n, self.horizon, 2))  # u^[p] of every robot, as seen here
        self.cost.set_bounds(self.lower, self.upper)
        p = self.cost.parameters
        per_metre = EPS * math.sqrt(p.scale * p.q[1])  # see _rounding_level; times max |z| per step, in C
        self._iteration = self.cost.iteration(self.i, self.view, s, per_metre)
        self._cand, self._heard = self._iteration.cand, self._iteration.heard  # filled in place by update()
        self._scale = self.cost.scale

    @property
    def stats(self) -> IterationStats:
        """The iteration's counters so far."""
        return IterationStats(**self._iteration.counters())

    @property
    def last_cost(self) -> float:
        """Scaled J̃ of the view after the latest propose or update (NaN before the first)."""
        return self._iteration.last_cost

    @property
    def iteration(self) -> CompiledIteration:
        """The compiled iteration on this optimizer's view."""
        return self._iteration

    # -- time step -------------------------------------------------------------------------
    def start_step(self, z: np.ndarray) -> None:
        """Bind the measured state z(t) and warm-start the view (eq. 21; agents/iteration.c,
        ``dmpc_start_step``): shifted by one step, or on the first step ``initial_guess_fraction``
        of the upper bounds (u^[0](·|0) ≠ 0 helps convergence, paper section 3.2)."""
        self._iteration.start_step(np.ascontiguousarray(z, dtype=float))

    def applied_input(self) -> np.ndarray:
        """u_i(t|t): the first input of the agent's own candidate."""
        return self.view[self.i, 0].copy()

    def unscaled_cost(self) -> float:
        """J (eq. 12, without the solver scale) of the current view at the bound state."""
        return self.last_cost / self._scale

    # -- one iteration ---------------------------------------------------------------------
    def propose(self) -> np.ndarray:
        """Own candidate u_i^[p+1] = u_i^[p] + w_i α_i ν_i with w_i = 1/N (eq. 13-16).

        ν = P(u − ∇J̃) − u; α = ᾱβ^q is the largest step with J̃(u) − J̃(u_i + αν_i) ≥ −σα∇J̃ᵀν
        (eq. 14), else 0. The search ends early once the required decrease is below
        J̃'s rounding level (:meth:`_rounding_level`): no α from there on can show a
        decrease that is not noise.
        """
        return self._iteration.propose()

    def _rounding_level(self, j0: float) -> float:
        """The least rounding error of J̃ = j0 at the bound state (docs/algorithm.md).

        A y-type term d2·s·e² (eq. 9-10) whose error e = a − b is the difference of
        coordinates of size X carries δe ≥ eps·X/2 and so δ(d2·s·e²) = 2·sqrt(d2·s·l)·δe;
        with that one term holding all of J̃ this is eps·X·sqrt(d2·s·J̃).
        """
        return self._iteration.rounding * math.sqrt(j0)

    def update(self, candidates: Mapping[int, Optional[np.ndarray]]) -> None:
        """Take everyone's (decoded) candidate and run the convex-like check (eq. 17-20).

        ``candidates[j]`` is robot j's candidate u_j^[p+1] as received (own one
        included), or None if nothing new arrived: then γ_j = 0 and the view of
        u_j stays. Received candidates are clipped to the bounds; each step is
        recovered from this agent's own view, γ_j = (u_j^[p+1] - u_j^[p]) / w_j.
        If J̃(u + Σ w_j γ_j) > Σ w_j J̃(ũ_j), the worst directions are removed until
        it is not (eq. 19-20).
        """
        cand, heard = self._cand, self._heard
        for j in range(self.n):
            c = candidates.get(j)
            heard[j] = c is not None
            if c is not None:
                cand[j] = c
        self._iteration.update()
