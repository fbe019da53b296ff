"""The co-simulation master: N instances of one plant FMU stepped with zero-order-hold inputs.

Per step k every instance gets its robot's (v, ω) as inputs, which the FMU holds
over [kδt, (k+1)δt] (its doStep integrates with error control), and the master
reads the pose outputs. The communication point is computed as k·δt, never
accumulated. FMI 2.0 and FMI 3.0 Co-Simulation FMUs are supported.

Two kinds of failure, two exception types:

- the FMU does not fit the scenario (file, FMI version, Co-Simulation support,
  platform binary, mapped variables and their causality): :class:`FmuMismatchError`,
  a :class:`cosim.config.ConfigError`, raised on load with one message listing every
  problem, so the CLI exits 2;
- an FMU call fails while running: :class:`FmuCallError`, a
  :class:`cosim.plants.base.PlantError`, raised by the one chokepoint every call goes
  through (:meth:`FmuPlant._call`) with the function, status, instance and the FMU's
  last log messages. The engines catch PlantError, keep the data recorded so far and
  mark the run incomplete.

All instances are created in the constructor, from the calling thread: fmpy changes
the working directory while it loads a shared library.
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import shutil
import zipfile
from collections import deque
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2CallbackLoggerTYPE

from cosim.plants.base import PlantError
from cosim.plants.settings import FmuPlantSettings
from dmpc.errors import ConfigError

log = logging.getLogger(__name__)

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_REAL = ("Real", "Float64")
_SETTABLE_TYPES = {"Real": float, "Float64": float, "Integer": int, "Int32": int, "Boolean": bool}


class FmuMismatchError(ConfigError):
    """The plant FMU cannot serve the scenario's plant section; the message names every problem."""


class FmuCallError(PlantError):
    """An FMU function returned Error/Fatal (or an unknown status) while the plant was running."""

    def __init__(self, function: str, status: int, instance: str, t: Optional[float], messages: list[str]):
        label = _STATUS[status] if 0 <= status < len(_STATUS) else "illegal status"
        where = f" at t={t:.6g} s" if t is not None else ""
        detail = f": {' | '.join(messages)}" if messages else ""
        super().__init__(f"{function} returned {label} ({status}) for {instance}{where}{detail}")
        self.function, self.status, self.instance, self.t = function, status, instance, t


# -- loading and checking ------------------------------------------------------------------------

def _platform_binary(md) -> str:
    import fmpy

    ident = md.coSimulation.modelIdentifier
    plat = fmpy.platform if md.fmiVersion.startswith("2") else fmpy.platform_tuple
    return f"binaries/{plat}/{ident}{fmpy.sharedLibraryExtension}"


def read_description(s: FmuPlantSettings):
    """The FMU's model description; FmuMismatchError when the file is missing or unreadable."""
    from fmpy import read_model_description

    path = Path(s.fmu)
    if not path.is_file():
        raise FmuMismatchError(f"plant.fmu: {s.fmu!r} not found; the shipped FMUs are built by `make fmus` "
                               "(or `dmpc fmu build`)")
    try:
        return read_model_description(str(path), validate=False)
    except Exception as err:  # zipfile, lxml and fmpy raise many kinds
        raise FmuMismatchError(f"plant.fmu: {path} is not a readable FMU: {err}") from None


def fit_problems(md, s: FmuPlantSettings, path: Optional[Path] = None) -> list[str]:
    """Everything that keeps the FMU described by ``md`` from serving plant section ``s``."""
    problems: list[str] = []
    if md.fmiVersion not in ("2.0", "3.0"):
        return [f"FMI version {md.fmiVersion}: the master supports FMI 2.0 and 3.0 Co-Simulation"]
    if md.coSimulation is None:
        return ["the FMU has no Co-Simulation interface (Model Exchange only)"]
    if path is not None:
        try:
            with zipfile.ZipFile(path) as zf:
                names = set(zf.namelist())
        except (OSError, zipfile.BadZipFile) as err:
            return [f"cannot open the archive: {err}"]
        if _platform_binary(md) not in names:
            problems.append(f"no binary for this platform ({_platform_binary(md)} is missing)")
    byname = {v.name: v for v in md.modelVariables}

    def names_of(causality: str) -> str:
        found = [v.name for v in md.modelVariables if v.causality == causality]
        return ", ".join(found[:12]) + (", ..." if len(found) > 12 else "") if found else "none"

    def check(field: str, name: str, causality: str, types: tuple[str, ...]) -> None:
        v = byname.get(name)
        if v is None:
            problems.append(f"{field}: no variable {name!r} in the FMU (its {causality}s: {names_of(causality)})")
        elif v.causality != causality:
            problems.append(f"{field}: {name!r} is a {v.causality}, not an {causality}"
                            if causality[0] in "aeiou" else
                            f"{field}: {name!r} is a {v.causality}, not a {causality}")
        elif v.type not in types:
            problems.append(f"{field}: {name!r} has type {v.type}, expected {'/'.join(types)}")

    for group, causality in (("inputs", "input"), ("outputs", "output"), ("initial_pose", "parameter")):
        mapping = getattr(s, group).model_dump()
        for key, name in mapping.items():
            check(f"plant.{group}.{key}", name, causality, _REAL)
        seen = [n for n in mapping.values()]
        for dup in sorted({n for n in seen if seen.count(n) > 1}):
            problems.append(f"plant.{group}: variable {dup!r} is mapped more than once")
    for name, value in s.parameters.items():
        check(f"plant.parameters.{name}", name, "parameter", tuple(_SETTABLE_TYPES))
        v = byname.get(name)
        if v is not None and v.causality == "parameter" and v.type in _SETTABLE_TYPES:
            want = _SETTABLE_TYPES[v.type]
            ok = isinstance(value, bool) if want is bool else (
                isinstance(value, int) and not isinstance(value, bool) if want is int
                else isinstance(value, (int, float)) and not isinstance(value, bool))
            if not ok:
                problems.append(f"plant.parameters.{name}: {value!r} does not fit its type {v.type}")
    clash = set(s.parameters) & set(s.initial_pose.model_dump().values())
    for name in sorted(clash):
        problems.append(f"plant.parameters.{name}: already set by plant.initial_pose")
    return problems


@dataclass(frozen=True)
class Resolved:
    """The checked FMU: its description and the value references of the plant interface."""

    path: Path
    md: Any
    fmi: int
    inputs: tuple[int, int]
    outputs: tuple[int, int, int]
    pose: tuple[int, int, int]
    parameters: tuple[tuple[int, str, Any], ...]  # (vr, FMI type, value)


def resolve(s: FmuPlantSettings) -> Resolved:
    """Check the FMU against ``s``; FmuMismatchError with one message naming every problem."""
    md = read_description(s)
    path = Path(s.fmu)
    problems = fit_problems(md, s, path)
    if problems:
        raise FmuMismatchError(f"plant: FMU {path} does not fit the plant interface: " + "; ".join(problems))
    vr = {v.name: v for v in md.modelVariables}
    return Resolved(
        path=path, md=md, fmi=int(md.fmiVersion[0]),
        inputs=(vr[s.inputs.v].valueReference, vr[s.inputs.omega].valueReference),
        outputs=tuple(vr[n].valueReference for n in (s.outputs.x, s.outputs.y, s.outputs.theta)),
        pose=tuple(vr[n].valueReference for n in (s.initial_pose.x, s.initial_pose.y, s.initial_pose.theta)),
        parameters=tuple((vr[n].valueReference, vr[n].type, val) for n, val in s.parameters.items()),
    )


# -- the master ----------------------------------------------------------------------------------

def _fmi2_log(env, instance_name, status, category, message) -> None:
    sink = _FMI2_SINKS.get(env or 0)
    text = message.decode("utf-8", "replace") if message else ""
    if sink is not None:
        sink.append(text)


_FMI2_SINKS: dict[int, deque] = {}  # componentEnvironment -> that instance's last messages
_SINK_IDS = itertools.count(1)
_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_fmi2_log)  # module-level: it must outlive every instance

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
_UINT_P = ctypes.POINTER(ctypes.c_uint)


@dataclass
class _Instance:
    """One FMU instance and the prepared hot-path calls (name, callable)."""

    name: str
    fmu: Any  # fmpy FMU2Slave / FMU3Slave
    messages: deque
    callbacks: Any = None  # kept alive: the FMU holds pointers into it
    sink: int = 0  # FMI 2.0: componentEnvironment routing its log messages to ``messages``
    keep: tuple = ()  # ctypes out-arguments of the hot path, kept alive
    set_inputs: Optional[tuple[str, Callable]] = None
    do_step: Optional[tuple[str, Callable]] = None
    get_outputs: Optional[tuple[str, Callable]] = None
    initialized: bool = False
    alive: bool = False


class FmuPlant:
    """N instances of one Co-Simulation FMU, one per robot (the :class:`Plant` protocol)."""

    def __init__(self, settings: FmuPlantSettings, initial: np.ndarray, dt: float):
        import fmpy

        self.settings = settings
        self.initial = np.array(initial, dtype=float)
        self.n, self.dt = len(self.initial), float(dt)
        self.r = resolve(settings)
        # input/output buffers: one row per robot, handed to the FMU by pointer
        self._u = np.zeros((self.n, 2))
        self._z = np.zeros((self.n, 3))
        self._in_vr = (ctypes.c_uint * 2)(*self.r.inputs)
        self._out_vr = (ctypes.c_uint * 3)(*self.r.outputs)
        self._t: Optional[float] = None
        self._unzipped = Path(fmpy.extract(str(self.r.path)))
        self._instances: list[_Instance] = []
        try:
            for i in range(self.n):
                self._instances.append(self._instantiate(i))
        except FmuCallError as err:  # an FMU that cannot be instantiated is an invalid input
            self.close()
            raise FmuMismatchError(f"plant.fmu: {self.r.path} cannot be instantiated: {err}") from None
        except BaseException:
            self.close()
            raise

    # -- the chokepoint ------------------------------------------------------------------------------
    def _call(self, inst: _Instance, function: str, fn: Callable, *args):
        """Call an FMU function; status Error/Fatal (raised by fmpy or returned) -> FmuCallError."""
        try:
            status = fn(*args)
        except FMICallException as err:
            status = err.status
        except Exception as err:  # instantiation failures and ctypes errors come as plain exceptions
            raise FmuCallError(function, 3, inst.name, self._t, [*inst.messages, str(err)]) from None
        if status:  # None (fmpy's wrappers) and 0 are OK
            if status == 1:
                log.warning("%s: %s returned Warning: %s", inst.name, function, " | ".join(inst.messages))
            else:
                raise FmuCallError(function, int(status), inst.name, self._t, list(inst.messages))
        return status

    # -- instances -----------------------------------------------------------------------------------
    def _instantiate(self, i: int) -> _Instance:
        from fmpy import calloc, free

        md, name = self.r.md, f"robot{i}"
        kwargs = dict(guid=md.guid, unzipDirectory=str(self._unzipped),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        messages: deque = deque(maxlen=4)
        if self.r.fmi == 2:
            from fmpy.fmi2 import (
                FMU2Slave,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
            )
            from fmpy.logging import addLoggerProxy

            fmu = FMU2Slave(**kwargs)
            inst = _Instance(name, fmu, messages)
            sink = next(_SINK_IDS)
            _FMI2_SINKS[sink] = messages
            cb = fmi2CallbackFunctions()
            cb.logger = _FMI2_LOGGER
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            cb.componentEnvironment = sink  # routes the FMU's messages back to this instance
            # fmpy's native proxy formats the printf-style messages; it keeps ONE logger for the
            # whole process, hence one module-level logger routing by componentEnvironment
            addLoggerProxy(ctypes.byref(cb))
            inst.callbacks, inst.sink = cb, sink
            call = ("fmi2Instantiate", partial(fmu.instantiate, False, cb, False))
        else:
            from fmpy.fmi3 import FMU3Slave

            fmu = FMU3Slave(**kwargs)
            inst = _Instance(name, fmu, messages)

            def fmi3_logger(env, status, category, message):
                messages.append(message.decode("utf-8", "replace") if message else "")

            inst.callbacks = fmi3_logger
            call = ("fmi3InstantiateCoSimulation", partial(fmu.instantiate, logMessage=fmi3_logger))
        try:
            self._call(inst, *call)
        except FmuCallError:
            _FMI2_SINKS.pop(inst.sink, None)
            fmu.freeLibrary()
            raise
        inst.alive = True
        self._prepare(inst, i)
        return inst

    def _prepare(self, inst: _Instance, i: int) -> None:
        """Bind the three calls of every step to robot ``i``'s rows of the buffers."""
        dll, comp = inst.fmu.dll, inst.fmu.component
        u = self._u[i].ctypes.data_as(_DOUBLE_P)
        z = self._z[i].ctypes.data_as(_DOUBLE_P)
        vr_in = ctypes.cast(self._in_vr, _UINT_P)
        vr_out = ctypes.cast(self._out_vr, _UINT_P)
        if self.r.fmi == 2:
            f_set, f_step, f_get = dll.fmi2SetReal, dll.fmi2DoStep, dll.fmi2GetReal
            for f in (f_set, f_get):
                f.argtypes, f.restype = [ctypes.c_void_p, _UINT_P, ctypes.c_size_t, _DOUBLE_P], ctypes.c_int
            f_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
            f_step.restype = ctypes.c_int
            inst.set_inputs = ("fmi2SetReal", partial(f_set, comp, vr_in, 2, u))
            inst.do_step = ("fmi2DoStep", lambda t: f_step(comp, t, self.dt, 1))
            inst.get_outputs = ("fmi2GetReal", partial(f_get, comp, vr_out, 3, z))
        else:
            f_set, f_step, f_get = dll.fmi3SetFloat64, dll.fmi3DoStep, dll.fmi3GetFloat64
            for f in (f_set, f_get):
                f.argtypes = [ctypes.c_void_p, _UINT_P, ctypes.c_size_t, _DOUBLE_P, ctypes.c_size_t]
                f.restype = ctypes.c_int
            flags = [ctypes.c_bool() for _ in range(3)]
            last = ctypes.c_double()
            bool_p = ctypes.POINTER(ctypes.c_bool)
            f_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                               bool_p, bool_p, bool_p, _DOUBLE_P]
            f_step.restype = ctypes.c_int
            refs = [ctypes.pointer(f) for f in flags] + [ctypes.pointer(last)]
            inst.keep = (flags, last, refs)
            inst.set_inputs = ("fmi3SetFloat64", partial(f_set, comp, vr_in, 2, u, 2))
            inst.do_step = ("fmi3DoStep", lambda t: f_step(comp, t, self.dt, True, *refs))
            inst.get_outputs = ("fmi3GetFloat64", partial(f_get, comp, vr_out, 3, z, 3))

    def _set_start(self, inst: _Instance, vr: int, type_: str, value: Any) -> None:
        fmu = inst.fmu
        if type_ in _REAL:
            name, fn = ("fmi2SetReal", fmu.setReal) if self.r.fmi == 2 else ("fmi3SetFloat64", fmu.setFloat64)
            self._call(inst, name, fn, [vr], [float(value)])
        elif type_ in ("Integer", "Int32"):
            name, fn = ("fmi2SetInteger", fmu.setInteger) if self.r.fmi == 2 else ("fmi3SetInt32", fmu.setInt32)
            self._call(inst, name, fn, [vr], [int(value)])
        else:
            name = "fmi2SetBoolean" if self.r.fmi == 2 else "fmi3SetBoolean"
            self._call(inst, name, fmu.setBoolean, [vr], [bool(value)])

    # -- the Plant protocol ----------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """(Re-)initialise every instance at its robot's initial pose; return z(0)."""
        self._t = 0.0
        v = "fmi2" if self.r.fmi == 2 else "fmi3"
        for i, inst in enumerate(self._instances):
            fmu = inst.fmu
            if inst.initialized:
                self._call(inst, f"{v}Reset", fmu.reset)
            if self.r.fmi == 2:
                self._call(inst, "fmi2SetupExperiment", fmu.setupExperiment, None, 0.0)
            for vr, value in zip(self.r.pose, self.initial[i]):
                self._set_start(inst, vr, "Real", value)
            for vr, type_, value in self.r.parameters:
                self._set_start(inst, vr, type_, value)
            if self.r.fmi == 2:
                self._call(inst, "fmi2EnterInitializationMode", fmu.enterInitializationMode)
            else:
                self._call(inst, "fmi3EnterInitializationMode", fmu.enterInitializationMode, None, 0.0)
            self._call(inst, f"{v}ExitInitializationMode", fmu.exitInitializationMode)
            inst.initialized = True
            self._call(inst, *inst.get_outputs)
        return self._z.copy()

    def step(self, k: int, inputs: np.ndarray) -> np.ndarray:
        """Hold inputs (N, 2) over [kδt, (k+1)δt] in every instance; return the poses at k+1."""
        t = k * self.dt  # the communication point, never an accumulated sum
        self._t = t
        self._u[:] = inputs
        call = self._call
        for inst in self._instances:
            call(inst, *inst.set_inputs)
            name, fn = inst.do_step
            call(inst, name, fn, t)
            call(inst, *inst.get_outputs)
        self._t = t + self.dt
        return self._z.copy()

    def values(self, name: str) -> np.ndarray:
        """Current value of FMU variable ``name`` (Real or Integer) in every instance, e.g.
        ``solver.steps`` or ``omega_l``; for diagnostics, not the hot path."""
        v = next((v for v in self.r.md.modelVariables if v.name == name), None)
        if v is None or v.type not in (*_REAL, "Integer", "Int32"):
            raise KeyError(f"{self.r.path.name} has no Real/Integer variable {name!r}")
        real = v.type in _REAL
        out = []
        for inst in self._instances:
            fmu = inst.fmu
            if self.r.fmi == 2:
                fname, fn = ("fmi2GetReal", fmu.getReal) if real else ("fmi2GetInteger", fmu.getInteger)
            else:
                fname, fn = ("fmi3GetFloat64", fmu.getFloat64) if real else ("fmi3GetInt32", fmu.getInt32)
            box: list = []
            self._call(inst, fname, lambda: box.extend(fn([v.valueReference])))
            out.append(box[0])
        return np.array(out)

    def close(self) -> None:
        """Terminate and free every instance, remove the extracted FMU; safe to call twice."""
        for inst in self._instances:
            if not inst.alive:
                continue
            inst.alive = False
            try:
                if inst.initialized:
                    inst.fmu.terminate()
            except Exception as err:  # a failed FMU may refuse; free it anyway
                log.debug("%s: terminate failed: %s", inst.name, err)
            try:
                inst.fmu.freeInstance()
            except Exception as err:
                log.warning("%s: freeInstance failed: %s", inst.name, err)
            _FMI2_SINKS.pop(inst.sink, None)
        self._instances.clear()
        if getattr(self, "_unzipped", None) is not None:
            shutil.rmtree(self._unzipped, ignore_errors=True)
            self._unzipped = None

    def __enter__(self) -> "FmuPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
