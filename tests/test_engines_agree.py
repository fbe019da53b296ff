"""The two engines drive one network model (issue 9, item 1): on a lossy, rate-limited profile with one
seed, ``inproc`` (virtual time) and ``dds`` (processes, real DDS, the medium relay, wall clock)
agree on what the network did to the formation.

Both run the same loops and the same network; what differs is time: on DDS the
agents' computation and the host's scheduling take real time, which moves
deadlines and resends a little. Hence "within a few percent", and the final
cost (once both converged: T = 80 s) within an order of magnitude.
"""

from __future__ import annotations

import math

import pytest

from cosim.config import validate_scenario
from cosim.engines.dds import run_dds
from cosim.engines.inproc import run_inproc
from tests.conftest import scenario_doc

pytestmark = [pytest.mark.dds, pytest.mark.slow]

#: below this the cost is the rounding noise of its float64 evaluation
FLOOR = 1e-14

LOSSY_RATE_LIMITED = {
    "name": "lossy_rate_limited", "delay_ms": 3.0, "jitter_ms": 1.0, "topics": ["candidate"],
    "loss": {"model": "bernoulli", "rate": 0.08}, "queue_packets": 40, "mac_overhead_bytes": 38,
    "shared_medium": {"capacity_kbps": 2000.0, "airtime_overhead_us": 150.0},
}


def totals(sm: dict) -> dict:
    agents = sm["agents"]
    return {"received_fraction": sm["received_fraction"],
            "resends": sum(a["resends"] for a in agents),
            "deadline_misses": sum(a["deadline_misses"] for a in agents),
            "expected": sum(a["expected"] for a in agents)}


@pytest.mark.parametrize("policy", ["no-wait", "wait"])
def test_inproc_and_dds_agree_under_loss_and_a_rate_limit(policy):
    doc = scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"}, duration_s=80,
                       network=LOSSY_RATE_LIMITED, policy={"name": policy}, seed=5)
    a = run_inproc(validate_scenario(doc)).summary()
    b = run_dds(validate_scenario({**doc, "engine": "dds"})).summary()
    assert a["complete"] and b["complete"], (a["error"], b["error"])
    ta, tb = totals(a), totals(b)
    assert abs(ta["received_fraction"] - tb["received_fraction"]) <= 0.03, (ta, tb)
    assert ta["received_fraction"] < 0.99  # the network really was lossy
    # counts relative to the iterations awaited: a few percent of them
    for key in ("resends", "deadline_misses"):
        assert abs(ta[key] - tb[key]) <= 0.03 * ta["expected"] + 3, (key, ta, tb)
    # J below ~1e-14 is the rounding noise of the scaled cost (docs/algorithm.md): the same order there
    order = lambda c: math.log10(max(c, FLOOR))  # noqa: E731
    assert abs(order(a["final_cost"]) - order(b["final_cost"])) <= 1.0, (a["final_cost"], b["final_cost"])
    ta8, tb8 = a["time_to_cost_below"]["1e-08"], b["time_to_cost_below"]["1e-08"]
    assert abs(ta8 - tb8) <= 0.2 * ta8, (ta8, tb8)
    # one network model in both: the same share of the candidates lost on the links
    la, lb = a["network"]["topics"]["candidate"], b["network"]["topics"]["candidate"]
    assert abs(la["lost"] / la["packets"] - lb["lost"] / lb["packets"]) <= 0.02
