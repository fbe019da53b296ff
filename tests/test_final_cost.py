"""The section 5.1 experiments: final-cost table and terminal-deviation CDF (their --quick variants, real runs)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from cosim.cli import main
from cosim.experiments import final_cost, terminal_cdf


def _csv(path):
    with path.open() as f:
        return list(csv.DictReader(f))


def test_the_full_task_set_is_the_papers():
    """200 tasks, 40 per N = 2..6, T by N, centre start and goal uniform in [-20, 20)² × [-π, π) (section 5.1)."""
    docs = final_cost.FULL.docs()
    sizes = [len(d["robots"]) for d in docs]
    assert len(docs) == 200 and all(sizes.count(n) == 40 for n in range(2, 7))
    assert {len(d["robots"]): d["duration_s"] for d in docs} == {2: 200, 3: 200, 4: 200, 5: 300, 6: 450}
    assert len({d["seed"] for d in docs}) == 200
    starts = np.array([np.mean([[r["x"], r["y"]] for r in d["robots"]], axis=0) for d in docs])
    goals = np.array([[d["formation"]["goal"][k] for k in ("x", "y", "theta")] for d in docs])
    assert np.all(np.abs(starts) < 20.0) and np.all(goals[:, :2] >= -20.0) and np.all(goals[:, :2] < 20.0)
    assert np.all(goals[:, 2] >= -math.pi) and np.all(goals[:, 2] < math.pi)
    # uniform, not clustered: each quadrant of the region holds about a quarter of the 200 goals
    quadrants = np.bincount((goals[:, 0] >= 0) * 2 + (goals[:, 1] >= 0), minlength=4)
    assert quadrants.min() > 30
    for d in docs:  # the consistency condition (eq. 7): the offsets sum to zero
        assert np.allclose(np.sum(d["formation"]["offsets"], axis=0), 0.0, atol=1e-12)


def test_terminal_tasks_have_heading_zero_on_the_small_region():
    docs = terminal_cdf.FULL.docs()
    assert len(docs) == 120 and sorted({len(d["robots"]) for d in docs}) == [2, 3, 4]
    goals = np.array([[d["formation"]["goal"][k] for k in ("x", "y", "theta")] for d in docs])
    assert np.all(goals[:, 2] == 0.0) and np.all(np.abs(goals[:, :2]) <= 2.0)
    assert {d["duration_s"] for d in docs} == {300.0}
    assert not {d["seed"] for d in docs} & {d["seed"] for d in final_cost.FULL.docs()}


def test_frame_deviation_rotates_into_the_desired_heading_frame():
    """θ̂_d = π/2: the R frame's y axis is the inertial -x axis, so an x error is lateral."""
    doc = {"formation": {"goal": {"x": 1.0, "y": 2.0, "theta": math.pi / 2}, "offsets": [[0.5, 0.0], [-0.5, 0.0]]}}
    goal = np.array([[1.0, 2.5, 0.0], [1.0, 1.5, 0.0]])  # offsets rotated by π/2 about the goal centre
    z = goal + np.array([[3e-6, 0.0, 0.0], [0.0, -7e-6, 0.0]])
    dev = terminal_cdf.frame_deviation(z, doc)
    np.testing.assert_allclose(dev, [[0.0, 3e-6], [7e-6, 0.0]], atol=1e-15)


def test_empirical_cdf_counts_values_at_or_below():
    x, f = terminal_cdf.empirical_cdf(np.array([3.0, 1.0, 2.0, 2.0]))
    assert list(x) == [1.0, 2.0, 2.0, 3.0] and list(f) == [0.25, 0.5, 0.75, 1.0]


@pytest.fixture(scope="module")
def final_cost_quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("fc") / "final_cost"
    assert main(["experiment", "final-cost", "--quick", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_quick_final_cost_table_has_every_codec_and_n_and_fc_converges(final_cost_quick, capsys):
    out = final_cost_quick
    assert {p.name for p in out.iterdir()} >= {"table.md", "table.csv", "runs.csv", "meta.json", "cost.png",
                                                "trajectories.png", "final_costs.png"}
    runs, table = _csv(out / "runs.csv"), _csv(out / "table.csv")
    assert {(r["codec"], r["n"]) for r in table} == {(c, n) for c in final_cost.CODECS for n in ("2", "3", "all")}
    assert len(runs) == 2 * len(final_cost.CODECS) and all(r["complete"] == "True" for r in runs)
    by = {(r["codec"], r["n"]): r for r in runs}
    for n in ("2", "3"):
        assert float(by["FC", n]["final_cost"]) <= 1e-12
        assert float(by["RC autoencoder (zero-exact)", n]["final_cost"]) <= 1e-12
        assert float(by["RC autoencoder (paper)", n]["final_cost"]) <= 4.4e-9  # the paper's own highest
        assert by["FC", n]["bytes_per_message"] == "320"  # 2 × H = 40 float64 values
        assert by["RC autoencoder (paper)", n]["bytes_per_message"] == "80"  # 10 float64 values
    fc_all = next(r for r in table if r["codec"] == "FC" and r["n"] == "all")
    costs = [float(r["final_cost"]) for r in runs if r["codec"] == "FC"]
    assert float(fc_all["average"]) == pytest.approx(np.mean(costs), rel=1e-12)
    assert float(fc_all["highest"]) == max(costs) and float(fc_all["paper_average"]) == 2.5709e-15
    md = (out / "table.md").read_text()
    assert "| FC | average | ≤ 1e-15 |" in md and md.count("PASS") + md.count("FAIL") == len(final_cost.STANDARDS)
    assert json.loads((out / "meta.json").read_text())["wall_time_s"] > 0


@pytest.mark.slow
def test_quick_terminal_cdf_is_a_distribution_and_fc_meets_the_bound(tmp_path):
    out = tmp_path / "terminal_cdf"
    assert main(["experiment", "terminal-cdf", "--quick", "--out", str(out)]) == 0
    rows, table = _csv(out / "deviations.csv"), _csv(out / "table.csv")
    assert (out / "cdf.png").stat().st_size > 10_000
    assert len(rows) == (2 + 3) * len(terminal_cdf.CODECS)  # every robot of the N = 2 and N = 3 task, per codec
    for codec in terminal_cdf.CODECS:
        dev = [float(r["y_deviation_m"]) for r in rows if r["codec"] == codec]
        x, f = terminal_cdf.empirical_cdf(dev)
        assert np.all(np.diff(x) >= 0) and np.all(np.diff(f) > 0) and f[-1] == 1.0
    verdict = {t["codec"]: t for t in table}
    for codec in terminal_cdf.STANDARD_CODECS:
        assert verdict[codec]["standard"] == "PASS" and float(verdict[codec]["max_m"]) <= 1e-4
    assert "PASS" in (out / "table.md").read_text()


@pytest.mark.parametrize("argv, field", [(["--sizes", "1,2"], "--sizes"), (["--sizes", "2,x"], "--sizes"),
                                         (["--per-n", "0"], "--per-n"), (["--per-n", "101"], "--per-n")])
def test_bad_task_options_are_refused_with_exit_2(tmp_path, capsys, argv, field):
    assert main(["experiment", "terminal-cdf", *argv, "--out", str(tmp_path / "x")]) == 2
    assert field in capsys.readouterr().err and not (tmp_path / "x").exists()
