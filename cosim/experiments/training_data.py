"""Training data: every candidate the agents communicate in many two-robot scenarios (paper section 4).

Recipe (the paper's): formation centre start uniform in [-10, 10)² × [-π, π),
goal (0, 0, 0), two robots at their desired placement around the start centre
plus Gaussian placement noise (1e-4 m, 1e-4 rad), T = 40 s, H = 20, p̄ = 3,
the exact unicycle plant, full communication (identity codec, float64). The
paper does not give the training offsets; here each scenario draws them on a
1 m circle with a random phase (the two robots 2 m apart in a random
direction of the formation frame; the paper's example has them 1.9 m apart),
so the data covers every formation orientation relative to the heading.

Scenarios run in parallel worker processes, each from its own seed derived from
(seed, scenario id), so the file does not depend on the number of workers. The
file format is :mod:`training.dataset`.
"""

from __future__ import annotations

import multiprocessing as mp
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from cosim.executor import run_tasks
from training.dataset import HORIZON, U_COLUMNS, Dataset, DatasetError, content_hash, save


@dataclass(frozen=True)
class Recipe:
    """How the training scenarios are drawn (defaults: the paper's recipe)."""

    scenarios: int = 2000
    seed: int = 0
    extent_m: float = 10.0  # centre start uniform in [-extent, extent)²
    duration_s: float = 40.0
    radius_m: float = 1.0  # offsets on a circle of this radius, random phase
    noise: tuple[float, float] = (1e-4, 1e-4)  # placement noise std (m, rad)
    goal: tuple[float, float, float] = (0.0, 0.0, 0.0)
    robots: int = 2
    plant: str = "exact_unicycle"

    def scenario_seed(self, index: int) -> int:
        """Seed of scenario ``index``: independent of the others and of the worker count."""
        return int(np.random.SeedSequence([self.seed, index]).generate_state(1, np.uint32)[0])

    def scenario_doc(self, index: int) -> dict[str, Any]:
        """Raw scenario mapping of training scenario ``index`` (validate before running)."""
        from cosim.tasks import random_task

        doc = random_task(self.scenario_seed(index), self.robots, extent=self.extent_m,
                          duration_s=self.duration_s, radius=self.radius_m, noise=self.noise,
                          goal=self.goal)
        doc["name"] = f"train_{index:05d}"
        doc["engine"] = "inproc"
        doc["plant"] = {"model": self.plant}  # explicit: never the project's default plant
        doc["controller"] = {"horizon": HORIZON, "dt": 0.25, "iterations": 3}
        doc["codec"] = {"name": "identity", "dtype": "float64"}
        doc["policy"] = {"name": "wait"}
        return doc


# -- recording ------------------------------------------------------------------------------
def record_scenario(recipe: Recipe, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
    """Run training scenario ``index`` on the inproc engine; its messages and a short summary."""
    from cosim.config import validate_scenario
    from cosim.engines.inproc import run_inproc

    s = validate_scenario(recipe.scenario_doc(index))
    senders, ks, ps, codes = [], [], [], []

    def tap(msg) -> None:
        senders.append(msg.sender)
        ks.append(msg.k)
        ps.append(msg.p)
        codes.append(bytes(msg.code))

    rec = run_inproc(s, tap=tap)
    if not rec.complete:
        raise DatasetError(f"training scenario {index} ({s.name}) failed: {rec.error}")
    u = np.frombuffer(b"".join(codes), dtype=np.float64).reshape(len(codes), 2 * HORIZON)
    sm = rec.summary()
    return (np.asarray(senders, np.int8), np.asarray(ks, np.int16), np.asarray(ps, np.int8), u,
            {"final_cost": sm["final_cost"]})


def _record_chunk(args: tuple[dict, list[int]]) -> list[tuple[int, tuple]]:
    recipe = Recipe(**args[0])
    return [(i, record_scenario(recipe, i)) for i in args[1]]


def generate(recipe: Recipe, out: Path, workers: int = 2, chunk: int = 10,
             progress: Optional[Callable[[int], None]] = None) -> Dataset:
    """Record all scenarios of ``recipe`` into the parquet file ``out`` (+ ``out.json``)."""
    t0 = time.perf_counter()
    d = asdict(recipe)
    jobs = [(d, list(range(a, min(a + chunk, recipe.scenarios)))) for a in range(0, recipe.scenarios, chunk)]
    results: dict[int, tuple] = {}

    def collect(_: int, batch: list[tuple[int, tuple]]) -> None:
        results.update(batch)
        if progress:
            progress(len(results))

    # spawned workers (the parent may hold threads: progress display); each imports the engine once
    run_tasks(_record_chunk, jobs, workers=workers, title=None, on_result=collect)
    order = range(recipe.scenarios)
    sizes = [len(results[i][3]) for i in order]
    scenario = np.repeat(np.arange(recipe.scenarios, dtype=np.int32), sizes)
    sender = np.concatenate([results[i][0] for i in order])
    k = np.concatenate([results[i][1] for i in order])
    p = np.concatenate([results[i][2] for i in order])
    u = np.concatenate([results[i][3] for i in order])
    final = np.array([results[i][4]["final_cost"] for i in order], dtype=float)
    wall = time.perf_counter() - t0
    meta = {
        "kind": "dmpc-training-messages/1",
        "recipe": d,
        "sha256": content_hash(scenario, sender, k, p, u),
        "scenarios": recipe.scenarios,
        "samples": int(len(u)),
        "horizon": HORIZON,
        "layout": "u flattened row-major from (H, 2): columns " + ", ".join(U_COLUMNS[:4]) + ", ...",
        "final_cost": {"median": float(np.median(final)), "max": float(np.max(final))},
        "generation": {"wall_time_s": wall, "workers": workers, "machine": platform.node(),
                       "cpus": mp.cpu_count()},
        "versions": _versions(),
    }
    ds = Dataset(scenario, sender, k, p, u, meta)
    save(ds, out)
    return ds


def _versions() -> dict[str, str]:
    from importlib.metadata import version

    import casadi
    import pyarrow

    return {"python": platform.python_version(), "numpy": np.__version__, "casadi": casadi.__version__,
            "pyarrow": pyarrow.__version__, "dmpc-cosim": version("dmpc-cosim")}


