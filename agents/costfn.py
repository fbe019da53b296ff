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
import tempfile
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from agents.formation import horizon_cost, n_parameters

# Bump when the generated code changes meaning, so stale caches are not reused.
_CODEGEN_VERSION = "1"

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

/* J for nb input trajectories stored back to back (the convex-like check). */
CASADI_SYMBOL_EXPORT int dmpc_cost_batch(const double* z0, const double* u, long nb,
                                         const double* p, double* J) {{
  for (long b = 0; b < nb; ++b)
    if (dmpc_cost(z0, u + b * {nu}, p, J + b)) return 1;
  return 0;
}}
"""


class CostError(RuntimeError):
    """The cost could not be generated, compiled or evaluated."""


def _cache_dir() -> Path:
    root = os.environ.get("DMPC_CACHE_DIR") or Path.home() / ".cache" / "dmpc-cosim"
    return Path(root) / "costfn"


def _functions(n: int, horizon: int, dt: float, variant: str) -> tuple[ca.Function, ca.Function]:
    z0 = ca.SX.sym("z0", 3 * n)
    u = ca.SX.sym("u", 2 * n * horizon)
    p = ca.SX.sym("p", n_parameters(n))
    z_rows = [[z0[3 * i + c] for c in range(3)] for i in range(n)]
    u_nested = [
        [(u[(i * horizon + k) * 2], u[(i * horizon + k) * 2 + 1]) for k in range(horizon)]
        for i in range(n)
    ]
    J = horizon_cost(z_rows, u_nested, p, dt, variant, ca)
    cost = ca.Function("cost", [z0, u, p], [J])
    cost_grad = ca.Function("cost_grad", [z0, u, p], [J, ca.gradient(J, u)])
    return cost, cost_grad


def build_library(n: int, horizon: int, dt: float, variant: str) -> Path:
    """Generate and compile J, ∇J for (N, H, δt, variant); return the cached .so path."""
    key = f"{_CODEGEN_VERSION}|{ca.__version__}|{n}|{horizon}|{dt!r}|{variant}"
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    target = _cache_dir() / f"cost_n{n}_h{horizon}_{digest}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    cost, cost_grad = _functions(n, horizon, dt, variant)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp) / "cost.c"
        gen = ca.CodeGenerator("cost", {"casadi_real": "double", "casadi_int": "long long int"})
        gen.add(cost)
        gen.add(cost_grad)
        gen.generate(tmp + "/")
        sizes = dict(
            iw=max(cost.sz_iw(), cost_grad.sz_iw()),
            w=max(cost.sz_w(), cost_grad.sz_w()),
            arg=max(cost_grad.sz_arg(), 3),
            res=max(cost_grad.sz_res(), 2),
            nu=2 * n * horizon,
        )
        with src.open("a") as f:
            f.write(_WRAPPER.format(**sizes))
        so = Path(tmp) / "cost.so"
        cmd = ["gcc", "-O2", "-shared", "-fPIC", "-o", str(so), str(src)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise CostError(f"compiling the cost failed ({' '.join(cmd)}):\n{done.stderr[-2000:]}")
        os.replace(so, target)  # atomic: concurrent builders race harmlessly
    return target


@lru_cache(maxsize=None)
def _load(path: str) -> ctypes.CDLL:
    lib = ctypes.CDLL(path)
    ptr = ctypes.c_void_p
    lib.dmpc_cost.argtypes = [ptr] * 4
    lib.dmpc_cost_grad.argtypes = [ptr] * 5
    lib.dmpc_cost_batch.argtypes = [ptr, ptr, ctypes.c_long, ptr, ptr]
    for f in (lib.dmpc_cost, lib.dmpc_cost_grad, lib.dmpc_cost_batch):
        f.restype = ctypes.c_int
    return lib


class CompiledCost:
    """Scaled J(z0, u) and ∇_u J for one formation, with state and parameters bound.

    ``u`` arrays have shape (N, H, 2); the gradient is returned in the same shape
    (a view of an internal buffer, valid until the next call).
    """

    def __init__(self, n: int, horizon: int, dt: float, variant: str, params: np.ndarray):
        if len(params) != n_parameters(n):
            raise ValueError(f"cost parameters: expected {n_parameters(n)} values, got {len(params)}")
        self.n, self.horizon = n, horizon
        lib = _load(str(build_library(n, horizon, dt, variant)))
        self._cost, self._cost_grad, self._batch = lib.dmpc_cost, lib.dmpc_cost_grad, lib.dmpc_cost_batch
        self._z0 = np.zeros(3 * n)
        self._p = np.array(params, dtype=float)
        self._u = np.zeros((n, horizon, 2))
        self._J = np.zeros(1)
        self._g = np.zeros((n, horizon, 2))
        self._a = {k: getattr(self, k).ctypes.data for k in ("_z0", "_p", "_u", "_J", "_g")}

    @property
    def scale(self) -> float:
        return float(self._p[-1])

    def set_state(self, z: np.ndarray) -> None:
        """Bind the measured formation state z(t), (N, 3)."""
        self._z0[:] = np.asarray(z, dtype=float).ravel()

    def value(self, u: np.ndarray) -> float:
        """Scaled J̃(z(t), u)."""
        np.copyto(self._u, u)
        a = self._a
        if self._cost(a["_z0"], a["_u"], a["_p"], a["_J"]):
            raise CostError("evaluating J failed")
        return float(self._J[0])

    def value_and_gradient(self, u: np.ndarray) -> tuple[float, np.ndarray]:
        """Scaled J̃ and its gradient with respect to every robot's inputs."""
        np.copyto(self._u, u)
        a = self._a
        if self._cost_grad(a["_z0"], a["_u"], a["_p"], a["_J"], a["_g"]):
            raise CostError("evaluating ∇J failed")
        return float(self._J[0]), self._g

    def values(self, batch: np.ndarray) -> np.ndarray:
        """Scaled J̃ for each of B input trajectories, batch shape (B, N, H, 2)."""
        batch = np.ascontiguousarray(batch, dtype=float)
        out = np.empty(len(batch))
        a = self._a
        if self._batch(a["_z0"], batch.ctypes.data, len(batch), a["_p"], out.ctypes.data):
            raise CostError("evaluating J (batch) failed")
        return out
