"""What the FMI 2.0 and FMI 3.0 adapters share: the one chokepoint, its errors, the verbs.

FMPy's layout: one module per FMI version (:mod:`cosim.plants.fmi2`,
:mod:`cosim.plants.fmi3`), each an adapter subclassing :class:`FmiInstance`, and
the master (:mod:`cosim.plants.fmu`) above them, written once for both versions.

Every call into an FMU, and into fmpy on its behalf (loading and unloading the
binary), goes through :meth:`FmiInstance._call`. It raises :class:`FmuCallError`
(a :class:`cosim.plants.base.PlantError`) for a status Discard, Error or Fatal, an
illegal status or an exception, naming the function, the status, the instance, the
time and the FMU's last log messages; a Warning is logged and the run goes on.
doStep's own ways of not completing a step (FMI 3.0 ``terminateSimulation``,
``earlyReturn``, ``lastSuccessfulTime``; FMI 2.0 Discard with ``fmi2Terminated`` and
``fmi2LastSuccessfulTime``) become :class:`FmuStepError`: the master neither ends
a run quietly nor supports partial steps.
"""

from __future__ import annotations

import ctypes
import logging
import os
from collections import deque
from functools import partial
from typing import Any, Callable, Optional, Sequence

import numpy as np
from fmpy.fmi1 import FMICallException

from cosim.plants.base import PlantError

log = logging.getLogger("cosim.plants.fmu")

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

#: a step counts as complete when lastSuccessfulTime is within this (relative) of t + δt: an FMU
#: may accumulate its time; the shipped FMUs accept a communication point as close as that
STEP_END_RTOL = 1e-9

REAL = ("Real", "Float64")  # the FMI 2.0 and 3.0 names of the types the adapters set and get
INTEGER = ("Integer", "Int32")

DOUBLE_P = ctypes.POINTER(ctypes.c_double)
UINT_P = ctypes.POINTER(ctypes.c_uint)


def status_label(status: int) -> str:
    return _STATUS[status] if 0 <= status < len(_STATUS) else "illegal status"


class FmuCallError(PlantError):
    """An FMU function returned Discard/Error/Fatal (or an illegal status, or raised) while the plant ran."""

    def __init__(self, function: str, status: int, instance: str, t: Optional[float], messages: Sequence[str],
                 reason: str = "", context: str = ""):
        where = f" at t={t:.6g} s" if t is not None else ""
        why = f": {reason}" if reason else ""
        detail = f"{';' if reason else ':'} {' | '.join(messages)}" if messages else ""
        super().__init__(f"{function} returned {status_label(status)} ({status}) for {instance}{where}{context}"
                         f"{why}{detail}")
        self.function, self.status, self.instance, self.t = function, status, instance, t


class FmuStepError(FmuCallError):
    """doStep did not complete the communication step [t, t + δt].

    The FMU asked to end the simulation (FMI 3.0 ``terminateSimulation``, FMI 2.0
    ``fmi2Terminated``), returned early (``earlyReturn``), reported a
    ``lastSuccessfulTime`` short of t + δt, or discarded the step. The master steps
    every instance over whole communication steps only, so each of these ends the run;
    ``flags`` says what the FMU reported, ``last_successful_time`` where it stopped
    (None: not reported).
    """

    def __init__(self, function: str, status: int, instance: str, t: float, t_end: float, *,
                 terminate: bool, cut_short: bool, flags: Sequence[str], last_successful_time: Optional[float],
                 messages: Sequence[str]):
        reasons = []
        if terminate:
            reasons.append("the FMU ends the simulation")
        last = last_successful_time
        if last is not None and not step_complete(last, t_end):
            reasons.append(f"the FMU stopped at t={last:.6g} s, before the end of the step at {t_end:.6g} s")
        if cut_short:
            reasons.append("the master does not support partial steps")
        context = f" with {', '.join(flags)}" if flags else ""
        super().__init__(function, status, instance, t, messages, "; ".join(reasons), context)
        self.t_end, self.terminate, self.flags, self.last_successful_time = t_end, terminate, tuple(flags), last


def step_complete(last: float, t_end: float) -> bool:
    """lastSuccessfulTime ``last`` reaches the end ``t_end`` of the step (within :data:`STEP_END_RTOL`)."""
    return last >= t_end - STEP_END_RTOL * max(1.0, abs(t_end))


class FmiInstance:
    """One FMU instance behind the verbs the master uses, the same for every FMI version.

    The hot path is :meth:`set_real` (the mapped inputs, from this robot's row of the
    master's input buffer), :meth:`do_step` and :meth:`get_real` (the mapped outputs,
    into its row of the output buffer): the C functions are bound to those rows once,
    in :meth:`instantiate`, so a step converts nothing.
    """

    def __init__(self, name: str, dt: float, inputs: Sequence[int], outputs: Sequence[int],
                 u: np.ndarray, z: np.ndarray, now: Callable[[], Optional[float]]):
        self.name, self.dt = name, float(dt)
        self.messages: deque = deque(maxlen=4)  # the FMU's last log messages, quoted in errors
        self.fmu: Any = None  # fmpy FMU2Slave / FMU3Slave
        self.alive = False  # instantiated and not yet freed
        self.initialized = False  # out of initialization mode (reset() takes it back)
        self.failed = OK  # Error/Fatal once a call failed so: FMI then forbids terminate
        self._now = now  # the master's current time, for error messages
        self._u, self._z = u, z  # this robot's rows of the master's buffers, handed over by pointer
        self._in_vr = (ctypes.c_uint * len(inputs))(*inputs)
        self._out_vr = (ctypes.c_uint * len(outputs))(*outputs)

    # -- the chokepoint ------------------------------------------------------------------------------
    def _call(self, function: str, fn: Callable, *args) -> int:
        """Call an FMU function; a status other than OK/Warning, or an exception -> FmuCallError."""
        try:
            status = fn(*args)
        except FMICallException as err:  # fmpy's wrappers raise on status > Warning
            status = err.status
        except Exception as err:  # instantiation failures and ctypes errors come as plain exceptions
            self.failed = max(self.failed, ERROR)
            raise FmuCallError(function, ERROR, self.name, self._now(), [*self.messages, str(err)]) from None
        if status:  # None (fmpy's wrappers of void functions) and 0 are OK
            self._status(function, int(status))
        return status

    def _status(self, function: str, status: int) -> None:
        if status == WARNING:
            log.warning("%s: %s returned Warning: %s", self.name, function, " | ".join(self.messages))
            return
        if status != DISCARD:  # Error, Fatal, Pending (never asked for) or illegal
            self.failed = max(self.failed, FATAL if status == FATAL else ERROR)
        raise FmuCallError(function, status, self.name, self._now(), list(self.messages))

    def _step_error(self, function: str, status: int, t: float, *, terminate: bool, early: bool,
                    last: Optional[float], flags: list[str]) -> FmuStepError:
        t_end = t + self.dt
        cut_short = early or status == DISCARD or (last is not None and not step_complete(last, t_end))
        return FmuStepError(function, status, self.name, t, t_end, terminate=terminate, cut_short=cut_short,
                            flags=flags, last_successful_time=last, messages=list(self.messages))

    def _fetch(self, function: str, fn: Callable, *args) -> Any:
        """What ``fn`` returns (fmpy's getters), through the chokepoint."""
        box: list = []
        self._call(function, lambda: box.append(fn(*args)))
        return box[0]

    def _query(self, function: str, fn: Callable, *args) -> Any:
        """Like :meth:`_fetch`, but None when the FMU cannot answer (for an error message's details)."""
        try:
            return self._fetch(function, fn, *args)
        except FmuCallError as err:
            log.debug("%s", err)
            return None

    def _load(self, cls: type, **kwargs) -> None:
        """Construct fmpy's ``cls`` (it loads the binary) through the chokepoint."""
        cwd = os.getcwd()  # fmpy changes into the binary's directory and, if loading fails, stays there
        try:
            self.fmu = self._fetch("LoadLibrary", partial(cls, instanceName=self.name, **kwargs))
        finally:
            os.chdir(cwd)

    def _unload(self) -> None:
        """Unload the binary (after freeInstance, or when instantiation failed)."""
        self._call("FreeLibrary", self.fmu.freeLibrary)

    def _abandon(self) -> None:
        """After a failed instantiation: unload the binary; a failure is logged (the first error counts)."""
        try:
            self._unload()
        except FmuCallError as err:
            log.error("%s: %s", self.name, err)

    # -- the verbs (one implementation per FMI version) --------------------------------------------------
    def instantiate(self, guid: str, unzipped: str, model_identifier: str) -> None:
        """Load the binary and instantiate the Co-Simulation FMU; bind the hot-path calls."""
        raise NotImplementedError

    def set_start(self, vr: int, type_: str, value: Any) -> None:
        """Set a start value (Real/Float64, Integer/Int32 or Boolean) before initialization."""
        raise NotImplementedError

    def enter_init(self, t0: float) -> None:
        """Enter initialization mode with start time ``t0``."""
        raise NotImplementedError

    def exit_init(self) -> None:
        raise NotImplementedError

    def set_real(self) -> None:
        """Write this robot's row of the input buffer to the mapped inputs."""
        raise NotImplementedError

    def do_step(self, t: float) -> None:
        """Step over [t, t + δt]; FmuStepError unless the FMU completed exactly that step."""
        raise NotImplementedError

    def get_real(self) -> None:
        """Read the mapped outputs into this robot's row of the output buffer."""
        raise NotImplementedError

    def get(self, vr: int, type_: str) -> Any:
        """One variable's current value (Real/Float64 or Integer/Int32), for diagnostics."""
        raise NotImplementedError

    def reset(self) -> None:
        raise NotImplementedError

    def terminate(self) -> None:
        raise NotImplementedError

    def free(self) -> None:
        """Free the instance and unload its binary (the binary stays if freeing failed)."""
        raise NotImplementedError
