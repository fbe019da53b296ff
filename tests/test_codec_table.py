"""The codec-table experiment: its task set and its table, on fabricated run results (no runs)."""

from __future__ import annotations

import csv

from cosim.config import validate_scenario
from cosim.experiments.codec_table import CodecRow, summarise, task_docs, write_outputs


def test_tasks_are_the_paper_example_and_ten_seeded_random_tasks():
    docs = task_docs(10)
    assert len(docs) == 11 and docs[0]["name"] == "paper_example_n2"
    scenarios = [validate_scenario(d) for d in docs]
    assert all(type(s.plant).__name__ == "ExactPlantSettings" for s in scenarios)
    assert [s.n for s in scenarios[1:]] == [2, 3, 4, 2, 3, 4, 2, 3, 4, 2]
    assert all(s.duration_s == 200.0 for s in scenarios)
    for s in scenarios[1:]:
        g = s.formation.goal
        assert abs(g.x) <= 20 and abs(g.y) <= 20 and abs(g.theta) <= 3.1416
    assert task_docs(10)[3] == docs[3]  # seeded


def test_table_summarises_each_codec_over_the_tasks(tmp_path):
    docs = [{"name": "paper_example_n2"}, {"name": "a"}, {"name": "b"}, {"name": "c"}]
    rows = [CodecRow("pca 5", "pca", {"name": "pca", "dtype": "float16"}, 5)]
    runs = [{"codec": "pca 5", "family": "pca", "dtype": "float16", "code_length": 5, "task": d["name"],
             "complete": True, "final_cost": c, "payload_bytes": 10, "rejected": 0, "time_to_1e-08": 30.0}
            for d, c in zip(docs, [1e-12, 3e-16, 1e-16, 2e-16])]
    (t,) = summarise(rows, runs, docs)
    assert t["paper_example_final_cost"] == 1e-12 and t["random_median_final_cost"] == 2e-16
    assert (t["random_min_final_cost"], t["random_max_final_cost"]) == (1e-16, 3e-16)
    write_outputs(tmp_path, [t], runs)
    assert "| pca 5 | float16 | 10 | 1.00e-12 | 30.0 | 2.00e-16 |" in (tmp_path / "table.md").read_text()
    assert len(list(csv.DictReader((tmp_path / "runs.csv").open()))) == 4
