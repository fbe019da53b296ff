"""The FMI 3.0 Co-Simulation adapter: the master's verbs on fmpy's FMU3Slave.

Instances are created without event mode and with ``earlyReturnAllowed = false``.
After every ``fmi3DoStep`` the adapter reads what the FMU reported:
``terminateSimulation``, ``earlyReturn`` or a ``lastSuccessfulTime`` short of t + δt
(beyond :data:`cosim.plants.fmi.STEP_END_RTOL`) raise
:class:`cosim.plants.fmi.FmuStepError`, and so does a Discard.
``eventHandlingNeeded`` only means something in event mode, which is not used.
"""

from __future__ import annotations

import ctypes
from functools import partial
from typing import Any

from fmpy.fmi3 import FMU3Slave

from cosim.plants.fmi import DISCARD, DOUBLE_P, INTEGER, OK, REAL, UINT_P, FmiInstance, FmuCallError, step_complete


class Fmi3Instance(FmiInstance):
    """One FMI 3.0 Co-Simulation instance."""

    def instantiate(self, guid: str, unzipped: str, model_identifier: str) -> None:
        self._load(FMU3Slave, guid=guid, unzipDirectory=unzipped, modelIdentifier=model_identifier)
        messages = self.messages

        def logger(env, status, category, message):
            messages.append(message.decode("utf-8", "replace") if message else "")

        self._callbacks = logger  # kept alive (fmpy keeps its ctypes wrapper)
        try:
            self._call("fmi3InstantiateCoSimulation", partial(self.fmu.instantiate, logMessage=logger))
        except FmuCallError:
            self._abandon()
            raise
        self.alive = True
        self._bind()

    def _bind(self) -> None:
        dll, comp, dt = self.fmu.dll, self.fmu.component, self.dt
        f_set, f_step, f_get = dll.fmi3SetFloat64, dll.fmi3DoStep, dll.fmi3GetFloat64
        for f in (f_set, f_get):
            f.argtypes = [ctypes.c_void_p, UINT_P, ctypes.c_size_t, DOUBLE_P, ctypes.c_size_t]
            f.restype = ctypes.c_int
        bool_p = ctypes.POINTER(ctypes.c_bool)
        f_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                           bool_p, bool_p, bool_p, DOUBLE_P]
        f_step.restype = ctypes.c_int
        # doStep's out-arguments, read after every step
        self._event, self._terminate, self._early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
        self._last = ctypes.c_double()
        r_event, r_term, r_early = (ctypes.pointer(b) for b in (self._event, self._terminate, self._early))
        r_last = ctypes.pointer(self._last)
        u, z = self._u.ctypes.data_as(DOUBLE_P), self._z.ctypes.data_as(DOUBLE_P)
        vr_in, n_in = ctypes.cast(self._in_vr, UINT_P), len(self._in_vr)
        vr_out, n_out = ctypes.cast(self._out_vr, UINT_P), len(self._out_vr)
        self._set = partial(f_set, comp, vr_in, n_in, u, n_in)
        self._step = lambda t: f_step(comp, t, dt, True, r_event, r_term, r_early, r_last)
        self._get = partial(f_get, comp, vr_out, n_out, z, n_out)

    # -- the hot path ----------------------------------------------------------------------------------
    def set_real(self) -> None:
        self._call("fmi3SetFloat64", self._set)

    def do_step(self, t: float) -> None:
        try:
            status = self._call("fmi3DoStep", self._step, t)
        except FmuCallError as err:
            if err.status != DISCARD:
                raise
            raise self._stopped(t, DISCARD) from None
        if self._terminate.value or self._early.value or self._last.value != t + self.dt:
            self._check_step(t, status or OK)

    def get_real(self) -> None:
        self._call("fmi3GetFloat64", self._get)

    def _check_step(self, t: float, status: int) -> None:
        """The slow path: a flag is set, or lastSuccessfulTime is not t + δt (maybe only by rounding)."""
        if self._terminate.value or self._early.value or not step_complete(self._last.value, t + self.dt):
            raise self._stopped(t, status)

    def _stopped(self, t: float, status: int):
        terminate, early, last = self._terminate.value, self._early.value, self._last.value
        flags = [name for name, on in (("terminateSimulation", terminate), ("earlyReturn", early)) if on]
        flags.append(f"lastSuccessfulTime = {last:.6g}")
        return self._step_error("fmi3DoStep", status, t, terminate=terminate, early=early, last=last, flags=flags)

    # -- the rest ----------------------------------------------------------------------------------------
    def set_start(self, vr: int, type_: str, value: Any) -> None:
        fmu = self.fmu
        if type_ in REAL:
            self._call("fmi3SetFloat64", fmu.setFloat64, [vr], [float(value)])
        elif type_ in INTEGER:
            self._call("fmi3SetInt32", fmu.setInt32, [vr], [int(value)])
        else:
            self._call("fmi3SetBoolean", fmu.setBoolean, [vr], [bool(value)])

    def enter_init(self, t0: float) -> None:
        self._call("fmi3EnterInitializationMode", self.fmu.enterInitializationMode, None, t0)

    def exit_init(self) -> None:
        self._call("fmi3ExitInitializationMode", self.fmu.exitInitializationMode)
        self.initialized = True

    def get(self, vr: int, type_: str) -> Any:
        if type_ in REAL:
            return self._fetch("fmi3GetFloat64", self.fmu.getFloat64, [vr])[0]
        return self._fetch("fmi3GetInt32", self.fmu.getInt32, [vr])[0]

    def reset(self) -> None:
        self._call("fmi3Reset", self.fmu.reset)
        self.initialized, self.failed = False, OK

    def terminate(self) -> None:
        self._call("fmi3Terminate", self.fmu.terminate)

    def free(self) -> None:
        if not self.alive:
            return
        self.alive = False
        self._call("fmi3FreeInstance", self.fmu.fmi3FreeInstance, self.fmu.component)
        self._unload()
