"""The lossless lock-step loop (cosim/engines/lossless.py) against the event-driven engine it replaces.

The reference is the in-process engine's event-driven path (bus, policies, gate), which
the DDS engine reproduces bit for bit on a lossless network: on every run the loop takes,
trajectories, inputs, costs and every counter of the summary must be the same.
"""

from __future__ import annotations

import copy
import hashlib
import math

import numpy as np
import pytest

from agents.costfn import CompiledCost
from agents.formation import FormationTask
from agents.optimizer import EPS, DistributedOptimizer
from agents.settings import ControllerSettings, Weights
from cosim.config import load_scenario, validate_scenario
from cosim.engines import inproc, lossless
from cosim.tasks import circle_offsets, random_task


def digest(rec) -> str:
    h = hashlib.sha256()
    for a in (rec.poses, rec.inputs, rec.costs):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


def comparable(rec) -> dict:
    """The summary without what the host's clock decides."""
    sm = copy.deepcopy(rec.summary())
    for key in ("wall_time_s", "real_time_factor"):
        sm.pop(key)
    for a in sm["agents"]:
        a.pop("wall_time_s")
    return sm


@pytest.fixture
def paths(monkeypatch):
    """Counts of how the runs went: through the lossless loop, back to the event-driven path."""
    seen = {"lossless": 0, "event_driven": 0}
    real_run, real_event = lossless.LosslessLoop.run, inproc._run_event_driven

    def run(self, progress=None):
        seen["lossless"] += 1
        return real_run(self, progress)

    def event(*args):
        seen["event_driven"] += 1
        return real_event(*args)

    monkeypatch.setattr(lossless.LosslessLoop, "run", run)
    monkeypatch.setattr(inproc, "_run_event_driven", event)
    return seen


def task(seed: int, n: int, duration_s: float, **sections) -> dict:
    doc = random_task(seed, n, duration_s=duration_s)
    doc["plant"] = {"model": "exact_unicycle"}
    doc.update(sections)
    return doc


CASES = {
    # the exact codec: one C call per step, one direction and one check for the formation
    "paper example, identity": "paper",
    "paper example, its FMU plant": "paper fmu",
    "N = 6, identity": task(3, 6, 30.0),
    "N = 3, identity, no-wait": task(2, 3, 20.0, policy={"name": "no-wait"}),
    # lossy codecs: every agent its own view, each check of its own
    "N = 3, autoencoder": task(1, 3, 30.0, codec={"name": "autoencoder"}),
    "N = 4, PCA": task(4, 4, 25.0, codec={"name": "pca"}),
    "N = 2, float16": task(5, 2, 40.0, codec={"name": "identity", "dtype": "float16"}),
}


def scenario(doc):
    if doc == "paper":
        return load_scenario("paper_example_n2", ["plant={model: exact_unicycle}", "duration_s=60"])
    if doc == "paper fmu":  # the shipped scenario as it is: the Unicycle FMU stepped by fmpy
        return load_scenario("paper_example_n2", ["duration_s=20"])
    return validate_scenario(doc)


@pytest.mark.parametrize("case", list(CASES))
def test_the_lossless_loop_is_the_event_driven_run_bit_for_bit(case, paths):
    s = scenario(CASES[case])
    assert lossless.applies(s)
    reference = inproc._run_event_driven(s, None, None)
    rec = inproc.run_inproc(s)
    assert paths == {"lossless": 1, "event_driven": 1}  # the reference's, and none for the run
    assert rec.complete and reference.complete
    assert digest(rec) == digest(reference)
    assert comparable(rec) == comparable(reference)
    assert rec.summary()["received_fraction"] == 1.0


def test_a_candidate_the_gate_refuses_sends_the_run_back_to_the_event_driven_path(paths):
    # Armijo steps of up to 60 x ν put the first candidates far outside the box: the gate refuses
    # them (out_of_bounds), which the lossless loop does not model, so the run is redone event-driven
    for codec in ({"name": "identity"}, {"name": "identity", "dtype": "float16"}):  # the C and the Python loop
        s = validate_scenario(task(6, 2, 5.0, codec=codec, controller={"alpha_bar": 60.0}))
        reference = inproc._run_event_driven(s, None, None)
        before = dict(paths)
        rec = inproc.run_inproc(s)
        assert paths["lossless"] == before["lossless"] + 1 and paths["event_driven"] == before["event_driven"] + 1
        assert rec.summary()["agents"][0]["rejected_by"].get("out_of_bounds", 0) > 0
        assert digest(rec) == digest(reference) and comparable(rec) == comparable(reference)


def test_only_ideal_lock_step_runs_take_the_lossless_loop():
    base = task(0, 2, 10.0)
    assert lossless.applies(validate_scenario(base))
    assert not lossless.applies(validate_scenario({**base, "network": "lab_wifi"}))
    assert not lossless.applies(validate_scenario({**base, "pacing": "realtime-wait"}))


def test_the_warm_start_in_c_shifts_the_view_and_binds_the_rounding_level():
    """dmpc_start_step against eq. 21 written in numpy."""
    c, n = ControllerSettings(), 3
    cost = CompiledCost(n, c.horizon, c.dt, c.cost_variant,
                        FormationTask((0.0, 0.0, 0.0), circle_offsets(n)).cost_parameters(Weights(), c.cost_scale))
    opt = DistributedOptimizer(0, n, cost, c)
    rng = np.random.default_rng(7)
    z = np.column_stack([rng.uniform(-9, 9, (n, 2)), rng.uniform(-3, 3, n)])
    opt.start_step(z)
    upper = np.array([c.bounds.v[1], c.bounds.omega[1]])
    np.testing.assert_array_equal(opt.view, np.broadcast_to(c.initial_guess_fraction * upper, opt.view.shape))
    view = rng.uniform(-0.1, 0.1, opt.view.shape)
    opt.view[:] = view
    z2 = z[::-1].copy()
    z2[1, 0] = -40.0  # the largest |z| is this one
    opt.start_step(z2)
    shifted = np.concatenate([view[:, 1:], np.zeros((n, 1, 2))], axis=1)
    np.testing.assert_array_equal(opt.view, shifted)
    np.testing.assert_array_equal(cost._z0, z2.ravel())
    p = cost.parameters
    assert opt.iteration.rounding == EPS * math.sqrt(p.scale * p.q[1]) * 40.0
