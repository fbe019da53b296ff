"""Sweeps (docs/sweeps.md): the local pool and a Dask LocalCluster give one table; resume; error rows;
plots; codec pick."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from cosim.cli import main as dmpc
from cosim.sweeps import run as sweep_run
from cosim.sweeps.pick import pick
from cosim.sweeps.plot import cell_means, plot_sweep
from cosim.sweeps.spec import SweepSpec, points
from tests.conftest import scenario_doc

#: the paper example, 5 s on the exact plant: a run takes well under a second
SHORT = ["duration_s=5", "plant={model: exact_unicycle}"]
GRID = {"codec.dtype": ["float64", "float16"], "controller.iterations": [1, 2]}


@pytest.fixture
def base(tmp_path) -> Path:
    path = tmp_path / "base.yaml"
    path.write_text(yaml.safe_dump(scenario_doc("paper_example_n2")))
    return path


def _spec(grid=GRID, set=SHORT, **kw) -> SweepSpec:
    return SweepSpec(name="t", base="paper_example_n2", set=set, grid=grid, **kw)


def _comparable(table: pd.DataFrame) -> pd.DataFrame:
    """The table without what depends on the machine's speed."""
    timing = [c for c in table if "wall_time" in c or "real_time_factor" in c or "round_ms" in c]
    return table.drop(columns=timing).sort_values("run", ignore_index=True)


def test_local_pool_and_dask_local_cluster_give_the_same_table(tmp_path, base):
    grid = [f"--grid=codec.dtype={','.join(GRID['codec.dtype'])}", "--grid=controller.iterations=1,2"]
    argv = ["sweep", str(base), *grid, *(f"--set={s}" for s in SHORT), "--workers", "2"]
    assert dmpc(argv + ["--out", str(tmp_path / "pool")]) == 0
    assert dmpc(argv + ["--out", str(tmp_path / "dask"), "--cluster", "local:2"]) == 0
    pool = pd.read_parquet(tmp_path / "pool" / "table.parquet")
    dask = pd.read_parquet(tmp_path / "dask" / "table.parquet")
    assert len(pool) == 4 and pool["error"].isna().all() and pool["complete"].all()
    # the grid columns hold the grid: its Cartesian product, once each
    assert sorted(zip(pool["codec.dtype"], pool["controller.iterations"])) == sorted(
        (d, p) for d in GRID["codec.dtype"] for p in GRID["controller.iterations"])
    # float16 codes are a quarter of the float64 bytes (40 values of 8 and 2 bytes)
    assert set(zip(pool["codec.dtype"], pool["payload_bytes_per_message"])) == {("float64", 320), ("float16", 80)}
    pd.testing.assert_frame_equal(_comparable(pool), _comparable(dask))


def test_resume_skips_finished_runs(tmp_path, monkeypatch):
    executed = []
    real = sweep_run._execute
    monkeypatch.setattr(sweep_run, "_execute", lambda s: executed.append(s) or real(s))
    spec = _spec()
    first = sweep_run.run_sweep(spec, points(spec, Path("paper_example_n2")), tmp_path / "s", workers=1)
    assert (first.ran, first.cached, len(executed)) == (4, 0, 4)
    again = sweep_run.run_sweep(spec, points(spec, Path("paper_example_n2")), tmp_path / "s", workers=1)
    assert (again.ran, again.cached, len(executed)) == (0, 4, 4)
    pd.testing.assert_frame_equal(_comparable(first.table), _comparable(again.table))
    wider = _spec(grid={**GRID, "controller.iterations": [1, 2, 3]})  # one more value: 2 new runs
    more = sweep_run.run_sweep(wider, points(wider, Path("paper_example_n2")), tmp_path / "s", workers=1)
    assert (more.ran, more.cached, len(executed)) == (2, 4, 6)
    assert len(list((tmp_path / "s" / "runs").glob("*.json"))) == 6


def test_a_failing_run_is_a_row_and_the_sweep_goes_on(tmp_path, monkeypatch):
    missing = tmp_path / "no_such_card.json"
    spec = _spec(grid={"codec.model": ["pca", str(missing)]}, set=SHORT + ["codec.name=pca"])
    res = sweep_run.run_sweep(spec, points(spec, Path("paper_example_n2")), tmp_path / "s", workers=1)
    ok, bad = res.table.iloc[0], res.table.iloc[1]
    assert ok["complete"] and pd.isna(ok["error"]) and ok["payload_bytes_per_message"] == 80  # PCA k=10 float64
    assert not bad["complete"] and not bad["success"] and str(missing) in bad["error"]
    assert dmpc(["sweep", str(tmp_path / "s" / "spec.yaml"), "--out", str(tmp_path / "s")]) == 1
    executed = []
    monkeypatch.setattr(sweep_run, "_execute", lambda s: executed.append(s) or (_ for _ in ()).throw(OSError))
    again = sweep_run.run_sweep(spec, points(spec, Path("paper_example_n2")), tmp_path / "s", workers=1)
    assert again.ran == 1 and len(executed) == 1  # the failed run is tried again, the finished one is not


def test_a_directory_dmpc_did_not_write_is_refused(tmp_path):
    (tmp_path / "mine.txt").write_text("user data")
    assert dmpc(["sweep", "paper_example_n2", "--grid", "seed=1,2", "--out", str(tmp_path)]) == 2
    assert (tmp_path / "mine.txt").read_text() == "user data"


def test_repeat_draws_distinct_seeds_per_point():
    pts = points(_spec(grid={"codec.dtype": ["float64", "float16"]}, repeat=3), Path("paper_example_n2"))
    seeds = [p.scenario.seed for p in pts]
    assert len(pts) == 6 and len(set(seeds[:3])) == 3 and seeds[:3] == seeds[3:]  # the same draws per point
    assert len({p.key for p in pts}) == 6


def _synthetic(tmp_path: Path) -> Path:
    """A sweep directory with a 2 x 3 grid and two seeds per cell, values known by construction."""
    rows = []
    for a in (1, 2):
        for b in ("x", "y", "z"):
            for seed in (0, 1):
                rows.append({"a": a, "b": b, "seed": seed, "final_cost": 10.0 ** -(a + seed),
                             "success": seed == 0 or b == "x", "error": None})
    pd.DataFrame(rows).to_parquet(tmp_path / "table.parquet")
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump({"grid": {"a": [1, 2], "b": ["x", "y", "z"]}}))
    return tmp_path


def test_cell_means_average_over_seeds(tmp_path):
    table = pd.read_parquet(_synthetic(tmp_path) / "table.parquet")
    means = cell_means(table, ["a", "b"], "final_cost")
    assert means[(2, "y")] == pytest.approx((1e-2 + 1e-3) / 2)
    success = cell_means(table, ["b", "a"], "success")
    assert success[("x", 1)] == 1.0 and success[("z", 2)] == 0.5


@pytest.mark.parametrize("y", [None, "a"])
def test_plot_writes_a_png(tmp_path, y):
    import matplotlib.image

    path = plot_sweep(_synthetic(tmp_path), "b", y, "success")
    assert path.suffix == ".png" and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(path)
    assert image.shape[0] > 200 and image.shape[1] > 200 and np.ptp(image[..., :3]) > 0.5  # not blank


def _messages(rows: list[tuple]) -> pd.DataFrame:
    cols = ["scenario.network.name", "scenario.policy.name", "scenario.codec.name", "scenario.codec.model",
            "code_length", "scenario.codec.dtype", "scenario.codec.bits", "payload_bytes_per_message",
            "final_cost", "complete", "error", "codec"]
    return pd.DataFrame(rows, columns=cols)


def test_codec_pick_names_the_smallest_message_whose_runs_all_meet_the_target():
    net, pol = "lab_wifi", "no-wait"
    ae = "configs/models/autoencoder.json"
    table = _messages([
        (net, pol, "identity", None, 40, "float64", 8, 320, 1e-15, True, None, "FC"),
        (net, pol, "identity", None, 40, "float64", 8, 320, 2e-15, True, None, "FC"),
        (net, pol, "autoencoder", ae, 10, "float64", 8, 80, 1e-11, True, None, "AE64"),
        (net, pol, "autoencoder", ae, 10, "float64", 8, 80, 3e-11, True, None, "AE64"),
        (net, pol, "autoencoder", ae, 10, "float16", 8, 20, 1e-11, True, None, "AE16"),
        (net, pol, "autoencoder", ae, 10, "float16", 8, 20, 5e-8, True, None, "AE16"),  # one run misses 1e-8
        (net, pol, "quantize", None, 40, "float64", 4, 20, 1e-9, False, "stopped", "Q4"),  # incomplete
        (net, pol, "quantize", None, 40, "float64", 4, 20, 1e-9, True, None, "Q4"),
        ("ideal", pol, "pca", None, 5, "float16", 8, 10, 1e-12, True, None, "PCA5"),  # another network
        (net, "wait", "pca", None, 5, "float16", 8, 10, 1e-12, True, None, "PCA5"),  # another policy
    ])
    choice, cands = pick(table, net, pol, 1e-8)
    assert choice["label"] == "AE64" and choice["bytes"] == 80 and choice["worst_final_cost"] == 3e-11
    assert list(cands["label"]) == ["AE64", "FC", "Q4", "AE16"]  # qualifying first, then by bytes, worst J
    choice, _ = pick(table, net, pol, 1e-7)  # now the float16 code's worst run is good enough
    assert choice["label"] == "AE16"
    assert pick(table, net, pol, 1e-16)[0] is None
    assert pick(table, "ideal", pol, 1e-8)[0]["label"] == "PCA5"


def test_codec_pick_reads_a_real_sweep(tmp_path, capsys):
    """A plain autoencoder maps u = 0 to D(E(0)) != 0, which holds the cost above rounding (the codec
    table's 30-epoch code-3 model: near 1e-8, results/codec_table/table.md), while full communication
    converges to rounding: with the target between them the pick is the 320-byte full message, with a
    target above both the 6-byte code."""
    model = Path(__file__).parents[1] / "results/codec_table/models/autoencoder_paper_c3.json"
    grid = {"codec": {"FC": {"codec.name": "identity"},
                      "AE": {"codec.name": "autoencoder", "codec.model": str(model), "codec.dtype": "float16"}}}
    spec = SweepSpec(name="t", base="paper_example_n2", grid=grid,
                     set=["duration_s=40", "plant={model: exact_unicycle}", "policy.name=no-wait"])
    res = sweep_run.run_sweep(spec, points(spec, Path("paper_example_n2")), tmp_path / "s", workers=2)
    fc, ae = (res.table.set_index("codec").loc[c, "final_cost"] for c in ("FC", "AE"))
    assert fc < 1e-3 * ae and ae > 1e-12
    md = tmp_path / "picks.md"
    argv = ["codec", "pick", "--sweep", str(tmp_path / "s"), "--network", "ideal", "--policy", "no-wait"]
    assert dmpc(argv + ["--target", str(float(np.sqrt(fc * ae))), "--md", str(md)]) == 0
    assert "identity, 40 values x float64 = 320 B" in md.read_text()
    assert dmpc(argv + ["--target", str(2 * ae), "--md", str(md)]) == 0  # its own table: replaced
    assert "autoencoder (autoencoder_paper_c3.json)" in md.read_text()
    mine = tmp_path / "mine.md"
    mine.write_text("my notes")
    assert dmpc(argv + ["--target", "1e-8", "--md", str(mine)]) == 2 and mine.read_text() == "my notes"
    assert dmpc(argv + ["--target", "1e-8", "--md", str(mine), "--force"]) == 0 and "smallest" in mine.read_text()
    capsys.readouterr()
    assert dmpc(argv + ["--target", str(2 * ae)]) == 0
    assert "autoencoder (autoencoder_paper_c3.json), 3 values x float16 = 6 B" in capsys.readouterr().out


def test_a_cached_row_is_the_json_of_its_run(tmp_path):
    spec = _spec(grid={"codec.dtype": ["float16"]})
    res = sweep_run.run_sweep(spec, points(spec, Path("paper_example_n2")), tmp_path / "s", workers=1)
    row = json.loads((tmp_path / "s" / "runs" / f"{res.table['run'][0]}.json").read_text())
    assert row["final_cost"] == res.table["final_cost"][0] and row["codec.dtype"] == "float16"


def test_a_retrained_model_under_the_same_name_is_not_taken_from_the_cache(tmp_path):
    """The cache key covers the model card's bytes (which carry the weights' SHA-256), not only its path."""
    import shutil

    from cosim.config import model_path, validate_scenario

    card = model_path(validate_scenario(scenario_doc("paper_example_n2", codec={"name": "autoencoder"})).codec)
    mine = tmp_path / "ae.json"
    shutil.copy(card, mine)
    shutil.copy(card.with_suffix(".npz"), tmp_path / "ae.npz")
    spec = _spec(grid={"codec.model": [str(mine)]}, set=SHORT + ["codec.name=autoencoder"])
    before = points(spec, Path("paper_example_n2"))[0].key
    assert points(spec, Path("paper_example_n2"))[0].key == before  # same files: same key
    doc = json.loads(mine.read_text())
    doc["weights_sha256"] = "0" * 64  # what a retraining changes in the card
    mine.write_text(json.dumps(doc))
    assert points(spec, Path("paper_example_n2"))[0].key != before
