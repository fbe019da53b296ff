"""The compiled J against J written out by hand from eq. 4-12, and ∇J against central differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.costfn import CompiledCost
from agents.formation import FormationTask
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


def hand_cost(z0, u, goal, offsets, q, r, dt, variant):
    """J of eq. 12 written out from the paper, robot by robot and step by step (no formation.py).

    Forward Euler x' = x + δt v cos θ, y' = y + δt v sin θ, θ' = θ + δt ω; the R frame is the
    inertial frame turned by θ̂_d (eq. 5); the output is the centre and the positions relative
    to it (eq. 4); the stage cost is eq. 8-11 with exponents 4, 2, 4 and 4, 4 on the inputs.
    """
    (gx, gy, th_d), n, horizon = goal, len(z0), len(u[0])
    c, s = math.cos(th_d), math.sin(th_d)
    xd, yd = c * gx + s * gy, -s * gx + c * gy
    poses = [[tuple(z0[i])] for i in range(n)]
    for i in range(n):
        for v, w in u[i]:
            x, y, th = poses[i][-1]
            poses[i].append((x + dt * v * math.cos(th), y + dt * v * math.sin(th), th + dt * w))
    total = 0.0
    for k in range(horizon):
        kz = k + 1 if variant == "next_state" else k
        xr = [c * poses[i][kz][0] + s * poses[i][kz][1] for i in range(n)]
        yr = [-s * poses[i][kz][0] + c * poses[i][kz][1] for i in range(n)]
        th = [poses[i][kz][2] for i in range(n)]
        cx, cy, cth = sum(xr) / n, sum(yr) / n, sum(th) / n
        total += q[0] * (cx - xd) ** 4 + q[1] * (cy - yd) ** 2 + q[2] * (cth - th_d) ** 4
        for j in range(n):
            total += q[0] * (xr[j] - cx - offsets[j][0]) ** 4 + q[1] * (yr[j] - cy - offsets[j][1]) ** 2
            total += q[2] * (th[j] - th_d) ** 4 + r[0] * u[j][k][0] ** 4 + r[1] * u[j][k][1] ** 4
    return total


@pytest.mark.parametrize("variant", ["next_state", "current_state"])
@pytest.mark.parametrize("n", [2, 3])
def test_compiled_cost_equals_the_hand_derivation(n, variant):
    rng = np.random.default_rng(1)
    goal = (*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi))
    task = FormationTask(goal, circle_offsets(n, 1.0, rng.uniform(0, 6)))
    w = Weights(q=(1.3, 4.0, 0.2), r=(0.3, 0.07))
    cost = CompiledCost(n, H, DT, variant, task.cost_parameters(w, 1.0))
    for _ in range(4):
        z, u = random_point(rng, n)
        cost.set_state(z)
        ref = hand_cost(z, u.tolist(), goal, task.offsets.tolist(), w.q, w.r, DT, variant)
        assert cost.value(u) == pytest.approx(ref, rel=1e-12)
        j, _ = cost.value_and_gradient(u)
        assert j == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("variant, expected", [
    # z1: robot 0 at (-0.9, 0, 0.05), robot 1 stays at (1, 0.2, 0); centre (0.05, 0.1, 0.025);
    # relative (-0.95, -0.1), (0.95, 0.1); errors to the offsets (∓1, 0): ±0.05 in x, ∓0.1 in y
    ("next_state", 0.05**4 + 5 * 0.1**2 + 0.1 * 0.025**4 + 2 * (0.05**4 + 5 * 0.1**2) + 0.1 * 0.05**4
     + 0.125 * 0.2**4 + 0.0125 * 0.1**4),
    # z0: centre (0, 0.1, 0); relative (-1, -0.1), (1, 0.1): only the y errors 0.1 (three of them)
    ("current_state", 3 * 5 * 0.1**2 + 0.125 * 0.2**4 + 0.0125 * 0.1**4),
])
def test_cost_of_one_step_computed_by_hand(variant, expected):
    task = FormationTask((0.0, 0.0, 0.0), np.array([[-1.0, 0.0], [1.0, 0.0]]))
    cost = CompiledCost(2, 1, 0.5, variant, task.cost_parameters(Weights(), 1.0))
    cost.set_state(np.array([[-1.0, 0.0, 0.0], [1.0, 0.2, 0.0]]))
    u = np.array([[[0.2, 0.1]], [[0.0, 0.0]]])  # robot 0 drives 0.1 m along x and turns 0.05 rad
    assert cost.value(u) == pytest.approx(expected, rel=1e-14)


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


def test_cache_reuses_the_compiled_library(tmp_path, monkeypatch, capfd):
    from agents import costfn

    monkeypatch.setenv("DMPC_CACHE_DIR", str(tmp_path))
    first = costfn.build_library(2, 5, 0.5, "next_state")
    said = capfd.readouterr().err  # a compile says what it does (it can take minutes), a cache hit is silent
    assert "compiling J and its gradient for N = 2, H = 5" in said and "compiled the cost in" in said
    stamp = first.stat().st_mtime_ns
    assert costfn.build_library(2, 5, 0.5, "next_state") == first
    assert first.stat().st_mtime_ns == stamp and capfd.readouterr().err == ""
    assert not [p for p in first.parent.iterdir() if p.is_dir()]  # no temp directory left behind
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
    costs = cost.convex_costs(u, gamma, w)
    np.testing.assert_allclose(costs, expected, rtol=1e-13)
    # the same arithmetic on the same inputs: the optimizer reuses J̃(ũ_k) when one direction is left
    assert costs[:n].tolist() == expected[:n]
