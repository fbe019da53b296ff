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
from dmpc.errors import RunError

# Bump when the generated code changes meaning, so stale caches are not reused.
_CODEGEN_VERSION = "6"

_WRAPPER = r"""
/* Flat-pointer entry points so ctypes needs no pointer arrays per call. */
static casadi_int dmpc_iw[{iw} + 1];
static casadi_real dmpc_w[{w} + 1];

CASADI_SYMBOL_EXPORT int dmpc_cost(const double* z0, const double* u, const double* p, double* J) {{
  const casadi_real* arg[{arg}] = {{z0, u, p}};
  casadi_real* res[{res}] = {{J}};
  return cost(arg, res, dmpc_iw, dmpc_w, 0);
}}

CASADI_SYMBOL_EXPORT int dmpc_cost_grad(const double* z0, const double* u, const double* p,
                                        double* J, double* g) {{
  const casadi_real* arg[{arg}] = {{z0, u, p}};
  casadi_real* res[{res}] = {{J, g}};
  return cost_grad(arg, res, dmpc_iw, dmpc_w, 0);
}}

CASADI_SYMBOL_EXPORT int dmpc_convex(const double* z0, const double* u, const double* gamma,
                                     const double* w, const double* p, double* out) {{
  const casadi_real* arg[{arg}] = {{z0, u, gamma, w, p}};
  casadi_real* res[{res}] = {{out}};
  return convex(arg, res, dmpc_iw, dmpc_w, 0);
}}

CASADI_SYMBOL_EXPORT int dmpc_direction(const double* z0, const double* u, const double* p,
                                        const double* lo, const double* hi,
                                        double* J, double* nu, double* slope) {{
  const casadi_real* arg[{arg}] = {{z0, u, p, lo, hi}};
  casadi_real* res[{res}] = {{J, nu, slope}};
  return direction(arg, res, dmpc_iw, dmpc_w, 0);
}}

CASADI_SYMBOL_EXPORT int dmpc_check(const double* z0, const double* u, const double* cand,
                                    const double* heard, const double* w, const double* p,
                                    const double* lo, const double* hi,
                                    double* gamma, double* out, double* u_new) {{
  const casadi_real* arg[{arg}] = {{z0, u, cand, heard, w, p, lo, hi}};
  casadi_real* res[{res}] = {{gamma, out, u_new}};
  return check(arg, res, dmpc_iw, dmpc_w, 0);
}}

CASADI_SYMBOL_EXPORT int dmpc_trial(const double* z0, const double* u, const double* nu,
                                    const double* a, const double* p, double* J) {{
  const casadi_real* arg[{arg}] = {{z0, u, nu, a, p}};
  casadi_real* res[{res}] = {{J}};
  return trial(arg, res, dmpc_iw, dmpc_w, 0);
}}

"""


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
    key = f"{_CODEGEN_VERSION}|{ca.__version__}|{n}|{horizon}|{dt!r}|{variant}"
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
            iw=max(f.sz_iw() for f in functions),
            w=max(f.sz_w() for f in functions),
            arg=max(f.sz_arg() for f in functions),
            res=max(f.sz_res() for f in functions),
        )
        with src.open("a") as f:
            f.write(_WRAPPER.format(**sizes))
        so = Path(tmp) / "cost.so"
        cmd = ["gcc", "-O2", "-shared", "-fPIC", "-o", str(so), str(src)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise CostError(f"compiling the cost failed ({' '.join(cmd)}):\n{done.stderr[-2000:]}")
        os.replace(so, target)  # atomic: concurrent builders race harmlessly
    print(f"dmpc: compiled the cost in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return target


@lru_cache(maxsize=None)
def _load(path: str) -> ctypes.CDLL:
    lib = ctypes.CDLL(path)
    ptr = ctypes.c_void_p
    lib.dmpc_cost.argtypes = [ptr] * 4
    lib.dmpc_cost_grad.argtypes = [ptr] * 5
    lib.dmpc_convex.argtypes = [ptr] * 6
    lib.dmpc_direction.argtypes = [ptr] * 8
    lib.dmpc_trial.argtypes = [ptr] * 6
    lib.dmpc_check.argtypes = [ptr] * 11
    for f in (lib.dmpc_cost, lib.dmpc_cost_grad, lib.dmpc_convex, lib.dmpc_direction, lib.dmpc_trial, lib.dmpc_check):
        f.restype = ctypes.c_int
    return lib


class CompiledCost:
    """Scaled J(z0, u) and ∇_u J for one formation, with state and parameters bound.

    ``u`` arrays have shape (N, H, 2); the gradient is returned in the same shape
    (a view of an internal buffer, valid until the next call).
    """

    def __init__(self, n: int, horizon: int, dt: float, variant: str, params: np.ndarray):
        if len(params) != CostParameters.size(n):
            raise ValueError(f"cost parameters: expected {CostParameters.size(n)} values, got {len(params)}")
        self.n, self.horizon = n, horizon
        lib = _load(str(build_library(n, horizon, dt, variant)))
        self._cost, self._cost_grad, self._convex = lib.dmpc_cost, lib.dmpc_cost_grad, lib.dmpc_convex
        self._direction, self._trial, self._check = lib.dmpc_direction, lib.dmpc_trial, lib.dmpc_check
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
        self._nu, self._slope, self._a = np.zeros((n, horizon, 2)), np.zeros(n), np.zeros(n)
        self._cand, self._heard = np.zeros((n, horizon, 2)), np.zeros(n)
        self._recovered, self._blend = np.zeros((n, horizon, 2)), np.zeros((n, horizon, 2))
        names = ("_z0", "_p", "_u", "_J", "_g", "_gamma", "_w", "_out", "_lo", "_hi", "_nu", "_slope", "_a",
                 "_cand", "_heard", "_recovered", "_blend")
        a = {k: ctypes.c_void_p(getattr(self, k).ctypes.data) for k in names}  # bound once, passed per call
        self._args_cost = (a["_z0"], a["_u"], a["_p"], a["_J"])
        self._args_grad = (a["_z0"], a["_u"], a["_p"], a["_J"], a["_g"])
        self._args_convex = (a["_z0"], a["_u"], a["_gamma"], a["_w"], a["_p"], a["_out"])
        self._args_direction = (a["_z0"], a["_u"], a["_p"], a["_lo"], a["_hi"], a["_J"], a["_nu"], a["_slope"])
        self._args_trial = (a["_z0"], a["_u"], a["_nu"], a["_a"], a["_p"], a["_J"])
        self._args_check = (a["_z0"], a["_u"], a["_cand"], a["_heard"], a["_w"], a["_p"], a["_lo"], a["_hi"],
                            a["_recovered"], a["_out"], a["_blend"])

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
        """Bind the input box U_i = [lower, upper] (per (v, ω)) that :meth:`direction` projects onto."""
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

    def direction(self, u: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """J̃(u), every robot's projected-gradient direction ν_j = P(u_j − ∇_j J̃) − u_j (eq. 13)
        and slope ∇_j J̃ᵀν_j, (N,). ν and the slopes are views of internal buffers, valid until
        the next call; :meth:`trial_value` steps along this ν from this u.
        """
        np.copyto(self._u, u)
        if self._direction(*self._args_direction):
            raise CostError("evaluating the descent direction failed")
        return self._J.item(), self._nu, self._slope

    def trial_value(self, i: int, alpha: float) -> float:
        """J̃ with robot i's inputs at u_i + α ν_i, the u and ν of the latest :meth:`direction`."""
        self._a[i] = alpha
        failed = self._trial(*self._args_trial)
        self._a[i] = 0.0
        if failed:
            raise CostError("evaluating an Armijo trial failed")
        return self._J.item()

    def check_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """The buffers :meth:`check` reads ũ (N, H, 2) and heard (N,) from, to be filled in place."""
        return self._cand, self._heard

    def check(self, u: np.ndarray, cand: np.ndarray, heard: np.ndarray,
              w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The convex-like check (eq. 17-18) from received candidates ũ (N, H, 2) in one call.

        ``heard[j]`` is 1 for a robot whose candidate arrived, 0 for one that counts as
        not moved. Returns γ (clipped to the bounds of :meth:`set_bounds`, recovered with
        w_j = 1/N), the costs of :meth:`convex_costs` at that γ and w, and u + Σ_j w_j γ_j;
        views of internal buffers, valid until the next call.
        """
        np.copyto(self._u, u)
        np.copyto(self._cand, cand)
        np.copyto(self._heard, heard)
        np.copyto(self._w, w)
        if self._check(*self._args_check):
            raise CostError("evaluating the convex-like check failed")
        return self._recovered, self._out, self._blend
