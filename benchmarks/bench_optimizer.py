"""Time per agent-iteration (gradient + line search + convex-like check) and closed-loop speed.

Baseline, in the same run: today's code path before the faster controller (issue 10,
item 6) -- the iteration as it was (``LegacyOptimizer``, an Armijo search bounded only
by ``max_backtracks``) over the cost layer as it was (``LegacyCost``) -- and, for the
agent-iteration, a plain CasADi ``Function`` call instead of the compiled C. Beside
them, the compiled calls of one agent-iteration alone: the floor under any Python layer.
The machine may be loaded: every figure is the best of several repeats, the
agent-iteration is timed on this process's CPU time, the closed loop both ways, and
the ratio of old to new is printed beside it.
Standards (issue 10): ≤ 25 µs per agent-iteration at N = 2; closed loop ≥ 1500x real
time for the N = 2 paper example inproc, ≥ 250x for N = 6.

The closed loop ("new") is what ``run_inproc`` runs: on these ideal lock-step scenarios the
lossless lock-step loop (cosim/engines/lossless.py). Beside it, in the same process: this
tree's event-driven engine ("event-driven", every run's path before that loop) and that
engine over the legacy iteration ("old"). It is also measured on the tree as it was before
the faster loop around the optimizer (gate, policies, codec, bus: :data:`BASELINE`), before
the second round of it (fewer copies, shared decoding: :data:`BEFORE`), before the iteration
moved into C (:data:`PYTHON_ITERATION`) and before the lossless loop (:data:`EVENT_DRIVEN`), each extracted
with ``git archive`` into a temporary directory and run by this script in a child
process (``--worker``), by turns with this tree's repeats, so that a loaded machine's
swings hit every tree alike; this tree is run in such a child process too, since a fresh
process and this long-lived one need not run the same code equally fast.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_optimizer.py [--repeats R]

(PYTHONPATH: this tree's packages, also from a git worktree beside the installed one.)
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import cosim.wiring
from agents.costfn import CompiledCost, CostError, _functions
from agents.formation import FormationTask
from agents.optimizer import DistributedOptimizer, IterationStats
from agents.settings import ControllerSettings, Weights
from cosim.config import load_scenario, validate_scenario
from cosim.engines import inproc
from cosim.engines.inproc import run_inproc
from cosim.tasks import circle_offsets, random_task

CTRL = ControllerSettings()
ROOT = Path(__file__).resolve().parents[1]
#: main before the faster closed loop (gate, policies, codec, bus), with the faster optimizer already in
BASELINE = "4b82dfb"
#: main before the second round (issue 10, item 6): fewer copies and wrappers, shared decoding
BEFORE = "e1bfe64"
#: main before the iteration moved into C (agents/iteration.c), with the Python iteration
PYTHON_ITERATION = "1aed3b1"
#: main before the lossless lock-step loop (cosim/engines/lossless.py): every run event-driven
EVENT_DRIVEN = "efabde8"


class LegacyCost(CompiledCost):
    """The compiled cost's Python layer as it was: pointers looked up per call, numpy scalars."""

    def __init__(self, *args):
        super().__init__(*args)
        self._a = {k: getattr(self, k).ctypes.data for k in ("_z0", "_p", "_u", "_J", "_g", "_gamma", "_w", "_out")}

    def value(self, u):
        np.copyto(self._u, u)
        a = self._a
        if self._cost(a["_z0"], a["_u"], a["_p"], a["_J"]):
            raise CostError("evaluating J failed")
        return float(self._J[0])

    def value_and_gradient(self, u):
        np.copyto(self._u, u)
        a = self._a
        if self._cost_grad(a["_z0"], a["_u"], a["_p"], a["_J"], a["_g"]):
            raise CostError("evaluating ∇J failed")
        return float(self._J[0]), self._g

    def convex_costs(self, u, gamma, w):
        np.copyto(self._u, u)
        np.copyto(self._gamma, gamma)
        np.copyto(self._w, w)
        a = self._a
        if self._convex(a["_z0"], a["_u"], a["_gamma"], a["_w"], a["_p"], a["_out"]):
            raise CostError("evaluating the convex-like check failed")
        return self._out.copy()


class LegacyOptimizer(DistributedOptimizer):
    """Algorithm 1 as it was: in Python, Armijo bounded only by max_backtracks, the check on numpy masks."""

    last_cost = float("nan")  # plain attributes here, where the C iteration has read-only properties
    stats = None

    def __post_init__(self):
        super().__post_init__()
        self.stats = IterationStats()
        self._trial, self._gamma = np.zeros_like(self.view), np.zeros_like(self.view)

    def propose(self):
        i, u = self.i, self.view
        j0, grad = self.cost.value_and_gradient(u)
        g = grad[i]
        nu = np.minimum(np.maximum(u[i] - g, self.lower), self.upper) - u[i]
        slope = float(np.vdot(g, nu))
        self.last_cost = j0
        alpha = self._armijo(j0, nu, slope)
        self.stats.iterations += 1
        return u[i] + (alpha / self.n) * nu

    def _armijo(self, j0, nu, slope):
        s = self.settings
        if slope >= 0.0:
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

    def update(self, candidates):
        n, u, gamma, cand = self.n, self.view, self._gamma, self._cand
        heard = np.zeros(n, dtype=bool)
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
        j_single, j_new = costs[:n], costs[n]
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


class CasadiFunctionCost(LegacyCost):
    """Same interface, evaluated by calling CasADi Functions from Python."""

    def __init__(self, n, horizon, dt, variant, params):
        super().__init__(n, horizon, dt, variant, params)
        self._cost_f, self._grad_f, self._convex_f = _functions(n, horizon, dt, variant)[:3]

    def value(self, u):
        return float(self._cost_f(self._z0, u.ravel(), self._p))

    def value_and_gradient(self, u):
        j, g = self._grad_f(self._z0, u.ravel(), self._p)
        return float(j), np.asarray(g).reshape(self.n, self.horizon, 2)

    def convex_costs(self, u, gamma, w):
        return np.asarray(self._convex_f(self._z0, u.ravel(), gamma.ravel(), w, self._p)).ravel()


PATHS = {"new": (DistributedOptimizer, CompiledCost), "old": (LegacyOptimizer, LegacyCost)}
#: closed-loop code paths: name -> (optimizer and cost classes, engine path). "new": what ``run_inproc``
#: takes, the lossless lock-step loop (cosim/engines/lossless.py); "event-driven": this tree's event-driven
#: engine, today's code path before that loop; "old": the event-driven engine over the legacy iteration
LOOPS = {"new": ("new", "lossless"), "event-driven": ("new", "event"), "old": ("old", "event")}


def per_iteration(opt_cls, cost_cls, n: int, count: int, repeats: int) -> float:
    """Best-of-repeats seconds of one agent's propose() + update() at a mid-manoeuvre state."""
    rng = np.random.default_rng(n)
    task = FormationTask((0.0, 0.0, 0.0), circle_offsets(n))
    params = task.cost_parameters(Weights(), CTRL.cost_scale)
    opt = opt_cls(0, n, cost_cls(n, CTRL.horizon, CTRL.dt, CTRL.cost_variant, params), CTRL)
    z = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-3, 3, n)])
    opt.start_step(z)
    others = {j: opt.view[j] + 0.001 for j in range(1, n)}
    start = opt.view.copy()
    best = np.inf
    for _ in range(repeats):
        t = time.process_time()  # CPU time: what other processes take is not ours
        for _ in range(count):
            opt.view[:] = start
            own = opt.propose()
            opt.update({0: own, **others})
        best = min(best, (time.process_time() - t) / count)
    return best


def compiled_calls(n: int, count: int, repeats: int) -> float:
    """Best-of-repeats seconds of one agent-iteration's two C calls alone (``dmpc_propose``,
    ``dmpc_update`` of agents/iteration.c through the bound ctypes struct, no Python around them):
    the floor under :func:`per_iteration` that no change to the Python layer can go below."""
    task = FormationTask((0.0, 0.0, 0.0), circle_offsets(n))
    cost = CompiledCost(n, CTRL.horizon, CTRL.dt, CTRL.cost_variant, task.cost_parameters(Weights(), CTRL.cost_scale))
    opt = DistributedOptimizer(0, n, cost, CTRL)
    rng = np.random.default_rng(n)
    opt.start_step(np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-3, 3, n)]))
    it, start = opt._iteration, opt.view.copy()
    # one iteration as per_iteration runs it, which leaves the same candidates in the check's inputs
    opt.update({0: opt.propose(), **{j: start[j] + 0.001 for j in range(1, n)}})
    calls = [(it._propose, it._ref), (it._update, it._ref)]
    best = np.inf
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(count):
            opt.view[:] = start  # as per_iteration: every iteration from the same view
            for f, ref in calls:
                f(ref)
        best = min(best, (time.process_time() - t) / count)
    return best


@contextlib.contextmanager
def code_path(name: str):
    """Build the scenario's agents with the named optimizer and cost classes."""
    saved = cosim.wiring.DistributedOptimizer, cosim.wiring.CompiledCost
    cosim.wiring.DistributedOptimizer, cosim.wiring.CompiledCost = PATHS[name]
    try:
        yield
    finally:
        cosim.wiring.DistributedOptimizer, cosim.wiring.CompiledCost = saved


def run_path(s, path: str):
    """The run of ``s`` on one engine path of :data:`LOOPS` (a tree before the lossless loop: its run_inproc)."""
    if path == "event" and hasattr(inproc, "_run_event_driven"):
        return inproc._run_event_driven(s, None, None)
    return run_inproc(s)


def closed_loop(s, repeats: int, paths=tuple(LOOPS), warm: bool = True) -> dict[str, tuple[float, float, float]]:
    """Per closed-loop path (:data:`LOOPS`): best real-time factor (wall clock, CPU time) of interleaved
    repeats, final cost.

    The CPU-time factor (T over this process's CPU time) leaves out the time other
    processes of a loaded machine take from this one.
    """
    wall, cpu, final = {k: 0.0 for k in paths}, {k: 0.0 for k in paths}, {}
    for name in paths if warm else ():
        with code_path(LOOPS[name][0]):
            run_path(s, LOOPS[name][1])  # warm: compile/load the cost
    for _ in range(repeats):
        for name in paths:
            with code_path(LOOPS[name][0]):
                t = time.process_time()
                rec = run_path(s, LOOPS[name][1])
                cpu[name] = max(cpu[name], s.duration_s / (time.process_time() - t))
            summary = rec.summary()
            wall[name] = max(wall[name], summary["real_time_factor"])
            final[name] = summary["final_cost"], digest(rec)
    return {k: (wall[k], cpu[k], *final[k]) for k in paths}


def digest(rec) -> str:
    """SHA-256 of a run's trajectory, inputs and costs: equal digests mean bit-for-bit equal runs."""
    h = hashlib.sha256()
    for a in (rec.poses, rec.inputs, rec.costs):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


def scenarios():
    """(label, scenario, standard x real time) of the closed-loop figures."""
    paper = load_scenario("paper_example_n2", ["plant={model: exact_unicycle}"])
    doc6 = random_task(0, 6, duration_s=100.0)
    doc6["plant"] = {"model": "exact_unicycle"}
    return [("N = 2 paper example", paper, 1500), ("N = 6 random task", validate_scenario(doc6), 250)]


def worker(repeats: int) -> None:
    """Print this tree's own closed-loop figures as JSON (run inside the baseline's tree)."""
    print(json.dumps({label: closed_loop(s, repeats, ("new",))["new"] for label, s, _ in scenarios()}))


@contextlib.contextmanager
def extracted(rev: str):
    """Commit ``rev``'s tree in a temporary directory, with this script placed in it: (root, script)."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        os.symlink("../configs", Path(tmp) / "cosim" / "configs")  # shipped scenarios by name
        script = Path(tmp) / "benchmarks" / "bench_optimizer_worker.py"
        script.write_text(Path(__file__).read_text())
        yield Path(tmp), script


def tree_loops(root: Path, script: Path, repeats: int) -> dict[str, list[float]]:
    """The closed-loop figures of the tree at ``root`` (``script``: this one, placed in it), in a child process."""
    out = subprocess.run([sys.executable, str(script), "--worker", "--repeats", str(repeats)], cwd=root,
                         env={**os.environ, "PYTHONPATH": str(root)}, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.splitlines()[-1])


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="repeats per figure (the best is kept)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args.repeats)
    print(f"agent-iteration (gradient + Armijo + convex-like check), H = 20, best of {args.repeats}")
    print(f"{'N':>3} {'new':>10} {'old':>10} {'old/new':>8} {'CasADi Function':>16} {'C calls alone':>14}")
    for n in (2, 4, 6):
        fast = per_iteration(*PATHS["new"], n, 2000, args.repeats)
        old = per_iteration(*PATHS["old"], n, 2000, args.repeats)
        slow = per_iteration(LegacyOptimizer, CasadiFunctionCost, n, 100, 2)
        floor = compiled_calls(n, 2000, args.repeats)
        bar = f"  standard ≤ 25 µs: {verdict(fast <= 25e-6)}" if n == 2 else ""
        print(f"{n:>3} {fast * 1e6:>8.1f}µs {old * 1e6:>8.1f}µs {old / fast:>7.2f}x {slow * 1e6:>14.0f}µs "
              f"{floor * 1e6:>12.1f}µs{bar}")
    cases, revs = scenarios(), (BASELINE, BEFORE, PYTHON_ITERATION, EVENT_DRIVEN)
    print(f"closed loop, inproc, exact plant (best of {args.repeats}; the code paths interleaved, and by turns "
          f"with the trees of {' and '.join(revs)} in child processes)")
    figs: dict[tuple[str, str], tuple] = {}  # (code path or commit, scenario) -> wall, CPU, final cost, digest
    with contextlib.ExitStack() as stack:
        trees = {rev: stack.enter_context(extracted(rev)) for rev in revs}  # each extracted once
        for r in range(args.repeats):
            for rev, (root, script) in trees.items():
                for label, fig in tree_loops(root, script, 1).items():
                    figs[rev, label] = faster(figs.get((rev, label)), fig)
            for label, fig in tree_loops(ROOT, Path(__file__), 1).items():  # like them: a fresh process
                figs["child", label] = faster(figs.get(("child", label)), fig)
            for label, s, _ in cases:
                for name, fig in closed_loop(s, 1, warm=r == 0).items():
                    figs[name, label] = faster(figs.get((name, label)), fig)
    for label, _, bar in cases:
        new = figs["new", label]
        others = [(name, figs[name, label]) for name in ("event-driven", "old")] + [(rev, figs[rev, label])
                                                                                   for rev in revs]
        print(f"  {label}: new {new[0]:7.1f}x real time, " + ", ".join(
            f"{name} {f[0]:7.1f}x ({new[0] / f[0]:.2f}x)" for name, f in others)
            + f"; on CPU time new {new[1]:7.1f}x, " + ", ".join(
            f"{name} {f[1]:7.1f}x ({new[1] / f[1]:.2f}x)" for name, f in others)
            + f"   standard ≥ {bar}x: {verdict(new[0] >= bar)}")
        child = figs["child", label]
        print(f"      in child processes alike, on CPU time: this tree {child[1]:7.1f}x, " + ", ".join(
            f"{rev} {figs[rev, label][1]:7.1f}x ({child[1] / figs[rev, label][1]:.2f}x)" for rev in revs))
        print(f"      final cost new {new[2]:.3g}, " + ", ".join(f"{name} {f[2]:.3g}" for name, f in others)
              + "; run bit for bit equal to " + ", ".join(f"{rev}'s: {new[3] == figs[rev, label][3]}" for rev in revs))


def faster(a: tuple | None, b: tuple) -> tuple:
    """Two figures (wall factor, CPU factor, final cost, digest) of one run merged: the best factors."""
    return b if a is None else (max(a[0], b[0]), max(a[1], b[1]), *b[2:])


if __name__ == "__main__":
    main()
