"""A converged DMPC solution against a centralised solver: IPOPT (CasADi nlpsol) on the same J.

From one state, the N agents iterate Algorithm 1 with full communication until J
has settled; IPOPT minimises the same J (eq. 12, built from the same formation model
with the same parameters) over all robots' inputs in the same box. Both must reach
the same cost, and both solutions must satisfy the first-order (KKT) conditions of
the box-constrained problem: the projected-gradient residual ‖P(u − ∇J) − u‖∞ → 0.
The cost scale is 10 here (instead of 1e7) so that the gradient steps converge in
about a thousand iterations.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.costfn import CompiledCost
from agents.formation import FormationTask, horizon_cost, placement
from agents.optimizer import DistributedOptimizer
from agents.settings import ControllerSettings, Weights
from cosim.tasks import circle_offsets

CTRL = ControllerSettings(cost_scale=10.0)
H, N = CTRL.horizon, 2
TASK = FormationTask((0.5, 0.0, 0.0), circle_offsets(N, 1.0, 0.3))  # half a metre ahead of the start
Z0 = placement((0.0, 0.0, 0.0), TASK.offsets)
LO = np.tile([CTRL.bounds.v[0], CTRL.bounds.omega[0]], N * H)
HI = np.tile([CTRL.bounds.v[1], CTRL.bounds.omega[1]], N * H)


def dmpc_solution(iterations: int) -> np.ndarray:
    p = TASK.cost_parameters(Weights(), CTRL.cost_scale)
    opts = [DistributedOptimizer(i, N, CompiledCost(N, H, CTRL.dt, CTRL.cost_variant, p), CTRL) for i in range(N)]
    for o in opts:
        o.start_step(Z0)
    for _ in range(iterations):
        cands = dict(enumerate(o.propose() for o in opts))
        for o in opts:
            o.update(cands)
    return opts[0].view.ravel().copy()


def test_converged_dmpc_meets_ipopt_on_the_same_cost():
    u = ca.SX.sym("u", 2 * N * H)
    nested = [[(u[(i * H + k) * 2], u[(i * H + k) * 2 + 1]) for k in range(H)] for i in range(N)]
    p = ca.DM(TASK.cost_parameters(Weights(), CTRL.cost_scale))
    J = horizon_cost([tuple(r) for r in Z0], nested, p, CTRL.dt, CTRL.cost_variant, ca)
    cost, grad = ca.Function("J", [u], [J]), ca.Function("g", [u], [ca.gradient(J, u)])

    def kkt_residual(x: np.ndarray) -> float:
        return float(np.abs(np.clip(x - np.asarray(grad(x)).ravel(), LO, HI) - x).max())

    solver = ca.nlpsol("centralised", "ipopt", {"x": u, "f": J},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12})
    x0 = np.tile(CTRL.initial_guess_fraction * np.array([CTRL.bounds.v[1], CTRL.bounds.omega[1]]), N * H)
    sol = solver(x0=x0, lbx=LO, ubx=HI)
    assert solver.stats()["return_status"] == "Solve_Succeeded"
    x_ipopt = np.asarray(sol["x"]).ravel()
    j_ipopt = float(sol["f"])

    x_dmpc = dmpc_solution(1200)
    j_dmpc = float(cost(x_dmpc))
    j_start = float(cost(x0))
    assert kkt_residual(x_ipopt) < 1e-6
    assert kkt_residual(x_dmpc) < 1e-3 < kkt_residual(x0)
    # the same local minimum: DMPC no better than IPOPT, and within 1e-4 of it (from 7x above)
    assert j_ipopt * (1 - 1e-12) <= j_dmpc <= j_ipopt * (1 + 1e-4)
    assert j_start > 5 * j_ipopt
    # the applied inputs (the first of each robot) agree
    first = [2 * H * i + c for i in range(N) for c in (0, 1)]
    np.testing.assert_allclose(x_dmpc[first], x_ipopt[first], atol=1e-2)
