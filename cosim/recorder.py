"""The recorder: every pose, candidate and input sample with its receive time, to parquet.

The recorder is an observer outside the emulated network (it sees every sample
as sent, like the paper's C++ recorder listening on LCM "as reliably as
possible"): reliable, KeepAll readers. Per data topic it writes one parquet file
(``samples_<topic>.parquet``) with the sample's fields, its source (send) and
receive times in ns since the epoch and its serialized payload size; a
candidate's code is kept as raw bytes.

At the end it compares what it got with what each sender says it published
(the senders' final reports): ``summary["missed"]`` lists every sender whose
samples it did not all see, by count and by gaps in their sequence numbers.

:func:`assemble_record` turns the processes' final reports into one
:class:`cosim.record.RunRecord` (used by the launcher and by a stand-alone
``dmpc record``, which can then write the run directory on its own machine).
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Optional

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

#: columns per topic: (name, arrow type, how to get it from (msg, info, size, recv_ns))
_COMMON = [
    ("recv_ns", pa.int64(), lambda m, i, s, r: r),
    ("src_ns", pa.int64(), lambda m, i, s, r: i.source_timestamp),
    ("payload_bytes", pa.int32(), lambda m, i, s, r: s),
    ("seq", pa.int64(), lambda m, i, s, r: m.seq),
    ("k", pa.int32(), lambda m, i, s, r: m.k),
    ("writer", pa.uint64(), lambda m, i, s, r: i.publication_handle),  # the DDS writer that sent it
]
COLUMNS = {
    "pose": _COMMON + [
        ("robot", pa.int32(), lambda m, i, s, r: m.robot),
        ("x", pa.float64(), lambda m, i, s, r: m.x),
        ("y", pa.float64(), lambda m, i, s, r: m.y),
        ("theta", pa.float64(), lambda m, i, s, r: m.theta),
    ],
    "candidate": _COMMON + [
        ("sender", pa.int32(), lambda m, i, s, r: m.sender),
        ("p", pa.int32(), lambda m, i, s, r: m.p),
        ("codec", pa.uint8(), lambda m, i, s, r: m.codec),
        ("model", pa.uint32(), lambda m, i, s, r: m.model),
        ("code", pa.binary(), lambda m, i, s, r: bytes(m.code)),
    ],
    "input": _COMMON + [
        ("robot", pa.int32(), lambda m, i, s, r: m.robot),
        ("v", pa.float64(), lambda m, i, s, r: m.v),
        ("omega", pa.float64(), lambda m, i, s, r: m.omega),
        ("cost", pa.float64(), lambda m, i, s, r: m.cost),
    ],
}
#: who sent a sample of each topic (the report key of the sender)
SENDER = {
    "pose": lambda m: ("sim", 0),
    "candidate": lambda m: ("agent", m.sender),
    "input": lambda m: ("agent", m.robot),
}


def samples_file(topic: str) -> str:
    return f"samples_{topic}.parquet"


def _part_files(out_dir: Path, topic: str) -> list[Path]:
    return sorted(Path(out_dir).glob(f"samples_{topic}.part-*.parquet"))


def merge_parts(out_dir: Path) -> dict[str, Path]:
    """Join each topic's part files into ``samples_<topic>.parquet`` (a recorder that was killed leaves
    its parts: every one a whole file, and perhaps the ``.tmp`` of the part it was writing, which goes);
    returns file name -> path of the topic files written."""
    for half in Path(out_dir).glob("samples_*.part-*.parquet.tmp"):
        half.unlink()
    out = {}
    for topic in COLUMNS:
        parts = _part_files(out_dir, topic)
        target = Path(out_dir) / samples_file(topic)
        if not parts:
            if target.is_file():
                out[target.name] = target
            continue
        table = pa.concat_tables([pq.read_table(p) for p in parts])
        tmp = target.with_name(target.name + ".tmp")
        pq.write_table(table, tmp, compression="zstd")
        tmp.replace(target)
        for p in parts:
            p.unlink()
        out[target.name] = target
    return out


class Recording:
    """Columns of every topic in memory, written out every ``flush_s`` (or ``batch_rows``) as a whole
    parquet part file, joined into one file per topic at the end (:func:`merge_parts`).

    Nothing waits in memory for long: if the recorder is killed, everything up to its last second is
    on disk in files that can be read, and the launcher joins them."""

    def __init__(self, out_dir: Path, batch_rows: int = 20000, flush_s: float = 1.0):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.batch_rows, self.flush_s = batch_rows, flush_s
        self._cols = {t: {name: [] for name, _, _ in cols} for t, cols in COLUMNS.items()}
        self._parts = {t: 0 for t in COLUMNS}
        self._last_flush_wall = time.time()
        # per topic, sender and DDS writer: samples and their sequence numbers
        self._counts: dict[str, dict[tuple[tuple[str, int], int], int]] = {t: defaultdict(int) for t in COLUMNS}
        self._seqs: dict[str, dict[tuple[tuple[str, int], int], set]] = {t: defaultdict(set) for t in COLUMNS}
        self._genuine: dict[str, dict[tuple[str, int], Optional[int]]] = {}

    def add(self, topic: str, msg: Any, info: Any, size: int, recv_ns: int) -> None:
        cols = self._cols[topic]
        for name, _, get in COLUMNS[topic]:
            cols[name].append(get(msg, info, size, recv_ns))
        key = (SENDER[topic](msg), info.publication_handle)
        self._counts[topic][key] += 1
        self._seqs[topic][key].add(msg.seq)
        if len(cols["k"]) >= self.batch_rows:
            self._flush(topic)
        elif recv_ns * 1e-9 - self._last_flush_wall >= self.flush_s:
            self.flush()

    def tick(self) -> None:
        """Flush if ``flush_s`` passed since the last flush (the recorder's idle loop calls this)."""
        if time.time() - self._last_flush_wall >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Write every topic's pending rows as part files now."""
        for topic in COLUMNS:
            self._flush(topic)
        self._last_flush_wall = time.time()

    def _schema(self, topic: str) -> pa.Schema:
        return pa.schema([(name, typ) for name, typ, _ in COLUMNS[topic]])

    def _flush(self, topic: str) -> None:
        cols = self._cols[topic]
        if not cols["k"]:
            return
        table = pa.table({name: pa.array(cols[name], type=typ) for name, typ, _ in COLUMNS[topic]},
                         schema=self._schema(topic))
        self._parts[topic] += 1
        part = self.out_dir / f"samples_{topic}.part-{self._parts[topic]:06d}.parquet"
        tmp = part.with_name(part.name + ".tmp")
        pq.write_table(table, tmp)
        tmp.replace(part)  # a part is whole or absent
        for v in cols.values():
            v.clear()

    def close(self) -> dict[str, Path]:
        """Write what is left and join the parts; returns file name -> path of every topic's file."""
        self.flush()
        out = merge_parts(self.out_dir)
        for topic in COLUMNS:  # a topic nobody published still gets its (empty) file
            target = self.out_dir / samples_file(topic)
            if not target.is_file():
                pq.write_table(self._schema(topic).empty_table(), target)
            out[target.name] = target
        return out

    def _writers_of(self, topic: str) -> dict[tuple[str, int], dict[int, int]]:
        """sender -> {writer handle: samples}."""
        out: dict[tuple[str, int], dict[int, int]] = defaultdict(dict)
        for (sender, writer), n in self._counts[topic].items():
            out[sender][writer] = n
        return out

    def genuine_writers(self, reports: dict[tuple[str, int], dict]) -> dict[str, dict[tuple[str, int], int]]:
        """Per topic and sender of the run (a process that reported), the DDS writer that is the sender's
        own: the one whose samples number what the sender reports it published (else the one with the
        most). Every other writer, and every sample of a sender that is not a process of the run, is a
        stranger's."""
        out: dict[str, dict[tuple[str, int], int]] = {}
        for topic in COLUMNS:
            per = out[topic] = {}
            for sender, writers in self._writers_of(topic).items():
                if sender not in reports:
                    continue
                published = reports.get(sender, {}).get("published", {}).get(topic)
                match = [w for w, n in writers.items() if n == published]
                per[sender] = match[0] if match else max(writers, key=writers.get)
        return out

    def summary(self, reports: dict[tuple[str, int], dict]) -> dict:
        """Per topic and sender: received (from its own writer), published (the sender's count), gaps,
        and samples from other writers (``foreign``: a stranger's); ``missed`` lists the shortfalls."""
        out: dict[str, Any] = {"topics": {}, "missed": [], "foreign_samples": 0}
        genuine = self.genuine_writers(reports)
        for topic in COLUMNS:
            per: dict[str, dict] = {}
            writers = self._writers_of(topic)
            senders = set(writers) | {key for key, rep in reports.items() if topic in rep.get("published", {})}
            for key in sorted(senders):
                own = genuine[topic].get(key)
                got = writers.get(key, {}).get(own, 0)
                foreign = sum(n for w, n in writers.get(key, {}).items() if w != own)
                seqs = self._seqs[topic].get((key, own), set())
                published = reports.get(key, {}).get("published", {}).get(topic)
                gaps = (max(seqs) + 1 - len(seqs)) if seqs else 0
                entry = {"received": got, "published": published, "seq_gaps": gaps, "foreign": foreign}
                per[f"{key[0]}{key[1] if key[0] != 'sim' else ''}"] = entry
                out["foreign_samples"] += foreign
                if (published is not None and got < published) or gaps > 0:
                    out["missed"].append({"topic": topic, "sender": f"{key[0]} {key[1]}", **entry})
            out["topics"][topic] = per
        out["complete_capture"] = not out["missed"]
        return out

    def separate_foreign(self, files: dict[str, Path], reports: dict[tuple[str, int], dict]) -> dict[str, Path]:
        """Move every stranger's sample out of the sample files into ``samples_foreign_<topic>.parquet``,
        so the recorded run holds only what its own processes sent; returns the files now written."""
        genuine = self.genuine_writers(reports)
        out = dict(files)
        for topic in COLUMNS:
            path = files.get(samples_file(topic))
            if path is None or not path.is_file():
                continue
            table = pq.read_table(path)
            keep = _genuine_mask(table, topic, genuine[topic])
            if keep.all():
                continue
            foreign_path = self.out_dir / f"samples_foreign_{topic}.parquet"
            pq.write_table(table.filter(pa.array(~keep)), foreign_path)
            pq.write_table(table.filter(pa.array(keep)), path)
            out[foreign_path.name] = foreign_path
        return out


def _genuine_mask(table: pa.Table, topic: str, genuine: dict[tuple[str, int], int]) -> np.ndarray:
    """Rows of a sample table sent by each sender's own writer."""
    writers = table.column("writer").to_numpy()
    if topic == "pose":
        own = genuine.get(("sim", 0))
        return writers == own
    ids = table.column("sender" if topic == "candidate" else "robot").to_numpy()
    keep = np.zeros(len(ids), dtype=bool)
    for (_, i), w in genuine.items():
        keep |= (ids == i) & (writers == w)
    return keep


def assemble_record(s, reports: dict[tuple[str, int], dict], error: Optional[str] = None):
    """One :class:`cosim.record.RunRecord` from the final reports of the simulator and agents."""
    from cosim.record import RunRecord

    rec = RunRecord.empty(s)
    sim = reports.get(("sim", 0))
    errors = [error] if error else []
    if sim is None:
        errors.append("no report from the simulator")
    else:
        try:
            kk = int(sim.get("steps_done", 0))
            if not 0 <= kk <= s.steps:
                raise ValueError(f"steps_done={kk} outside 0..{s.steps}")
            if kk:
                rec.poses[: kk + 1] = np.array(sim["poses"], dtype=float).reshape(kk + 1, s.n, 3)
                rec.inputs[:kk] = np.array(sim["inputs"], dtype=float).reshape(kk, s.n, 2)
                rec.costs[:kk] = np.array(sim["costs"], dtype=float).reshape(kk, s.n)
            elif sim.get("poses"):
                rec.poses[0] = np.array(sim["poses"][0], dtype=float)
        except (KeyError, TypeError, ValueError) as err:  # a malformed report: the run's data is not in it
            kk = 0
            errors.append(f"the simulator's report is malformed ({err})")
        rec.steps_done = kk
        rec.wall_time_s = float(sim.get("wall_time_s", 0.0))
        rec.rejected_inputs = dict(sim.get("rejected_inputs", {}))
        if sim.get("error"):
            errors.append(f"simulator: {sim['error']}")
    agents = []
    for i in range(s.n):
        rep = reports.get(("agent", i))
        if rep is None:
            errors.append(f"no report from agent {i}")
            continue
        agents.append(rep)
        if rep.get("error"):
            errors.append(f"agent {i}: {rep['error']}")
        rec.payload_bytes_per_message = rep.get("payload_bytes", rec.payload_bytes_per_message)
    rec.agents = agents
    medium = reports.get(("medium", 0))
    if medium is not None:
        rec.network = medium.get("network")
        if medium.get("error"):
            errors.append(f"medium relay: {medium['error']}")
    if errors:
        rec.error = "; ".join(dict.fromkeys(errors))
    return rec
