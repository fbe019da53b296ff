"""Modelica -> explicit ODE: rumoca parses and flattens, CasADi holds the equations.

The Modelica sources in ``fmus/`` are the single source of the plant equations.
rumoca 0.9.13 flattens a model to the implicit DAE f(x, ẋ, z, u, p, t) = 0 as CasADi
SX residuals (``Model.to_casadi("dae")``) and reports the variable metadata
(``Model.to_dict("dae")``: causality, start/binding expressions, units,
descriptions). Its own solve-stage exports are not used: measured on
DiffDriveRobot.mo, ``casadi-solve`` indexes past the state vector and
``c-solve``/``embedded-c`` read algebraic slots that nothing computes, as soon as
a model has algebraic variables; its FMI 2.0 Co-Simulation is forward Euler and
its FMI 3.0 one ignores start values given by parameters (the initial pose).

:func:`lower` solves the residuals for (ẋ, z) symbolically (:func:`causalise`:
block-triangular order, each block affine in its own unknowns) and hands
:mod:`fmus.codegen` four CasADi functions: calculated parameters, initial
states, ẋ and z.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import casadi as ca

from dmpc.errors import BuildError


class ModelicaError(BuildError, ValueError):
    """A Modelica model cannot be turned into an FMU by this generator; the message says why."""


@dataclass(frozen=True)
class Var:
    """One model variable with its FMI role."""

    name: str
    causality: str  # FMI causality: input, output, parameter, calculatedParameter, local
    description: Optional[str] = None
    unit: Optional[str] = None
    start: Optional[float] = None  # literal start (inputs and independent parameters only)


@dataclass
class ExplicitModel:
    """ẋ = f(t, x, u, p), z = g(t, x, u, p), x(0) = s(p): a flattened model, solved for ẋ and z.

    ``parameters`` are in the order of the CasADi vector p; the calculated ones
    (a binding that refers to other parameters, e.g. ``d1`` or ``pi_l.Kp = Kp``)
    are filled in by ``calc``.
    """

    name: str
    description: str
    states: list[Var]
    algebraics: list[Var]
    inputs: list[Var]
    parameters: list[Var]
    calc: ca.Function  # p -> p with the calculated entries evaluated
    start: ca.Function  # p -> x(0)
    ode: ca.Function  # (t, x, u, p) -> ẋ
    alg: ca.Function  # (t, x, u, p) -> z
    digest: str = ""  # hash of the equations and metadata (the FMU's GUID / instantiation token)


_BINARY = {
    "Add": lambda a, b: a + b,
    "Sub": lambda a, b: a - b,
    "Mul": lambda a, b: a * b,
    "Div": lambda a, b: a / b,
    "Exp": lambda a, b: a**b,
    "Lt": lambda a, b: a < b,
    "Le": lambda a, b: a <= b,
    "Gt": lambda a, b: a > b,
    "Ge": lambda a, b: a >= b,
    "Eq": lambda a, b: a == b,
    "Neq": lambda a, b: a != b,
    "And": ca.logic_and,
    "Or": ca.logic_or,
}
_BUILTIN = {
    "Sin": ca.sin, "Cos": ca.cos, "Tan": ca.tan, "Asin": ca.asin, "Acos": ca.acos,
    "Atan": ca.atan, "Atan2": ca.atan2, "Sinh": ca.sinh, "Cosh": ca.cosh, "Tanh": ca.tanh,
    "Sqrt": ca.sqrt, "Exp": ca.exp, "Log": ca.log, "Log10": ca.log10, "Abs": ca.fabs,
    "Sign": ca.sign, "Floor": ca.floor, "Ceil": ca.ceil, "Max": ca.fmax, "Min": ca.fmin,
}


def _ref_name(node: dict) -> str:
    name = node["name"]
    return name["name"] if isinstance(name, dict) else name


def _expr(node: Any, env: dict[str, Any], what: str) -> Any:
    """A rumoca expression tree (start or binding) as a CasADi expression over ``env``."""
    if not isinstance(node, dict) or len(node) != 1:
        raise ModelicaError(f"{what}: unexpected expression {node!r}")
    (kind, body), = node.items()
    if kind == "Literal":
        (_, value), = body["value"].items()
        return float(value)
    if kind == "VarRef":
        if body.get("subscripts"):
            raise ModelicaError(f"{what}: subscripted references are not supported")
        name = _ref_name(body)
        if name not in env:
            raise ModelicaError(f"{what}: refers to {name!r}, which is not a parameter or constant")
        return env[name]
    if kind == "Binary" and body["op"] in _BINARY:
        return _BINARY[body["op"]](_expr(body["lhs"], env, what), _expr(body["rhs"], env, what))
    if kind == "Unary" and body["op"] in ("Minus", "Plus", "Not"):
        arg = _expr(body["rhs"], env, what)
        return {"Minus": -arg, "Plus": arg, "Not": ca.logic_not(arg)}[body["op"]]
    if kind == "BuiltinCall" and body["function"] in _BUILTIN:
        return _BUILTIN[body["function"]](*(_expr(a, env, what) for a in body["args"]))
    if kind == "If":
        out = _expr(body["else_branch"], env, what)
        for cond, value in reversed(body["branches"]):
            out = ca.if_else(_expr(cond, env, what), _expr(value, env, what), out)
        return out
    op = body.get("op") or body.get("function") if isinstance(body, dict) else None
    raise ModelicaError(f"{what}: expression kind {kind}{f' ({op})' if op else ''} is not supported")


def _refs(node: Any) -> set[str]:
    """Names referenced anywhere in an expression tree."""
    if isinstance(node, dict):
        out = {_ref_name(node["VarRef"])} if "VarRef" in node else set()
        for v in node.values():
            out |= _refs(v)
        return out
    if isinstance(node, list):
        return set().union(*(_refs(v) for v in node)) if node else set()
    return set()


def _literal(node: Any) -> Optional[float]:
    if isinstance(node, dict) and "Literal" in node:
        (_, value), = node["Literal"]["value"].items()
        return float(value)
    return None


def causalise(residuals: ca.SX, unknowns: ca.SX, names: Optional[list[str]] = None) -> ca.SX:
    """Solve residuals(w) = 0 for w, block by block in block-triangular order.

    The incidence of unknowns in equations is permuted to block-triangular form
    (CasADi's Dulmage-Mendelsohn ``btf``); each block is solved once the unknowns
    it also refers to are known, and its solution substituted into the rest. A
    block must be affine in its own unknowns: a scalar block gives w_j = -b/a
    exactly, an algebraic loop one symbolic linear solve. Nonlinear blocks are
    refused (no Newton iteration inside the FMU). ``names`` label the unknowns in errors.
    """
    n = unknowns.numel()
    names = names or [f"w[{j}]" for j in range(n)]
    if residuals.numel() != n:
        raise ModelicaError(f"{residuals.numel()} equations for {n} derivatives and algebraic variables")
    if n == 0:
        return ca.SX(0, 1)
    _, rowperm, colperm, rowblock, colblock, _, _ = ca.jacobian(residuals, unknowns).sparsity().btf()
    blocks = [([rowperm[k] for k in range(rowblock[b], rowblock[b + 1])],
               [colperm[k] for k in range(colblock[b], colblock[b + 1])]) for b in range(len(rowblock) - 1)]
    if any(len(rows) != len(cols) for rows, cols in blocks):
        raise ModelicaError("the equations are structurally singular (not one equation per unknown)")
    res = [residuals[i] for i in range(n)]
    w = [unknowns[j] for j in range(n)]
    solution: list[Optional[ca.SX]] = [None] * n
    while blocks:
        unsolved = [j for j in range(n) if solution[j] is None]
        for rows, cols in blocks:
            others = [w[j] for j in unsolved if j not in cols]
            r = ca.vertcat(*(res[i] for i in rows))
            if others and ca.depends_on(r, ca.vertcat(*others)):
                continue  # needs an unknown of a block not solved yet
            wc = ca.vertcat(*(w[j] for j in cols))
            a = ca.jacobian(r, wc)
            if ca.depends_on(a, wc):
                what = (names[cols[0]] if len(cols) == 1 else
                        "the algebraic loop of " + ", ".join(names[j] for j in cols))
                raise ModelicaError(f"equations are nonlinear in {what}: not supported (no Newton "
                                    "iteration inside the FMU)")
            b = ca.substitute(r, wc, ca.SX.zeros(len(cols)))
            if len(cols) == 1:
                sol = -b if (a.is_constant() and float(a) == 1.0) else -b / a
            else:
                sol = ca.solve(a, -b)
            for k, j in enumerate(cols):
                solution[j] = sol[k]
            for i in range(n):
                res[i] = ca.substitute(res[i], wc, sol)
            blocks.remove((rows, cols))
            break
        else:
            raise ModelicaError("the equations could not be ordered (structurally singular system)")
    return ca.vertcat(*solution)


def _var(entry: dict, causality: str, start: Optional[float] = None) -> Var:
    return Var(entry["name"], causality, entry.get("description"), entry.get("unit"), start)


def _top_level_output(entry: dict) -> bool:
    # sub-component outputs (pi_l.M) are outputs of the block, not of the FMU
    return entry.get("causality") == "output" and "." not in entry["name"]


def lower(path: str | Path, model: str) -> ExplicitModel:
    """Parse, flatten and solve ``model`` from the Modelica file ``path``."""
    try:
        import rumoca
    except ImportError:
        raise ModelicaError("rumoca is not installed: pip install -e '.[fmu]' (rumoca==0.9.13)") from None

    path = Path(path)
    try:
        m = rumoca.load(str(path), model=model)
        dae = m.to_casadi("dae", mode="sx")
        meta = m.to_dict("dae")
    except rumoca.RumocaError as err:  # ParseError, CompileError, ...
        diags = "; ".join(f"{d.file}:{d.line}: {d.message}" for d in getattr(err, "diagnostics", []))
        raise ModelicaError(f"{path}: {model}: {diags or err}") from None
    unsupported = [k for k in ("z", "m", "f_z", "f_m", "relation", "event_actions",
                               "scheduled_time_events", "functions") if meta.get(k)]
    if unsupported:
        raise ModelicaError(f"{path}: {model} uses {', '.join(unsupported)} (events, discrete "
                            "variables or functions): not supported by this FMU generator")

    # -- parameters: independent (literal binding) or calculated (refers to others) ---------
    p_sym = [dae.p[k] for k in range(dae.p.numel())]
    p_names = list(dae.parameter_names)
    if p_names != list(meta["p"]):
        raise ModelicaError(f"{path}: parameter order of rumoca's CasADi export and metadata differ")
    env: dict[str, Any] = {}
    for name, c in meta.get("constants", {}).items():
        value = _literal(c.get("start"))
        if value is None:
            raise ModelicaError(f"{path}: constant {name} has no literal value")
        env[name] = value
    env.update(zip(p_names, p_sym))
    calc_expr: dict[str, Any] = {}
    parameters: list[Var] = []
    for name, sym in zip(p_names, p_sym):
        entry = meta["p"][name]
        value = _literal(entry.get("start"))
        if value is not None and entry.get("causality") != "calculatedParameter":
            parameters.append(_var(entry, "parameter", value))
        elif entry.get("start") is None:
            raise ModelicaError(f"{path}: parameter {name} has no value")
        else:
            calc_expr[name] = _expr(entry["start"], env, f"{path}: parameter {name}")
            parameters.append(_var(entry, "calculatedParameter"))
    # calculated parameters may refer to calculated ones: substitute to a fixed point
    p_vec = ca.vertcat(*p_sym) if p_sym else ca.SX(0, 1)
    calc_names = [n for n in p_names if n in calc_expr]
    calc_syms = ca.vertcat(*(env[n] for n in calc_names)) if calc_names else ca.SX(0, 1)
    calc_vals = ca.vertcat(*(calc_expr[n] for n in calc_names)) if calc_names else ca.SX(0, 1)
    for _ in range(len(calc_names) + 1):
        if not calc_names or not ca.depends_on(calc_vals, calc_syms):
            break
        calc_vals = ca.substitute(calc_vals, calc_syms, calc_vals)
    else:
        raise ModelicaError(f"{path}: calculated parameters depend on each other in a cycle")
    full = [calc_vals[calc_names.index(n)] if n in calc_expr else s for n, s in zip(p_names, p_sym)]
    calc = ca.Function("calc", [p_vec], [ca.vertcat(*full) if full else ca.SX(0, 1)], ["p"], ["p_full"])

    # -- states and their initial values -------------------------------------------------------
    x_names = list(dae.state_names)
    init_rhs = {}
    for eq in meta.get("initial_equations", []):
        lhs = (eq.get("lhs") or {}).get("name")
        if lhs not in x_names:
            raise ModelicaError(f"{path}: initial equation {eq.get('origin', '')!r} is not of the form "
                                "state = expression: not supported")
        init_rhs[lhs] = eq["rhs"]
    states, x0 = [], []
    for name in x_names:
        entry = meta["x"][name]
        node = init_rhs.get(name, entry.get("start"))
        x0.append(_expr(node, env, f"{path}: start of {name}") if node is not None else 0.0)
        states.append(_var(entry, "output" if _top_level_output(entry) else "local"))
    start = ca.Function("start", [p_vec], [ca.vertcat(*x0)], ["p"], ["x0"])

    # -- inputs ---------------------------------------------------------------------------------
    inputs = []
    for name in dae.input_names:
        entry = meta["u"][name]
        value = _literal(entry.get("start")) if entry.get("start") is not None else 0.0
        if value is None:
            raise ModelicaError(f"{path}: input {name} needs a literal start value")
        inputs.append(_var(entry, "input", value))

    # -- algebraic variables ---------------------------------------------------------------------
    algebraics = []
    for name in dae.algebraic_names:
        entry = meta["y"].get(name) or meta["w"].get(name)
        if entry is None:
            raise ModelicaError(f"{path}: no metadata for algebraic variable {name}")
        algebraics.append(_var(entry, "output" if _top_level_output(entry) else "local"))

    # -- solve f(x, ẋ, z, u, p, t) = 0 for (ẋ, z) ---------------------------------------------------
    nx, nz = dae.x.numel(), dae.z.numel()
    t = ca.SX.sym("t")
    residuals = ca.substitute(dae.f_x, dae.dae["t"], t) if "t" in dae.dae else dae.f_x
    w = ca.vertcat(dae.xdot, dae.z)
    try:
        sol = causalise(residuals, w, [f"der({x})" for x in x_names] + list(dae.algebraic_names))
    except ModelicaError as err:
        raise ModelicaError(f"{path}: {model}: {err}") from None
    u = dae.u if dae.u.numel() else ca.SX(0, 1)
    xdot, z = sol[:nx], sol[nx:] if nz else ca.SX(0, 1)
    ode = ca.Function("ode", [t, dae.x, u, p_vec], [xdot], ["t", "x", "u", "p"], ["xdot"])
    alg = ca.Function("alg", [t, dae.x, u, p_vec], [z], ["t", "x", "u", "p"], ["z"])

    for v in parameters + inputs:
        if v.start is not None and not math.isfinite(v.start):
            raise ModelicaError(f"{path}: {v.name} has a non-finite start value")
    text = "|".join([model, str(xdot), str(z), str(calc_vals), str(ca.vertcat(*x0)),
                     repr(states), repr(algebraics), repr(inputs), repr(parameters)])
    return ExplicitModel(
        name=model,
        description=meta.get("metadata", {}).get("model_description") or model,
        states=states, algebraics=algebraics, inputs=inputs, parameters=parameters,
        calc=calc, start=start, ode=ode, alg=alg,
        digest=hashlib.sha256(text.encode()).hexdigest(),
    )
