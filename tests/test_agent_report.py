"""The agent report carries the optimizer's counters, among them ``unresolved`` (agents/report.py)."""

from cosim.config import load_scenario
from cosim.engines.inproc import run_inproc


def test_report_counts_searches_stopped_at_rounding_level():
    # the paper example converges to J ~ 1e-16: there no decrease is resolvable above J's rounding,
    # so over the 200 s some searches must stop as unresolved (at most one per iteration)
    s = load_scenario("paper_example_n2", ["plant={model: exact_unicycle}"])
    rec = run_inproc(s)
    assert rec.error is None and rec.costs[-1].sum() < 1e-14
    assert sum(a["unresolved"] for a in rec.agents) > 0
    for a in rec.agents:
        assert a["unresolved"] <= a["steps_run"] * s.controller.iterations
