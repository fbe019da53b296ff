"""Run directories: resolved config, summary, columnar data, plots — written atomically.

Everything is written into a fresh ``DIR.partial-XXXX/`` and moved to ``DIR``
only at the end (:func:`cosim.outputs.atomic_directory`), so a directory named
``DIR`` is always whole; a run cut short still gets its directory, with
``"complete": false`` in ``summary.json``. An existing ``DIR`` is replaced only
with ``force`` and only if dmpc wrote it (:mod:`cosim.outputs`).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from cosim.config import dump_scenario
from cosim.outputs import atomic_directory
from cosim.plots import plot_cost, plot_trajectories
from cosim.record import RunRecord

#: files of every run directory
FILES = ("config.yaml", "summary.json", "trajectory.parquet", "cost.parquet",
         "trajectories.png", "cost.png")


def write_run(rec: RunRecord, out: Path, extra_files: dict[str, Path] | None = None,
              force: bool = False) -> Path:
    """Write ``rec`` to directory ``out`` (``force``: replacing an earlier result there); returns ``out``."""
    with atomic_directory(out, force) as tmp:
        _write_run(rec, tmp, extra_files)
    return Path(out)


def _write_run(rec: RunRecord, tmp: Path, extra_files: dict[str, Path] | None) -> None:
    (tmp / "config.yaml").write_text(dump_scenario(rec.scenario))
    rec.trajectory_frame().to_parquet(tmp / "trajectory.parquet", index=False)
    rec.cost_frame().to_parquet(tmp / "cost.parquet", index=False)
    for name, src in (extra_files or {}).items():
        shutil.move(str(src), tmp / name)
    if rec.steps_done > 0:
        plot_trajectories(rec, tmp / "trajectories.png")
        plot_cost(rec, tmp / "cost.png")
    # the summary goes last: its presence marks the directory as fully written
    (tmp / "summary.json").write_text(json.dumps(rec.summary(), indent=2) + "\n")
