"""The co-simulation master: N instances of one plant FMU stepped with zero-order-hold inputs.

Per step k every instance gets its robot's (v, ω) as inputs, which the FMU holds
over [kδt, (k+1)δt] (its doStep integrates with error control), and the master
reads the pose outputs. The communication point is computed as k·δt, never
accumulated. FMI 2.0 and FMI 3.0 Co-Simulation FMUs are supported, each through
its adapter (:mod:`cosim.plants.fmi2`, :mod:`cosim.plants.fmi3`; FMPy's one module
per FMI version), so the master below is one loop for both.

Two kinds of failure, two exception types:

- the FMU does not fit the scenario (file, FMI version, Co-Simulation support,
  platform binary, mapped variables and their causality, a binary that does not
  load or instantiate): :class:`FmuMismatchError`, a :class:`cosim.config.ConfigError`,
  raised on load with one message listing every problem, so the CLI exits 2;
- an FMU call fails while running: :class:`FmuCallError`, a
  :class:`cosim.plants.base.PlantError`, raised by the one chokepoint every call goes
  through (:meth:`cosim.plants.fmi.FmiInstance._call`) with the function, status,
  instance, time and the FMU's last log messages; a doStep that does not complete its
  step (the FMU asks to terminate, returns early, discards the step) is the subclass
  :class:`FmuStepError`. The engines catch PlantError, keep the data recorded so far
  and mark the run incomplete.

All instances are created in the constructor, from the calling thread: fmpy changes
the working directory while it loads a shared library.
"""

from __future__ import annotations

import logging
import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

from cosim.plants.fmi import INTEGER, REAL, FmiInstance, FmuCallError, FmuStepError
from cosim.plants.fmi2 import Fmi2Instance
from cosim.plants.fmi3 import Fmi3Instance
from cosim.plants.settings import FmuPlantSettings
from dmpc.errors import ConfigError

log = logging.getLogger(__name__)

__all__ = ["FmuCallError", "FmuMismatchError", "FmuPlant", "FmuStepError", "Resolved", "fit_problems",
           "read_description", "resolve"]

_SETTABLE_TYPES = {"Real": float, "Float64": float, "Integer": int, "Int32": int, "Boolean": bool}


class FmuMismatchError(ConfigError):
    """The plant FMU cannot serve the scenario's plant section; the message names every problem."""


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
            check(f"plant.{group}.{key}", name, causality, REAL)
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
    inputs: tuple[int, ...]  # in the order of the settings' mapping: (v, ω)
    outputs: tuple[int, ...]  # (x, y, θ)
    pose: tuple[int, ...]  # (x0, y0, θ0)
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
        inputs=tuple(vr[n].valueReference for n in s.inputs.model_dump().values()),
        outputs=tuple(vr[n].valueReference for n in s.outputs.model_dump().values()),
        pose=tuple(vr[n].valueReference for n in s.initial_pose.model_dump().values()),
        parameters=tuple((vr[n].valueReference, vr[n].type, val) for n, val in s.parameters.items()),
    )


# -- the master ----------------------------------------------------------------------------------

_ADAPTERS = {2: Fmi2Instance, 3: Fmi3Instance}  # the master's one choice by FMI version


class FmuPlant:
    """N instances of one Co-Simulation FMU, one per robot (the :class:`Plant` protocol).

    The input and output buffers have one row per robot and one column per variable
    of the plant interface (``settings.inputs``, ``settings.outputs``, in that order);
    every instance's adapter reads and writes its own row by pointer.
    """

    def __init__(self, settings: FmuPlantSettings, initial: np.ndarray, dt: float):
        import fmpy

        self.settings = settings
        self.initial = np.array(initial, dtype=float)
        self.n, self.dt = len(self.initial), float(dt)
        self.r = resolve(settings)
        self._u = np.zeros((self.n, len(self.r.inputs)))
        self._z = np.zeros((self.n, len(self.r.outputs)))
        self._t: Optional[float] = None
        self._unzipped = Path(fmpy.extract(str(self.r.path)))
        self._instances: list[FmiInstance] = []
        md, adapter = self.r.md, _ADAPTERS[self.r.fmi]
        try:
            for i in range(self.n):
                inst = adapter(f"robot{i}", self.dt, self.r.inputs, self.r.outputs, self._u[i], self._z[i],
                               self._now)
                self._instances.append(inst)
                inst.instantiate(md.guid, str(self._unzipped), md.coSimulation.modelIdentifier)
        except FmuCallError as err:  # an FMU that cannot be loaded or instantiated is an invalid input
            self.close()
            raise FmuMismatchError(f"plant.fmu: {self.r.path} cannot be instantiated: {err}") from None
        except BaseException:
            self.close()
            raise

    def _now(self) -> Optional[float]:
        return self._t

    # -- the Plant protocol ----------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """(Re-)initialise every instance at its robot's initial pose; return z(0)."""
        self._t = 0.0
        for i, inst in enumerate(self._instances):
            if inst.initialized:
                inst.reset()
            for vr, value in zip(self.r.pose, self.initial[i]):
                inst.set_start(vr, "Real", value)
            for vr, type_, value in self.r.parameters:
                inst.set_start(vr, type_, value)
            inst.enter_init(0.0)
            inst.exit_init()
            inst.get_real()
        return self._z.copy()

    def step(self, k: int, inputs: np.ndarray) -> np.ndarray:
        """Hold inputs (N, 2) over [kδt, (k+1)δt] in every instance; return the poses at k+1.

        FmuCallError when a call fails; FmuStepError when an FMU did not complete the
        step (it asked to terminate, returned early, discarded the step).
        """
        t = k * self.dt  # the communication point, never an accumulated sum
        self._t = t
        self._u[:] = inputs
        for inst in self._instances:
            inst.set_real()
            inst.do_step(t)
            inst.get_real()
        self._t = t + self.dt
        return self._z.copy()

    def values(self, name: str) -> np.ndarray:
        """Current value of FMU variable ``name`` (Real or Integer) in every instance, e.g.
        ``solver.steps`` or ``omega_l``; for diagnostics, not the hot path."""
        v = next((v for v in self.r.md.modelVariables if v.name == name), None)
        if v is None or v.type not in (*REAL, *INTEGER):
            raise KeyError(f"{self.r.path.name} has no Real/Integer variable {name!r}")
        return np.array([inst.get(v.valueReference, v.type) for inst in self._instances])

    def close(self) -> None:
        """Terminate and free every instance, remove the extracted FMU; safe to call twice.

        close() never raises. The engines call it in a ``finally`` after they have caught
        the run's PlantError: an exception here would replace the run's record and its
        error, and an instance the FMU failed to release cannot be released by the caller
        either. So every instance is tried in turn and each failure is logged with the
        chokepoint's FmuCallError message: a refused terminate as a warning (the instance
        is freed all the same), a failed freeInstance / FreeLibrary as an error (that
        instance's binary stays loaded). An instance that returned Error or Fatal since
        its last reset is freed without terminate, which FMI does not allow then.
        """
        for inst in self._instances:
            if not inst.alive:
                continue
            if inst.initialized and not inst.failed:
                try:
                    inst.terminate()
                except FmuCallError as err:
                    log.warning("%s (freeing it anyway)", err)
            elif inst.initialized:
                log.debug("%s: not terminated after a failed call, freed", inst.name)
            try:
                inst.free()
            except FmuCallError as err:
                log.error("%s could not be released: %s", inst.name, err)
        self._instances.clear()
        if getattr(self, "_unzipped", None) is not None:
            shutil.rmtree(self._unzipped, ignore_errors=True)
            self._unzipped = None

    def __enter__(self) -> "FmuPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
