"""The FMI 2.0 Co-Simulation adapter: the master's verbs on fmpy's FMU2Slave.

A doStep that returns fmi2Discard did not complete its step: the adapter asks
``fmi2GetBooleanStatus(fmi2Terminated)`` and ``fmi2GetRealStatus(fmi2LastSuccessfulTime)``
and raises :class:`cosim.plants.fmi.FmuStepError` with what the FMU answered (the
FMI 2.0 counterpart of FMI 3.0's ``terminateSimulation`` / ``earlyReturn``).
"""

from __future__ import annotations

import ctypes
import itertools
from collections import deque
from functools import partial
from typing import Any

from fmpy import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2LastSuccessfulTime,
    fmi2Terminated,
)
from fmpy.logging import addLoggerProxy

from cosim.plants.fmi import DISCARD, DOUBLE_P, INTEGER, OK, REAL, UINT_P, FmiInstance, FmuCallError


def _log(env, instance_name, status, category, message) -> None:
    sink = _SINKS.get(env or 0)
    if sink is not None:
        sink.append(message.decode("utf-8", "replace") if message else "")


_SINKS: dict[int, deque] = {}  # componentEnvironment -> that instance's last messages
_SINK_IDS = itertools.count(1)
_LOGGER = fmi2CallbackLoggerTYPE(_log)  # module-level: it must outlive every instance


class Fmi2Instance(FmiInstance):
    """One FMI 2.0 Co-Simulation instance."""

    def instantiate(self, guid: str, unzipped: str, model_identifier: str) -> None:
        self._load(FMU2Slave, guid=guid, unzipDirectory=unzipped, modelIdentifier=model_identifier)
        self._sink = next(_SINK_IDS)
        _SINKS[self._sink] = self.messages
        cb = fmi2CallbackFunctions()
        cb.logger = _LOGGER
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.componentEnvironment = self._sink  # routes the FMU's messages back to this instance
        # fmpy's native proxy formats the printf-style messages; it keeps ONE logger for the
        # whole process, hence one module-level logger routing by componentEnvironment
        addLoggerProxy(ctypes.byref(cb))
        self._callbacks = cb  # kept alive: the FMU holds pointers into it
        try:
            self._call("fmi2Instantiate", self.fmu.instantiate, False, cb, False)
        except FmuCallError:
            _SINKS.pop(self._sink, None)
            self._abandon()
            raise
        self.alive = True
        self._bind()

    def _bind(self) -> None:
        dll, comp, dt = self.fmu.dll, self.fmu.component, self.dt
        f_set, f_step, f_get = dll.fmi2SetReal, dll.fmi2DoStep, dll.fmi2GetReal
        for f in (f_set, f_get):
            f.argtypes, f.restype = [ctypes.c_void_p, UINT_P, ctypes.c_size_t, DOUBLE_P], ctypes.c_int
        f_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        f_step.restype = ctypes.c_int
        u, z = self._u.ctypes.data_as(DOUBLE_P), self._z.ctypes.data_as(DOUBLE_P)
        vr_in, n_in = ctypes.cast(self._in_vr, UINT_P), len(self._in_vr)
        vr_out, n_out = ctypes.cast(self._out_vr, UINT_P), len(self._out_vr)
        self._set = partial(f_set, comp, vr_in, n_in, u)
        self._step = lambda t: f_step(comp, t, dt, 1)
        self._get = partial(f_get, comp, vr_out, n_out, z)

    # -- the hot path ----------------------------------------------------------------------------------
    def set_real(self) -> None:
        self._call("fmi2SetReal", self._set)

    def do_step(self, t: float) -> None:
        try:
            self._call("fmi2DoStep", self._step, t)
        except FmuCallError as err:
            if err.status != DISCARD:
                raise
            raise self._discarded(t) from None

    def get_real(self) -> None:
        self._call("fmi2GetReal", self._get)

    def _discarded(self, t: float):
        terminated = self._query("fmi2GetBooleanStatus", self.fmu.getBooleanStatus, fmi2Terminated)
        last = self._query("fmi2GetRealStatus", self.fmu.getRealStatus, fmi2LastSuccessfulTime)
        flags = ["fmi2Terminated"] if terminated else []
        if last is not None:
            flags.append(f"fmi2LastSuccessfulTime = {last:.6g}")
        return self._step_error("fmi2DoStep", DISCARD, t, terminate=bool(terminated), early=False,
                                last=last, flags=flags)

    # -- the rest ----------------------------------------------------------------------------------------
    def set_start(self, vr: int, type_: str, value: Any) -> None:
        fmu = self.fmu
        if type_ in REAL:
            self._call("fmi2SetReal", fmu.setReal, [vr], [float(value)])
        elif type_ in INTEGER:
            self._call("fmi2SetInteger", fmu.setInteger, [vr], [int(value)])
        else:
            self._call("fmi2SetBoolean", fmu.setBoolean, [vr], [bool(value)])

    def enter_init(self, t0: float) -> None:
        self._call("fmi2SetupExperiment", self.fmu.setupExperiment, None, t0)
        self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)

    def exit_init(self) -> None:
        self._call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)
        self.initialized = True

    def get(self, vr: int, type_: str) -> Any:
        if type_ in REAL:
            return self._fetch("fmi2GetReal", self.fmu.getReal, [vr])[0]
        return self._fetch("fmi2GetInteger", self.fmu.getInteger, [vr])[0]

    def reset(self) -> None:
        self._call("fmi2Reset", self.fmu.reset)
        self.initialized, self.failed = False, OK

    def terminate(self) -> None:
        self._call("fmi2Terminate", self.fmu.terminate)

    def free(self) -> None:
        if not self.alive:
            return
        self.alive = False
        try:
            self._call("fmi2FreeInstance", self.fmu.fmi2FreeInstance, self.fmu.component)
            self._unload()
        finally:
            _SINKS.pop(self._sink, None)
