"""Running a sweep: one row per run, cached under its config hash, gathered in one table (docs/sweeps.md).

The output directory (default ``results/sweeps/NAME``) holds

- ``runs/KEY.json``: the row of each finished run, KEY the hash of its resolved
  config (:attr:`cosim.sweeps.spec.Point.key`). A rerun finds it and skips the
  run, so an interrupted or extended sweep resumes. A run that raised is a row
  with its ``error`` but is not cached: the next run of the sweep tries it again.
- ``table.parquet`` / ``table.csv``: the rows of this sweep's points, in grid order;
- ``spec.yaml``: the sweep as run (its axes name the grid columns).

The directory is updated in place and carries the manifest of :mod:`cosim.outputs`:
a directory dmpc did not write, or one holding files dmpc did not write, is refused.

A row holds the grid values (labels for named axes), ``seed``, a few resolved
settings (``scenario.*``: what a message is and where it went), ``code_length``,
``success`` (complete and every robot within :data:`SUCCESS_TOLERANCE_M` of its goal),
``max_final_position_error_m``, and every field of the run's summary
(:class:`cosim.summary.RunSummary`) flattened to dotted columns
(``time_to_cost_below.1e-08``, ``agents.0.deadline_misses``, ...).
"""

from __future__ import annotations

import fcntl
import json
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Optional

import pandas as pd
import yaml

from cosim.config import Scenario
from cosim.executor import run_tasks
from cosim.outputs import MANIFEST, check_directory, mark_directory
from cosim.sweeps.spec import Point, SweepSpec, yaml_value

#: a run succeeds when every robot ends within 1 mm of its goal position (issue 10's definition)
SUCCESS_TOLERANCE_M = 1e-3
#: resolved settings copied into every row
SCENARIO_COLUMNS = ("engine", "duration_s", "controller.iterations", "controller.horizon", "policy.name",
                    "network.name", "codec.name", "codec.model", "codec.dtype", "codec.code_length", "codec.bits")


def flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings and lists as one level of dotted keys (``a.0.b``); empty ones vanish."""
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in flatten(item, f"{prefix}{key}.").items()}
    if isinstance(value, (list, tuple)):
        return {k: v for i, item in enumerate(value) for k, v in flatten(item, f"{prefix}{i}.").items()}
    return {prefix[:-1]: value}


@contextmanager
def _one_dds_run_per_host() -> Iterator[None]:
    """Held while a dds run goes: its processes take the host's cores; its domain is leased by the engine."""
    with open(Path(tempfile.gettempdir()) / "dmpc-sweep-dds.lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _execute(s: Scenario) -> tuple[dict, int]:
    """The summary of one run of ``s`` on its engine, and its code length."""
    from agents.codecs import make_codec
    from cosim.runner import preflight

    preflight(s)
    code_length = make_codec(s.codec, s.controller.horizon, s.controller.bounds).code_length
    if s.engine == "dds":
        from cosim.engines.dds import run_dds

        with _one_dds_run_per_host():  # each run leases its own DDS domain (netem/ddsconfig.py DomainLease)
            return run_dds(s).summary(), code_length
    from cosim.engines.inproc import run_inproc

    return run_inproc(s).summary(), code_length


def run_point(job: tuple[str, dict, Scenario]) -> dict[str, Any]:
    """The row of one run (a worker task); a run that raises becomes a row with its error."""
    key, values, s = job
    settings = flatten(s.model_dump(mode="json"))
    row: dict[str, Any] = {"run": key, **values, "seed": s.seed,
                           **{f"scenario.{c}": settings.get(c) for c in SCENARIO_COLUMNS}}
    try:
        summary, code_length = _execute(s)
    except Exception as err:  # noqa: BLE001 - any failure of one run is its row, the sweep goes on
        return {**row, "complete": False, "error": f"{type(err).__name__}: {err}", "success": False,
                "cached": False}
    ends = summary["final_position_error_m"]
    worst = max((e if e is not None else float("inf")) for e in ends) if ends else None
    return {**row, "code_length": code_length, "cached": True,
            "success": bool(summary["complete"] and worst is not None and worst <= SUCCESS_TOLERANCE_M),
            "max_final_position_error_m": worst, **flatten(summary), **values}  # an axis named like a field wins


@dataclass
class SweepResult:
    """What a sweep did: its table and how many runs it ran now (the rest came from the cache)."""

    table: pd.DataFrame
    ran: int
    cached: int
    out: Path


def check_out(out: Path) -> Path:
    """The sweep directory: new, or one dmpc wrote (then updated in place, nothing else touched)."""
    return check_directory(out, force=(Path(out) / MANIFEST).is_file())


def _cached(path: Path) -> Optional[dict]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run_sweep(spec: SweepSpec, pts: list[Point], out: Path, workers: int = 2,
              cluster: Optional[str] = None) -> SweepResult:
    """Run every point not cached in ``out``; write the table."""
    out = check_out(out)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    (out / "spec.yaml").write_text(yaml.safe_dump(spec.model_dump(), sort_keys=False, allow_unicode=True))
    mark_directory(out)
    rows: list[Optional[dict]] = [_cached(runs / f"{p.key}.json") for p in pts]
    todo = [i for i, r in enumerate(rows) if r is None]

    def keep(j: int, row: dict) -> None:
        rows[todo[j]] = row
        if row.pop("cached"):
            (runs / f"{row['run']}.json").write_text(json.dumps(row) + "\n")
            mark_directory(out)

    if len(todo) < len(pts):
        print(f"sweep {spec.name}: {len(pts) - len(todo)} of {len(pts)} runs cached in {out}")
    jobs = [(pts[i].key, pts[i].values, pts[i].scenario) for i in todo]
    run_tasks(run_point, jobs, workers=workers, cluster=cluster, title=f"sweep {spec.name}", on_result=keep)
    table = to_table(rows, list(spec.grid))
    table.to_parquet(out / "table.parquet", index=False)
    table.to_csv(out / "table.csv", index=False)
    mark_directory(out)
    return SweepResult(table, len(todo), len(pts) - len(todo), out)


def to_table(rows: list[dict], axes: list[str]) -> pd.DataFrame:
    """The rows as one frame; an axis whose values are not all numbers, or all strings, becomes strings."""
    table = pd.DataFrame.from_records(rows)
    for axis in axes:
        values = table[axis].tolist()
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        if not numbers and not all(isinstance(v, str) for v in values):
            table[axis] = [yaml_value(v) for v in values]
    return table
