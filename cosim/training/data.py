"""Training data: every candidate the agents communicate in many two-robot scenarios (paper section 4).

Recipe (the paper's): formation centre start uniform in [-10, 10)² × [-π, π),
goal (0, 0, 0), two robots at their desired placement around the start centre
plus Gaussian placement noise (1e-4 m, 1e-4 rad), T = 40 s, H = 20, p̄ = 3,
the exact unicycle plant, full communication (identity codec, float64). The
paper does not give the training offsets; here each scenario draws them on a
1 m circle with a random phase (the two robots 2 m apart in a random
direction of the formation frame; the paper's example has them 1.9 m apart),
so the data covers every formation orientation relative to the heading.

Every published candidate u_i^[p+1] (H × 2, flattened row-major as
v_0, ω_0, v_1, ω_1, ...) is one sample, tagged with scenario id, sender, step k
and iteration p. Scenarios run in parallel worker processes, each from its own
seed derived from (seed, scenario id), so the file does not depend on the
number of workers. The file is a parquet table with the recipe, counts and a
SHA-256 of the content in its metadata (and in a JSON beside it).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import numpy as np

#: samples are (H, 2) trajectories flattened row-major; column names in that order
HORIZON = 20
U_COLUMNS = [f"{ch}_{k:02d}" for k in range(HORIZON) for ch in ("v", "w")]
META_KEY = b"dmpc"


class DatasetError(ValueError):
    """A data file is missing, malformed or its content does not match its hash."""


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


@dataclass
class Dataset:
    """Samples (M, 2H) in physical units with their scenario ids, and the file's metadata."""

    scenario: np.ndarray  # (M,) int32
    sender: np.ndarray  # (M,) int8
    k: np.ndarray  # (M,) int16
    p: np.ndarray  # (M,) int8
    u: np.ndarray  # (M, 2H) float64
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.u)

    @property
    def sha256(self) -> str:
        return str(self.meta.get("sha256", ""))


def content_hash(scenario, sender, k, p, u) -> str:
    """SHA-256 over the columns (names, dtypes and bytes), independent of parquet's container."""
    h = hashlib.sha256()
    for name, a in (("scenario", scenario), ("sender", sender), ("k", k), ("p", p), ("u", u)):
        a = np.ascontiguousarray(a)
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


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
    done = 0

    def collect(batches: Iterator[list[tuple[int, tuple]]]) -> None:
        nonlocal done
        for batch in batches:
            for i, r in batch:
                results[i] = r
            done += len(batch)
            if progress:
                progress(done)

    if workers <= 1:
        collect(map(_record_chunk, jobs))
    else:
        # spawn: the parent may hold threads (progress display); workers import the engine once
        with mp.get_context("spawn").Pool(workers) as pool:
            collect(pool.imap(_record_chunk, jobs))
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
    import casadi
    import pyarrow

    from importlib.metadata import version

    return {"python": platform.python_version(), "numpy": np.__version__, "casadi": casadi.__version__,
            "pyarrow": pyarrow.__version__, "dmpc-cosim": version("dmpc-cosim")}


# -- file -----------------------------------------------------------------------------------
def save(ds: Dataset, out: Path) -> None:
    """Columnar parquet (zstd), metadata in the schema; a readable JSON of the metadata beside it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cols = {"scenario": ds.scenario, "sender": ds.sender, "k": ds.k, "p": ds.p}
    cols.update({name: ds.u[:, j] for j, name in enumerate(U_COLUMNS)})
    table = pa.table(cols).replace_schema_metadata({META_KEY: json.dumps(ds.meta).encode()})
    tmp = out.with_name(out.name + ".partial")
    pq.write_table(table, tmp, compression="zstd", row_group_size=1 << 18)
    tmp.replace(out)
    out.with_suffix(".json").write_text(json.dumps(ds.meta, indent=2) + "\n")


def load(path: Path, verify: bool = True) -> Dataset:
    """Read a data file written by :func:`generate`; ``verify`` recomputes the content hash."""
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"data file {str(path)!r} does not exist (make it with `dmpc train data`)")
    try:
        table = pq.read_table(path)
    except Exception as err:  # pyarrow raises several types for a broken file
        raise DatasetError(f"{path}: not a readable parquet file ({err})") from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    missing = [c for c in ["scenario", "sender", "k", "p", *U_COLUMNS] if c not in table.column_names]
    if raw is None or missing:
        raise DatasetError(f"{path}: not a dmpc training file (metadata {'present' if raw else 'missing'}, "
                           f"missing columns {missing[:4]})")
    meta = json.loads(raw)
    u = np.column_stack([table.column(c).to_numpy() for c in U_COLUMNS])
    ds = Dataset(table.column("scenario").to_numpy(), table.column("sender").to_numpy(),
                 table.column("k").to_numpy(), table.column("p").to_numpy(), np.ascontiguousarray(u), meta)
    if verify:
        got = content_hash(ds.scenario, ds.sender, ds.k, ds.p, ds.u)
        if got != meta.get("sha256"):
            raise DatasetError(f"{path}: content hash {got[:12]}… does not match its metadata "
                               f"{str(meta.get('sha256'))[:12]}…")
    return ds
