"""The compiled J against a plain-numpy J, and ∇J against central finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.costfn import CompiledCost
from agents.formation import FormationTask, reference_cost
from agents.settings import Weights
from cosim.tasks import circle_offsets

H, DT = 20, 0.25


def make(n: int, variant: str = "next_state", scale: float = 1.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    goal = (*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi))
    task = FormationTask(goal, circle_offsets(n, 1.0, rng.uniform(0, 6)))
    p = task.cost_parameters(Weights(), scale)
    return CompiledCost(n, H, DT, variant, p), p


def random_point(rng, n):
    z = np.column_stack([rng.uniform(-6, 6, (n, 2)), rng.uniform(-4, 4, n)])
    u = np.column_stack([rng.uniform(-0.4, 0.4, n * H), rng.uniform(-0.39, 0.39, n * H)])
    return z, u.reshape(n, H, 2)


@pytest.mark.parametrize("variant", ["next_state", "current_state"])
@pytest.mark.parametrize("n", [2, 3])
def test_compiled_cost_equals_numpy_reference(n, variant):
    cost, p = make(n, variant)
    rng = np.random.default_rng(1)
    for _ in range(5):
        z, u = random_point(rng, n)
        cost.set_state(z)
        ref = reference_cost(z, u, p, DT, variant)
        assert cost.value(u) == pytest.approx(ref, rel=1e-12)
        j, _ = cost.value_and_gradient(u)
        assert j == pytest.approx(ref, rel=1e-12)


def test_zero_cost_exactly_at_the_goal_with_zero_inputs():
    rng = np.random.default_rng(3)
    goal = (*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi))
    task = FormationTask(goal, circle_offsets(3, 1.0, 0.3))
    cost = CompiledCost(3, H, DT, "next_state", task.cost_parameters(Weights()))
    cost.set_state(task.desired_poses())
    assert cost.value(np.zeros((3, H, 2))) == pytest.approx(0.0, abs=1e-25)
    assert cost.value(np.full((3, H, 2), 0.01)) > 0.0


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.sampled_from([2, 3]))
def test_gradient_matches_central_differences(seed, n):
    cost, _ = _COSTS[n]
    rng = np.random.default_rng(seed)
    z, u = random_point(rng, n)
    cost.set_state(z)
    _, g = cost.value_and_gradient(u)
    g = g.copy()
    fd = np.empty_like(u)
    for idx in np.ndindex(u.shape):
        h = 1e-6 * max(1.0, abs(u[idx]))
        up, dn = u.copy(), u.copy()
        up[idx] += h
        dn[idx] -= h
        fd[idx] = (cost.value(up) - cost.value(dn)) / (2 * h)
    rel = np.linalg.norm(g - fd) / np.linalg.norm(fd)
    assert rel <= 1e-6


_COSTS = {n: make(n, seed=10 + n) for n in (2, 3)}


def test_cache_reuses_the_compiled_library(tmp_path, monkeypatch):
    from agents import costfn

    monkeypatch.setenv("DMPC_CACHE_DIR", str(tmp_path))
    first = costfn.build_library(2, 5, 0.5, "next_state")
    stamp = first.stat().st_mtime_ns
    assert costfn.build_library(2, 5, 0.5, "next_state") == first
    assert first.stat().st_mtime_ns == stamp
    assert costfn.build_library(2, 5, 0.25, "next_state") != first  # δt is part of the key


def test_wrong_parameter_length_is_refused():
    with pytest.raises(ValueError, match="cost parameters"):
        CompiledCost(2, H, DT, "next_state", np.zeros(3))


@pytest.mark.parametrize("n", [2, 3])
def test_convex_check_costs_equal_separate_evaluations(n):
    cost, _ = make(n, seed=20 + n)
    rng = np.random.default_rng(5)
    z, u = random_point(rng, n)
    gamma = rng.normal(0.0, 0.05, u.shape)
    w = rng.dirichlet(np.ones(n))
    cost.set_state(z)
    expected = []
    for j in range(n):
        single = u.copy()
        single[j] += gamma[j]
        expected.append(cost.value(single))
    expected.append(cost.value(u + w[:, None, None] * gamma))
    np.testing.assert_allclose(cost.convex_costs(u, gamma, w), expected, rtol=1e-13)
