"""The training data set: every candidate the agents communicated, one sample per message (paper section 4).

Every published candidate u_i^[p+1] (H × 2, flattened row-major as
v_0, ω_0, v_1, ω_1, ...) is one sample, tagged with scenario id, sender, step k
and iteration p. The file is a parquet table with the recipe that made it
(:mod:`cosim.experiments.training_data`), counts and a SHA-256 of the content in
its metadata (and in a JSON beside it).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmpc.errors import InputFileError

#: samples are (H, 2) trajectories flattened row-major; column names in that order
HORIZON = 20
U_COLUMNS = [f"{ch}_{k:02d}" for k in range(HORIZON) for ch in ("v", "w")]
META_KEY = b"dmpc"


class DatasetError(InputFileError):
    """A data file is missing, malformed or its content does not match its hash."""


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
