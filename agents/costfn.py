"""J and ∇J as compiled C: CasADi code generation, gcc, a disk cache and a thin ctypes layer.

Calling a CasADi ``Function`` from Python costs ~150 µs per call, almost all of it
overhead; the same function generated as C and called through ctypes with
pre-bound buffers costs a few µs. The optimizer evaluates J ~10 times per
iteration, so it uses :class:`CompiledCost`. The shared object is built once per
(N, H, δt, cost variant) and cached under ``$DMPC_CACHE_DIR`` (default
``~/.cache/dmpc-cosim``); weights, goal and scale are runtime parameters.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import sys
import tempfile
import time
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from agents.formation import CostParameters, predict, trajectory_cost
from agents.settings import ControllerSettings
from dmpc.errors import RunError

# Bump when the generated code changes meaning, so stale caches are not reused.
_CODEGEN_VERSION = "7"

#: the hand-written C compiled with the generated cost: entry points and the iteration (eq. 13-20)
ITERATION_C = Path(__file__).with_name("iteration.c")


class CostError(RunError):
    """The cost could not be generated, compiled or evaluated."""


def _cache_dir() -> Path:
    root = os.environ.get("DMPC_CACHE_DIR") or Path.home() / ".cache" / "dmpc-cosim"
    return Path(root) / "costfn"


def _nested(v: ca.SX, n: int, horizon: int) -> list[list[tuple]]:
    """v[(i*H + k)*2 + c] -> v[i][k] = (v, ω): the (N, H, 2) C-order layout of numpy."""
    return [[(v[(i * horizon + k) * 2], v[(i * horizon + k) * 2 + 1]) for k in range(horizon)]
            for i in range(n)]


def _per_robot(x: ca.SX, n: int, horizon: int) -> ca.SX:
    """x (N values) repeated over each robot's 2H inputs."""
    return ca.vertcat(*[ca.repmat(x[i], 2 * horizon, 1) for i in range(n)])


def _functions(n: int, horizon: int, dt: float, variant: str) -> tuple[ca.Function, ...]:
    """cost(z0, u, p) -> J; cost_grad -> (J, ∇_u J); convex(z0, u, γ, w, p) -> (J̃_1..J̃_N, J_new);
    check(z0, u, ũ, heard, w, p, lo, hi) -> (γ, the costs of convex, u + Σ w_j γ_j) from the received
    candidates ũ: γ_j = (clip(ũ_j) − u_j)/(1/N) for robots heard, 0 for the others (eq. 18);
    direction(z0, u, p, lo, hi) -> (J, ν, ∇_jJᵀν_j per robot j) with ν = P(u − ∇J) − u (eq. 13);
    trial(z0, u, ν, a, p) -> J(u + a_j ν_j), robot j stepped by a_j (the Armijo trial, eq. 14).

    ``convex`` serves the convex-like check (eq. 17): J̃_j of u with only robot j
    stepped by γ_j, and J of u + Σ w_j γ_j. Each robot's three predictions (at
    u_i, u_i + γ_i, u_i + w_i γ_i) are built once and shared by all N + 1 costs,
    3N trajectories instead of N(N+1).
    """
    z0 = ca.SX.sym("z0", 3 * n)
    u, gamma = ca.SX.sym("u", 2 * n * horizon), ca.SX.sym("gamma", 2 * n * horizon)
    w, p = ca.SX.sym("w", n), ca.SX.sym("p", CostParameters.size(n))
    zr = [[z0[3 * i + c] for c in range(3)] for i in range(n)]
    U, G = _nested(u, n, horizon), _nested(gamma, n, horizon)
    stepped = [[(a[0] + g[0], a[1] + g[1]) for a, g in zip(U[i], G[i])] for i in range(n)]
    weighted = [[(a[0] + w[i] * g[0], a[1] + w[i] * g[1]) for a, g in zip(U[i], G[i])] for i in range(n)]
    base = [predict(zr[i], U[i], dt, ca) for i in range(n)]
    moved = [predict(zr[i], stepped[i], dt, ca) for i in range(n)]
    J = trajectory_cost(base, U, p, variant, ca)
    singles = []
    for j in range(n):
        traj = [moved[i] if i == j else base[i] for i in range(n)]
        inputs = [stepped[i] if i == j else U[i] for i in range(n)]
        singles.append(trajectory_cost(traj, inputs, p, variant, ca))
    new = trajectory_cost([predict(zr[i], weighted[i], dt, ca) for i in range(n)], weighted, p, variant, ca)
    lo, hi, nu, a = ca.SX.sym("lo", 2), ca.SX.sym("hi", 2), ca.SX.sym("nu", 2 * n * horizon), ca.SX.sym("a", n)
    grad = ca.gradient(J, u)
    step = ca.fmin(ca.fmax(u - grad, ca.repmat(lo, n * horizon, 1)), ca.repmat(hi, n * horizon, 1)) - u
    block = [slice(2 * horizon * i, 2 * horizon * (i + 1)) for i in range(n)]
    slopes = ca.vertcat(*[ca.dot(grad[b], step[b]) for b in block])
    stepped_all = u + _per_robot(a, n, horizon) * nu
    costs = ca.cse(ca.vertcat(*singles, new))
    cand, heard = ca.SX.sym("cand", 2 * n * horizon), ca.SX.sym("heard", n)
    clipped = ca.fmin(ca.fmax(cand, ca.repmat(lo, n * horizon, 1)), ca.repmat(hi, n * horizon, 1))
    recovered = (clipped - u) * n * _per_robot(heard, n, horizon)
    return (
        ca.Function("cost", [z0, u, p], [J]),
        ca.Function("cost_grad", [z0, u, p], [J, ca.gradient(J, u)]),
        # the N + 1 costs share sub-expressions that only CSE finds (~25 % fewer instructions)
        ca.Function("convex", [z0, u, gamma, w, p], [costs]),
        ca.Function("check", [z0, u, cand, heard, w, p, lo, hi],
                    [recovered, ca.substitute(costs, gamma, recovered), u + _per_robot(w, n, horizon) * recovered]),
        ca.Function("direction", [z0, u, p, lo, hi], [J, step, slopes]),
        ca.Function("trial", [z0, u, nu, a, p], [ca.substitute(J, u, stepped_all)]),
    )


def build_library(n: int, horizon: int, dt: float, variant: str) -> Path:
    """Generate and compile J, ∇J for (N, H, δt, variant); return the cached .so path."""
    driver = ITERATION_C.read_text()
    key = f"{_CODEGEN_VERSION}|{ca.__version__}|{n}|{horizon}|{dt!r}|{variant}|{driver}"
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    target = _cache_dir() / f"cost_n{n}_h{horizon}_{digest}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    # long work says what it is doing: N = 16 takes minutes, and it happens once per (N, H, δt)
    print(f"dmpc: compiling J and its gradient for N = {n}, H = {horizon} (once; cached in {target.parent})",
          file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    functions = _functions(n, horizon, dt, variant)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp) / "cost.c"
        gen = ca.CodeGenerator("cost", {"casadi_real": "double", "casadi_int": "long long int"})
        for f in functions:
            gen.add(f)
        gen.generate(tmp + "/")
        sizes = dict(
            IW=max(f.sz_iw() for f in functions),
            W=max(f.sz_w() for f in functions),
            ARG=max(f.sz_arg() for f in functions),
            RES=max(f.sz_res() for f in functions),
        )
        with src.open("a") as f:
            f.write("".join(f"\n#define DMPC_{k} {v}" for k, v in sizes.items()) + "\n")
            f.write(f'#line 1 "{ITERATION_C}"\n' + driver)
        so = Path(tmp) / "cost.so"
        # CasADi's helpers (casadi_sq, fmin, fmax) are exported functions: in a -fPIC shared object gcc
        # must call each through the PLT (thousands of calls per J) unless told no one interposes them;
        # then it inlines them -- same arithmetic, bit for bit, half the time (docs/algorithm.md)
        cmd = ["gcc", "-O2", "-fno-semantic-interposition", "-shared", "-fPIC", "-o", str(so), str(src)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise CostError(f"compiling the cost failed ({' '.join(cmd)}):\n{done.stderr[-2000:]}")
        os.replace(so, target)  # atomic: concurrent builders race harmlessly
    print(f"dmpc: compiled the cost in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return target


_BUFFERS = ("z0", "p", "lo", "hi", "u", "J", "nu", "slope", "a", "cand", "heard", "w0", "gamma", "costs", "blend",
            "w", "ranked", "trial_u", "own")
_COUNTERS = ("iterations", "armijo_failures", "unresolved", "eliminations", "backtracks")


class AgentBuffers(ctypes.Structure):
    """``dmpc_agent`` of agents/iteration.c, field for field: one agent's buffers and settings."""

    _fields_ = ([(k, ctypes.c_void_p) for k in _BUFFERS]
                + [(k, ctypes.c_double) for k in ("alpha_bar", "beta", "sigma", "rounding", "last_cost",
                                                  "rounding_per_metre", "initial_fraction")]
                + [(k, ctypes.c_longlong) for k in ("n", "h", "i", "max_backtracks", "started", *_COUNTERS)])


@lru_cache(maxsize=None)
def _load(path: str) -> ctypes.CDLL:
    lib = ctypes.CDLL(path)
    ptr = ctypes.c_void_p
    lib.dmpc_cost.argtypes = [ptr] * 4
    lib.dmpc_cost_grad.argtypes = [ptr] * 5
    lib.dmpc_convex.argtypes = [ptr] * 6
    lib.dmpc_propose.argtypes = lib.dmpc_update.argtypes = [ctypes.POINTER(AgentBuffers)]
    lib.dmpc_start_step.argtypes = [ctypes.POINTER(AgentBuffers), ptr]
    lib.dmpc_start_step.restype = None
    lib.dmpc_lossless_step.argtypes = [ctypes.POINTER(ctypes.POINTER(AgentBuffers)), ctypes.c_longlong, ptr,
                                       ctypes.c_longlong, ptr, ptr]
    lib.dmpc_propose_all.argtypes = [ctypes.POINTER(ctypes.POINTER(AgentBuffers)), ctypes.c_longlong]
    lib.dmpc_check_all.argtypes = [ctypes.POINTER(ctypes.POINTER(AgentBuffers)), ctypes.c_longlong, ptr]
    for f in (lib.dmpc_cost, lib.dmpc_cost_grad, lib.dmpc_convex, lib.dmpc_propose, lib.dmpc_update,
              lib.dmpc_lossless_step, lib.dmpc_propose_all, lib.dmpc_check_all):
        f.restype = ctypes.c_int
    lib.dmpc_agent_size.restype = ctypes.c_longlong
    if lib.dmpc_agent_size() != ctypes.sizeof(AgentBuffers):  # a field added on one side only
        raise CostError(f"{path}: dmpc_agent has {lib.dmpc_agent_size()} bytes, its mirror AgentBuffers "
                        f"{ctypes.sizeof(AgentBuffers)}: agents/iteration.c and agents/costfn.py disagree")
    return lib


class CompiledCost:
    """Scaled J(z0, u) and ∇_u J for one formation, with state and parameters bound.

    ``u`` arrays have shape (N, H, 2); the gradient is returned in the same shape
    (a view of an internal buffer, valid until the next call). :meth:`iteration`
    binds one agent's Algorithm 1 iteration, compiled in the same library.
    """

    def __init__(self, n: int, horizon: int, dt: float, variant: str, params: np.ndarray):
        if len(params) != CostParameters.size(n):
            raise ValueError(f"cost parameters: expected {CostParameters.size(n)} values, got {len(params)}")
        self.n, self.horizon = n, horizon
        self._lib = lib = _load(str(build_library(n, horizon, dt, variant)))
        self._cost, self._cost_grad, self._convex = lib.dmpc_cost, lib.dmpc_cost_grad, lib.dmpc_convex
        self._z0 = np.zeros(3 * n)
        self._p = np.array(params, dtype=float)
        self._scale = float(CostParameters.unpack(self._p, n).scale)  # read per step by the agent
        self._u = np.zeros((n, horizon, 2))
        self._J = np.zeros(1)
        self._g = np.zeros((n, horizon, 2))
        self._gamma = np.zeros((n, horizon, 2))
        self._w = np.zeros(n)
        self._out = np.zeros(n + 1)
        self._lo, self._hi = np.full(2, -np.inf), np.full(2, np.inf)
        a = {k: ctypes.c_void_p(getattr(self, k).ctypes.data) for k in ("_z0", "_p", "_u", "_J", "_g", "_gamma",
                                                                          "_w", "_out")}  # bound once
        self._args_cost = (a["_z0"], a["_u"], a["_p"], a["_J"])
        self._args_grad = (a["_z0"], a["_u"], a["_p"], a["_J"], a["_g"])
        self._args_convex = (a["_z0"], a["_u"], a["_gamma"], a["_w"], a["_p"], a["_out"])

    @property
    def parameters(self) -> CostParameters:
        return CostParameters.unpack(self._p, self.n)

    @property
    def scale(self) -> float:
        return self._scale

    def set_state(self, z: np.ndarray) -> None:
        """Bind the measured formation state z(t), (N, 3)."""
        self._z0[:] = np.asarray(z, dtype=float).ravel()

    def set_bounds(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Bind the input box U_i = [lower, upper] (per (v, ω)) that the iteration projects onto."""
        self._lo[:], self._hi[:] = lower, upper

    def value(self, u: np.ndarray) -> float:
        """Scaled J̃(z(t), u)."""
        np.copyto(self._u, u)
        if self._cost(*self._args_cost):
            raise CostError("evaluating J failed")
        return self._J.item()

    def value_and_gradient(self, u: np.ndarray) -> tuple[float, np.ndarray]:
        """Scaled J̃ and its gradient with respect to every robot's inputs."""
        np.copyto(self._u, u)
        if self._cost_grad(*self._args_grad):
            raise CostError("evaluating ∇J failed")
        return self._J.item(), self._g

    def convex_costs(self, u: np.ndarray, gamma: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Scaled (J̃(ũ_1), …, J̃(ũ_N), J̃(u + Σ_j w_j γ_j)) for the convex-like check (eq. 17)."""
        np.copyto(self._u, u)
        np.copyto(self._gamma, gamma)
        np.copyto(self._w, w)
        if self._convex(*self._args_convex):
            raise CostError("evaluating the convex-like check failed")
        return self._out.copy()

    def iteration(self, i: int, view: np.ndarray, settings: ControllerSettings,
                  rounding_per_metre: float = 0.0) -> CompiledIteration:
        """Agent i's iteration (agents/iteration.c) on ``view``, at this cost's state and bounds; J̃'s
        rounding level is ``rounding_per_metre``·max|z|·sqrt(J̃) (docs/algorithm.md)."""
        return CompiledIteration(self, i, view, settings, rounding_per_metre)


class CompiledIteration:
    """One agent's Algorithm 1 iteration in C: :meth:`propose` (eq. 13-16), :meth:`update` (eq. 17-20).

    Holds the numpy buffers that the C ``dmpc_agent`` points into; ``view`` is the
    agent's u^[p], read and updated in place. Fill :attr:`cand` and :attr:`heard`
    before :meth:`update`. :meth:`counters` reads the iteration's counters.
    """

    def __init__(self, cost: CompiledCost, i: int, view: np.ndarray, settings: ControllerSettings,
                 rounding_per_metre: float = 0.0):
        n, h = cost.n, cost.horizon
        if view.shape != (n, h, 2) or view.dtype != np.float64 or not view.flags.c_contiguous:
            raise ValueError(f"the view must be a C-contiguous float64 array of shape {(n, h, 2)}")
        self.cand, self.heard, self.w0 = np.zeros((n, h, 2)), np.zeros(n), np.full(n, 1.0 / n)
        self.own = np.zeros((h, 2))
        arrays = dict(z0=cost._z0, p=cost._p, lo=cost._lo, hi=cost._hi, u=view, J=np.zeros(1),
                      nu=np.zeros((n, h, 2)), slope=np.zeros(n), a=np.zeros(n), cand=self.cand, heard=self.heard,
                      w0=self.w0, gamma=np.zeros((n, h, 2)), costs=np.zeros(n + 1), blend=np.zeros((n, h, 2)),
                      w=np.zeros(n), ranked=np.zeros(n), trial_u=np.zeros((n, h, 2)), own=self.own)
        self._arrays = arrays  # kept alive: the C struct holds their addresses
        self.buffers = AgentBuffers(**{k: arrays[k].ctypes.data for k in _BUFFERS}, alpha_bar=settings.alpha_bar,
                                    beta=settings.beta, sigma=settings.sigma, last_cost=math.nan,
                                    rounding_per_metre=rounding_per_metre,
                                    initial_fraction=settings.initial_guess_fraction, n=n, h=h, i=i,
                                    max_backtracks=settings.max_backtracks)
        self._ref = ctypes.byref(self.buffers)
        self._lib = cost._lib
        self._propose, self._update = self._lib.dmpc_propose, self._lib.dmpc_update
        self._start_step = self._lib.dmpc_start_step

    def start_step(self, z: np.ndarray) -> None:
        """Step t begins at z(t), (N, 3) float64 C-order: bind it and warm-start the view (eq. 21)."""
        self._start_step(self._ref, z.ctypes.data)

    @property
    def rounding(self) -> float:
        """J̃'s rounding level at this step's state is this times sqrt(J̃) (read by every Armijo search)."""
        return self.buffers.rounding

    def propose(self) -> np.ndarray:
        """The own candidate u_i^[p+1] (a new array)."""
        if self._propose(self._ref):
            raise CostError("evaluating the descent direction or an Armijo trial failed")
        return self.own.copy()

    def update(self) -> None:
        """The convex-like check on :attr:`cand`/:attr:`heard`; the view takes the result."""
        if self._update(self._ref):
            raise CostError("evaluating the convex-like check failed")

    @property
    def last_cost(self) -> float:
        """Scaled J̃ of the view after the latest call."""
        return self.buffers.last_cost

    def counters(self) -> dict[str, int]:
        """The C's counters so far, by name (:data:`_COUNTERS`)."""
        return {k: getattr(self.buffers, k) for k in _COUNTERS}


class LosslessIterations:
    """The iterations of a whole formation on a lossless network, in C (agents/iteration.c).

    With an exact codec one call runs a time step (:meth:`step`, ``dmpc_lossless_step``): every
    candidate arrives exactly, so one descent direction and one convex-like check serve all.
    Otherwise an iteration is two calls around the codec: :meth:`propose_all`, then
    :meth:`check_all` on the candidates as decoded. ``iterations``: the N agents'
    :class:`CompiledIteration` (robot order, one library); ``gate_lo``/``gate_hi``: the (H, 2)
    bounds a receiver's gate admits (agents/gate.py).
    """

    def __init__(self, iterations: list[CompiledIteration], gate_lo: np.ndarray, gate_hi: np.ndarray):
        self._refs = (ctypes.POINTER(AgentBuffers) * len(iterations))(*[ctypes.pointer(it.buffers)
                                                                         for it in iterations])
        self._keep = iterations  # the structs the pointers point to
        self.owns = [it.own for it in iterations]  # each agent's candidate after propose_all
        self._lo, self._hi = (np.ascontiguousarray(b, dtype=float) for b in (gate_lo, gate_hi))
        self.n = len(iterations)
        lib = iterations[0]._lib
        self._step, self._propose_all = lib.dmpc_lossless_step, lib.dmpc_propose_all
        self._check_all = lib.dmpc_check_all

    def step(self, z: np.ndarray, count: int) -> int:
        """Every agent starts the step at z (N, 3) float64 C-order, then ``count`` iterations; 0, or the
        C's code: 1-2 a proposal failed, 3 a candidate the gate refuses, 11 the check failed."""
        return self._step(self._refs, self.n, z.ctypes.data, count, self._lo.ctypes.data, self._hi.ctypes.data)

    def propose_all(self) -> int:
        """Every agent's proposal into :attr:`owns`; 0, or 1-2 as :meth:`step`."""
        return self._propose_all(self._refs, self.n)

    def check_all(self, decoded: np.ndarray) -> int:
        """Every agent's check on ``decoded`` (N, H, 2) float64 C-order; 0, or 11 as :meth:`step`."""
        return self._check_all(self._refs, self.n, decoded.ctypes.data)
