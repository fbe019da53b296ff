"""Run a scenario on the engine it names and write its run directory."""

from __future__ import annotations

import shutil
from pathlib import Path

from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from cosim.config import Scenario
from cosim.outputs import check_directory
from cosim.record import RunRecord
from cosim.rundir import write_run


def preflight(s: Scenario) -> None:
    """Everything a run needs that can be checked before it starts: the codec's model card (read and
    checked against the scenario) and the plant FMU (found, and fitting the plant interface). A problem
    raises an InvalidInput naming the file, so no run starts on it."""
    from agents.codecs import make_codec
    from cosim.plants.fmu import resolve as resolve_fmu
    from cosim.plants.settings import FmuPlantSettings

    make_codec(s.codec, s.controller.horizon, s.controller.bounds)
    if isinstance(s.plant, FmuPlantSettings):
        resolve_fmu(s.plant)


def run_scenario(s: Scenario, out: Path, progress: bool = True, force: bool = False) -> tuple[RunRecord, Path]:
    """Run ``s`` and write ``out`` (checked first: see :mod:`cosim.outputs`); returns the record and
    the directory written."""
    check_directory(out, force)
    preflight(s)
    from cosim.engines.dds import run_dds
    from cosim.engines.inproc import run_inproc

    engines = {"inproc": run_inproc, "dds": lambda s, **kw: run_dds(s, work_dir=Path(out).parent, **kw)}
    if s.engine not in engines:
        from cosim.config import ConfigError

        raise ConfigError(f"engine: {s.engine!r} is not available yet")
    if not progress:
        rec = engines[s.engine](s)
    else:
        columns = (TextColumn(f"[bold]{s.name}[/] ({s.engine})"), BarColumn(),
                   TextColumn("{task.completed}/{task.total} steps"), TimeRemainingColumn())
        with Progress(*columns, transient=True) as bar:
            task = bar.add_task("run", total=s.steps)
            rec = engines[s.engine](s, progress=lambda k: bar.update(task, completed=k))
    path = write_run(rec, out, extra_files=rec.files or None, force=force)
    if rec.scratch is not None:
        shutil.rmtree(rec.scratch, ignore_errors=True)
    return rec, path
