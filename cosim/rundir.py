"""Run directories: resolved config, summary, columnar data, plots — written atomically.

Everything is written into ``DIR.partial/`` and renamed to ``DIR`` only at the
end, so a directory named ``DIR`` is always whole; a run cut short still gets
its directory, with ``"complete": false`` in ``summary.json``.
"""

from __future__ import annotations

import json
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from cosim.config import dump_scenario
from cosim.plots import plot_cost, plot_trajectories
from cosim.record import RunRecord

#: files of every run directory
FILES = ("config.yaml", "summary.json", "trajectory.parquet", "cost.parquet",
         "trajectories.png", "cost.png")


@contextmanager
def atomic_directory(out: Path) -> Iterator[Path]:
    """Yield ``out.partial/`` to write into; on success it replaces ``out`` whole.

    If the body raises, ``out.partial`` stays for inspection and ``out`` is untouched.
    """
    out = Path(out)
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    yield tmp
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)


def write_run(rec: RunRecord, out: Path, extra_files: dict[str, Path] | None = None) -> Path:
    """Write ``rec`` to directory ``out`` (replacing an older one); returns ``out``."""
    with atomic_directory(out) as tmp:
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
