"""Time per agent-iteration (gradient + line search + convex-like check) and closed-loop speed.

Baseline, same run: the identical iteration with J and ∇J evaluated through a plain
CasADi ``Function`` call instead of the compiled C behind ctypes.
Bars (issue 2): ≤ 0.3 ms per agent-iteration at N = 2; ≥ 200x real time for the
N = 2 paper example inproc; ≥ 50x at N = 6.

    .venv/bin/python benchmarks/bench_optimizer.py
"""

from __future__ import annotations

import time

import numpy as np

from agents.costfn import CompiledCost, _functions
from agents.formation import FormationTask
from agents.optimizer import DistributedOptimizer
from agents.settings import ControllerSettings, Weights
from cosim.config import PROJECT_ROOT, load_scenario, validate_scenario
from cosim.engines.inproc import run_inproc
from cosim.tasks import circle_offsets, random_task

CTRL = ControllerSettings()


class CasadiFunctionCost(CompiledCost):
    """Same interface as CompiledCost, evaluated by calling CasADi Functions from Python."""

    def __init__(self, n, horizon, dt, variant, params):
        self.n, self.horizon = n, horizon
        self._cost_f, self._grad_f, self._convex_f = _functions(n, horizon, dt, variant)
        self._p = np.array(params, dtype=float)
        self._z0 = np.zeros(3 * n)

    def value(self, u):
        return float(self._cost_f(self._z0, u.ravel(), self._p))

    def value_and_gradient(self, u):
        j, g = self._grad_f(self._z0, u.ravel(), self._p)
        return float(j), np.asarray(g).reshape(self.n, self.horizon, 2)

    def convex_costs(self, u, gamma, w):
        return np.asarray(self._convex_f(self._z0, u.ravel(), gamma.ravel(), w, self._p)).ravel()


def per_iteration(cost_cls, n: int, repeats: int) -> float:
    """Mean seconds of one agent's propose() + update() at a mid-manoeuvre state."""
    rng = np.random.default_rng(n)
    task = FormationTask((0.0, 0.0, 0.0), circle_offsets(n))
    params = task.cost_parameters(Weights(), CTRL.cost_scale)
    cost = cost_cls(n, CTRL.horizon, CTRL.dt, CTRL.cost_variant, params)
    opt = DistributedOptimizer(0, n, cost, CTRL)
    z = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-3, 3, n)])
    opt.start_step(z)
    others = {j: opt.view[j] + 0.001 for j in range(1, n)}
    start = opt.view.copy()
    t = time.perf_counter()
    for _ in range(repeats):
        opt.view[:] = start
        own = opt.propose()
        opt.update({0: own, **others})
    return (time.perf_counter() - t) / repeats


def real_time_factor(s) -> float:
    run_inproc(s)  # warm: compile/load the cost
    best = 0.0
    for _ in range(3):
        rec = run_inproc(s)
        best = max(best, rec.summary()["real_time_factor"])
    return best


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def main() -> None:
    print("agent-iteration (gradient + Armijo + convex-like check), H = 20")
    print(f"{'N':>3} {'compiled C':>12} {'CasADi Function':>16} {'speed-up':>9}")
    for n in (2, 4, 6):
        fast = per_iteration(CompiledCost, n, 2000)
        slow = per_iteration(CasadiFunctionCost, n, 200)
        bar = f"  bar ≤ 0.3 ms: {verdict(fast <= 0.3e-3)}" if n == 2 else ""
        print(f"{n:>3} {fast * 1e3:>10.3f}ms {slow * 1e3:>14.3f}ms {slow / fast:>8.1f}x{bar}")
    paper = load_scenario(PROJECT_ROOT / "configs/scenarios/paper_example_n2.yaml")
    paper = validate_scenario({**paper.model_dump(mode="json"), "plant": {"model": "exact_unicycle"}})
    doc6 = random_task(0, 6, duration_s=100.0)
    doc6["plant"] = {"model": "exact_unicycle"}
    n6 = validate_scenario(doc6)
    print("closed loop, inproc, exact plant (best of 3)")
    rtf2 = real_time_factor(paper)
    print(f"  N = 2 paper example: {rtf2:7.1f}x real time   bar ≥ 200x: {verdict(rtf2 >= 200)}")
    rtf6 = real_time_factor(n6)
    print(f"  N = 6 random task:   {rtf6:7.1f}x real time   bar ≥ 50x:  {verdict(rtf6 >= 50)}")


if __name__ == "__main__":
    main()
