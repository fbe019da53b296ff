"""Explicit ODE -> Co-Simulation FMU (FMI 2.0 or 3.0): generated C, XML, gcc, zip.

The equations come from :func:`fmus.modelica.lower` as CasADi functions;
CasADi generates their C (``model_gen.c``, with the sizes, defaults and the
value-reference table). The static C in ``fmus/templates/`` does the rest: one
model-agnostic core (``fmu_core.h``: variable access, modes, the embedded
Dormand–Prince 5(4) integrator with error control) and one thin glue file per FMI
version. Value references are the same in both versions:

    0 time | inputs | states | algebraic variables | parameters |
    solver.rtol, solver.atol, solver.max_steps (parameters) | solver.steps, solver.rejected (counters)
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import casadi as ca

from dmpc.errors import BuildError
from fmus.modelica import ExplicitModel

#: fmus/templates: the static C of every generated FMU (package data)
TEMPLATES = Path(__file__).resolve().parent / "templates"

#: defaults of the integrator parameters (the issue asks for rtol <= 1e-8). Measured on a 200 s
#: run of DiffDriveRobot under random inputs held for 0.25 s, against solve_ivp at rtol 1e-13:
#: rtol 1e-8 -> 2e-11 m position error, 56 steps per doStep; 1e-9 -> 4e-12 m, 78 steps;
#: 1e-10 -> 8e-13 m, 108 steps (atol 1e-10). The unicycle needs one step per doStep at any of them.
RTOL_DEFAULT = 1e-9
ATOL_DEFAULT = 1e-10
MAX_STEPS_DEFAULT = 100_000


class FmuBuildError(BuildError):
    """Generating, compiling or packaging an FMU failed; the message says which step and why."""


@dataclass(frozen=True)
class FmuVar:
    """One entry of ModelVariables, in value-reference order."""

    name: str
    kind: str  # K_TIME, K_STATE, ... of fmu_defs.h
    index: int
    causality: str
    variability: str
    type: str  # "Real" or "Integer"
    initial: Optional[str] = None
    start: Optional[float] = None
    description: Optional[str] = None
    unit: Optional[str] = None
    min: Optional[float] = None


def variables(m: ExplicitModel, rtol: float = RTOL_DEFAULT) -> list[FmuVar]:
    """The FMU's variables; the position in the list is the value reference."""
    out = [FmuVar("time", "K_TIME", 0, "independent", "continuous", "Real",
                  description="simulation time", unit="s")]
    out += [FmuVar(v.name, "K_INPUT", i, "input", "continuous", "Real", start=v.start,
                   description=v.description, unit=v.unit) for i, v in enumerate(m.inputs)]
    out += [FmuVar(v.name, "K_STATE", i, v.causality, "continuous", "Real", initial="calculated",
                   description=v.description, unit=v.unit) for i, v in enumerate(m.states)]
    out += [FmuVar(v.name, "K_ALG", i, v.causality, "continuous", "Real", initial="calculated",
                   description=v.description, unit=v.unit) for i, v in enumerate(m.algebraics)]
    for i, v in enumerate(m.parameters):
        if v.causality == "parameter":
            out.append(FmuVar(v.name, "K_PARAM", i, "parameter", "fixed", "Real", initial="exact",
                              start=v.start, description=v.description, unit=v.unit))
        else:
            out.append(FmuVar(v.name, "K_PARAM", i, "calculatedParameter", "fixed", "Real",
                              initial="calculated", description=v.description, unit=v.unit))
    out += [
        FmuVar("solver.rtol", "K_RTOL", 0, "parameter", "fixed", "Real", initial="exact", start=rtol,
               description="relative tolerance of the Dormand-Prince 5(4) integrator in doStep"),
        FmuVar("solver.atol", "K_ATOL", 0, "parameter", "fixed", "Real", initial="exact", start=ATOL_DEFAULT,
               description="absolute tolerance of the integrator"),
        FmuVar("solver.max_steps", "K_MAXSTEPS", 0, "parameter", "fixed", "Integer", initial="exact",
               start=MAX_STEPS_DEFAULT, min=1, description="bound on integrator steps per doStep"),
        FmuVar("solver.steps", "K_NSTEPS", 0, "local", "discrete", "Integer", initial="calculated",
               description="accepted integrator steps since initialization"),
        FmuVar("solver.rejected", "K_NREJECTED", 0, "local", "discrete", "Integer", initial="calculated",
               description="rejected integrator steps since initialization"),
    ]
    names = [v.name for v in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise FmuBuildError(f"{m.name}: variable names clash with the FMU's own: {', '.join(dup)}")
    return out


def _c_num(x: float) -> str:
    return repr(float(x))


def _c_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_array(ctype: str, name: str, values: list[str]) -> str:
    return f"static const {ctype} {name}[ARR({len(values)})] = {{{', '.join(values) or '0'}}};"


def _adapter(name: str, f: ca.Function, params: str, args: list[str], res: str) -> str:
    """A flat-pointer wrapper around CasADi's (arg, res, iw, w, mem) calling convention."""
    lines = [f"static int {name}({params}) {{",
             f"    const casadi_real *arg[{max(f.sz_arg(), 1)}];",
             f"    casadi_real *res[{max(f.sz_res(), 1)}];",
             f"    casadi_int iw[{max(f.sz_iw(), 1)}];",
             f"    casadi_real w[{max(f.sz_w(), 1)}];"]
    lines += [f"    arg[{k}] = {a};" for k, a in enumerate(args)]
    lines += [f"    res[0] = {res};", f"    return {f.name()}(arg, res, iw, w, 0);", "}"]
    return "\n".join(lines)


def _dense(prefix: str, f: ca.Function) -> ca.Function:
    """``f`` renamed ``prefix_name`` with dense outputs: the C writes every entry, zeros included."""
    sx = f.sx_in()
    return ca.Function(f"{prefix}_{f.name()}", sx, [ca.densify(e) for e in f.call(sx)],
                       f.name_in(), f.name_out())


def token(m: ExplicitModel) -> str:
    """The GUID (FMI 2.0) / instantiationToken (FMI 3.0): a digest of equations and variables."""
    return "{" + str(uuid.UUID(m.digest[:32])) + "}"


def model_source(m: ExplicitModel, rtol: float = RTOL_DEFAULT) -> str:
    """model_gen.c: sizes, defaults, the value-reference table and the CasADi-generated functions."""
    funcs = {k: _dense(m.name, getattr(m, k)) for k in ("calc", "start", "ode", "alg")}
    gen = ca.CodeGenerator(f"{m.name}_gen.c", {"with_header": False, "casadi_real": "double",
                                                "casadi_int": "long long int"})
    for f in funcs.values():
        gen.add(f)
    vs = variables(m, rtol)
    p_default = [_c_num(v.start) if v.causality == "parameter" else "0.0" for v in m.parameters]
    p_calc = ["1" if v.causality == "calculatedParameter" else "0" for v in m.parameters]
    parts = [
        f"/* generated by fmus.codegen from the Modelica model {m.name}: do not edit */",
        f"#define MODEL_IDENTIFIER_STR {_c_str(m.name)}",
        f"#define MODEL_TOKEN {_c_str(token(m))}",
        f"#define NX {len(m.states)}",
        f"#define NU {len(m.inputs)}",
        f"#define NP {len(m.parameters)}",
        f"#define NZ {len(m.algebraics)}",
        f"#define NVR {len(vs)}",
        f"#define RTOL_DEFAULT {_c_num(rtol)}",
        f"#define ATOL_DEFAULT {_c_num(ATOL_DEFAULT)}",
        f"#define MAX_STEPS_DEFAULT {MAX_STEPS_DEFAULT}",
        _c_array("double", "P_DEFAULT", p_default),
        _c_array("unsigned char", "P_IS_CALC", p_calc),
        _c_array("double", "U_DEFAULT", [_c_num(v.start or 0.0) for v in m.inputs]),
        "static const VarInfo VARS[NVR] = {\n" + ",\n".join(
            f"    {{{v.kind}, {v.index}, {_c_str(v.name)}}}" for v in vs) + "\n};",
        gen.dump(),
        _adapter("mdl_calc", funcs["calc"], "const double *p, double *out", ["p"], "out"),
        _adapter("mdl_start", funcs["start"], "const double *p, double *x0", ["p"], "x0"),
        _adapter("mdl_ode", funcs["ode"],
                 "double t, const double *x, const double *u, const double *p, double *xdot",
                 ["&t", "x", "u", "p"], "xdot"),
        _adapter("mdl_alg", funcs["alg"],
                 "double t, const double *x, const double *u, const double *p, double *z",
                 ["&t", "x", "u", "p"], "z"),
    ]
    return "\n\n".join(parts) + "\n"


# -- modelDescription.xml ---------------------------------------------------------------------------

def model_description(m: ExplicitModel, fmi: int, rtol: float = RTOL_DEFAULT, tool: str = "") -> str:
    """The modelDescription.xml of ``m`` for FMI ``fmi`` (2 or 3)."""
    if fmi not in (2, 3):
        raise FmuBuildError(f"FMI version {fmi}: only 2 and 3 are generated")
    vs = variables(m, rtol)
    root = ET.Element("fmiModelDescription")
    root.set("fmiVersion", "2.0" if fmi == 2 else "3.0")
    root.set("modelName", m.name)
    root.set("guid" if fmi == 2 else "instantiationToken", token(m))
    root.set("description", m.description)
    root.set("generationTool", tool or "dmpc-cosim fmus.codegen (rumoca + CasADi)")
    root.set("variableNamingConvention", "structured")
    if fmi == 2:
        root.set("numberOfEventIndicators", "0")
    cs = ET.SubElement(root, "CoSimulation", modelIdentifier=m.name,
                       canHandleVariableCommunicationStepSize="true")
    if fmi == 3:
        cs.set("hasEventMode", "false")
    units = sorted({v.unit for v in vs if v.unit})
    if units:
        ud = ET.SubElement(root, "UnitDefinitions")
        for u in units:
            ET.SubElement(ud, "Unit", name=u)
    cats = ET.SubElement(root, "LogCategories")
    for name, text in (("logStatusError", "errors"), ("logAll", "everything, when debug logging is on")):
        ET.SubElement(cats, "Category", name=name, description=text)
    ET.SubElement(root, "DefaultExperiment", startTime="0", stepSize="0.25")
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(vs):
        attrs = {"name": v.name, "valueReference": str(vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.initial and not (v.causality == "parameter"):  # parameters: initial="exact" is the default
            attrs["initial"] = v.initial
        typed = {}
        if v.unit and v.type == "Real":
            typed["unit"] = v.unit
        if v.min is not None:
            typed["min"] = str(int(v.min)) if v.type == "Integer" else repr(float(v.min))
        if v.start is not None:
            typed["start"] = str(int(v.start)) if v.type == "Integer" else repr(float(v.start))
        if fmi == 2:
            sv = ET.SubElement(mv, "ScalarVariable", attrs)
            ET.SubElement(sv, v.type, typed)
        else:
            ET.SubElement(mv, "Float64" if v.type == "Real" else "Int32", {**attrs, **typed})
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [vr for vr, v in enumerate(vs) if v.causality == "output"]
    initial = [vr for vr, v in enumerate(vs)
               if (v.causality == "output" and v.initial == "calculated") or v.causality == "calculatedParameter"]
    if fmi == 2:  # indices are 1-based positions in ModelVariables (= vr + 1 here)
        if outputs:
            el = ET.SubElement(ms, "Outputs")
            for vr in outputs:
                ET.SubElement(el, "Unknown", index=str(vr + 1))
        if initial:
            el = ET.SubElement(ms, "InitialUnknowns")
            for vr in initial:
                ET.SubElement(el, "Unknown", index=str(vr + 1))
    else:
        for vr in outputs:
            ET.SubElement(ms, "Output", valueReference=str(vr))
        for vr in initial:
            ET.SubElement(ms, "InitialUnknown", valueReference=str(vr))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# -- compile and package -----------------------------------------------------------------------------

def _fmpy_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def compile_library(source_dir: Path, fmi: int, out: Path, cc: str = "gcc") -> None:
    """gcc the glue of FMI ``fmi`` with ``source_dir/model_gen.c`` into the shared library ``out``."""
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall", "-Wno-unused-function",
           "-Wno-unused-variable", "-Wno-unused-but-set-variable",
           f"-I{source_dir}", f"-I{TEMPLATES}", f"-I{_fmpy_headers()}",
           str(TEMPLATES / f"fmi{fmi}.c"), "-o", str(out), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except FileNotFoundError:
        raise FmuBuildError(f"C compiler {cc!r} not found: install gcc") from None
    if proc.returncode != 0:
        raise FmuBuildError(f"compiling {out.name} failed:\n{proc.stderr.strip()}")


def build_fmu(m: ExplicitModel, fmi: int, out: Path, rtol: float = RTOL_DEFAULT, tool: str = "") -> Path:
    """Write the FMU of ``m`` for FMI ``fmi`` to ``out`` (atomically); returns ``out``."""
    import fmpy

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"fmugen-{m.name}-") as tmp:
        tmp = Path(tmp)
        (tmp / "model_gen.c").write_text(model_source(m, rtol))
        platform = fmpy.platform if fmi == 2 else fmpy.platform_tuple
        lib = tmp / "fmu" / "binaries" / platform / (m.name + fmpy.sharedLibraryExtension)
        compile_library(tmp, fmi, lib)
        (tmp / "fmu" / "modelDescription.xml").write_text(model_description(m, fmi, rtol, tool))
        part = out.with_name(out.name + ".partial")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted((tmp / "fmu").rglob("*")):
                if f.is_file():
                    zf.write(f, f.relative_to(tmp / "fmu").as_posix())
        shutil.move(str(part), str(out))
    return out
