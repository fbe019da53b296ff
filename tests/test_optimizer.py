"""Algorithm 1: every iteration keeps the bounds and never increases J (Stewart et al. 2011)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.costfn import CompiledCost
from agents.formation import FormationTask
from agents.optimizer import DistributedOptimizer
from agents.settings import ControllerSettings, Weights
from cosim.tasks import circle_offsets

CTRL = ControllerSettings()
H = CTRL.horizon
LO = np.array([CTRL.bounds.v[0], CTRL.bounds.omega[0]])
HI = np.array([CTRL.bounds.v[1], CTRL.bounds.omega[1]])


def formation(n: int, seed: int):
    rng = np.random.default_rng(seed)
    task = FormationTask((*rng.uniform(-4, 4, 2), rng.uniform(-3, 3)), circle_offsets(n, 1.0, rng.uniform(0, 6)))
    params = task.cost_parameters(Weights(), CTRL.cost_scale)
    opts = [DistributedOptimizer(i, n, CompiledCost(n, H, CTRL.dt, CTRL.cost_variant, params), CTRL)
            for i in range(n)]
    z = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-3, 3, n)])
    view = rng.uniform(LO, HI, (n, H, 2))
    for o in opts:
        o.start_step(z)
        o.view[:] = view
    return opts, z


def iterate(opts, drop: set[int] = frozenset()):
    """One iteration of all agents with full communication, except senders in ``drop``."""
    cands = [o.propose() for o in opts]
    for o in opts:
        o.update({j: c for j, c in enumerate(cands) if j == o.i or j not in drop})
    return cands


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.sampled_from([2, 3, 4]))
def test_iterations_never_increase_the_cost_and_keep_the_bounds(seed, n):
    opts, _ = formation(n, seed)
    before = opts[0].cost.value(opts[0].view)
    for _ in range(4):
        cands = iterate(opts)
        after = opts[0].cost.value(opts[0].view)
        assert after <= before * (1 + 1e-12)
        before = after
        for c in cands:
            assert np.all(c >= LO - 1e-15) and np.all(c <= HI + 1e-15)
    for o in opts[1:]:  # full communication: every agent holds the same view
        np.testing.assert_array_equal(o.view, opts[0].view)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31))
def test_own_step_satisfies_the_armijo_rule(seed):
    (o, *_), _ = formation(3, seed)
    j0, g = o.cost.value_and_gradient(o.view)
    g = g[o.i].copy()
    cand = o.propose()
    gamma = (cand - o.view[o.i]) * o.n  # α ν
    trial = o.view.copy()
    trial[o.i] += gamma
    assert j0 - o.cost.value(trial) >= CTRL.sigma * -np.vdot(g, gamma) * (1 - 1e-9) - 1e-9
    # the step direction points downhill within the box: ν = P(u - ∇J) - u
    nu_full = np.clip(o.view[o.i] - g, LO, HI) - o.view[o.i]
    if np.any(gamma):
        ratio = gamma[np.abs(nu_full) > 1e-12] / nu_full[np.abs(nu_full) > 1e-12]
        assert np.ptp(ratio) < 1e-9 and ratio[0] > 0  # γ = α ν with one α > 0


def test_missing_message_leaves_that_peers_view_unchanged():
    opts, _ = formation(3, 7)
    before = opts[0].view[2].copy()
    iterate(opts, drop={2})
    np.testing.assert_array_equal(opts[0].view[2], before)  # γ_2 = 0 in agents 0 and 1
    np.testing.assert_array_equal(opts[1].view[2], before)
    assert opts[0].cost.value(opts[0].view) <= opts[0].cost.value(
        np.concatenate([opts[0].view[:2], before[None]])) * (1 + 1e-12)


def test_warm_start_shifts_and_appends_zero():
    opts, z = formation(2, 3)
    o = opts[0]
    view = o.view.copy()
    o.start_step(z)
    np.testing.assert_array_equal(o.view[:, :-1], view[:, 1:])
    np.testing.assert_array_equal(o.view[:, -1], 0.0)


def test_first_step_starts_from_a_fraction_of_the_upper_bounds():
    o = DistributedOptimizer(0, 2, formation(2, 1)[0][0].cost, CTRL)
    o.start_step(np.zeros((2, 3)))
    np.testing.assert_allclose(o.view, np.broadcast_to(CTRL.initial_guess_fraction * HI, (2, H, 2)))


def test_received_candidates_are_clipped_to_the_bounds():
    opts, _ = formation(2, 5)
    o = opts[0]
    own = o.propose()
    wild = np.full((H, 2), 10.0)  # a decoder may overshoot the bounds
    o.update({0: own, 1: wild})
    assert np.all(o.view[1] <= HI + 1e-15)


def test_no_step_at_the_set_point():
    task = FormationTask((1.0, -2.0, 0.7), circle_offsets(2, 1.0, 0.4))
    cost = CompiledCost(2, H, CTRL.dt, CTRL.cost_variant, task.cost_parameters(Weights(), CTRL.cost_scale))
    o = DistributedOptimizer(0, 2, cost, CTRL)
    o.start_step(task.desired_poses())
    o.view[:] = 0.0  # J = 0 and ∇J = 0: the formation is at rest at its goal
    np.testing.assert_array_equal(o.propose(), np.zeros((H, 2)))


def test_worst_direction_is_eliminated_when_the_check_fails():
    """Eq. 19-20: J̃(u + Σ w_j γ_j) > Σ w_j J̃(ũ_j) here, so the worse of the two steps is dropped."""
    task = FormationTask((0.0, 0.0, 0.0), circle_offsets(2))
    cost = CompiledCost(2, H, CTRL.dt, CTRL.cost_variant, task.cost_parameters(Weights(), CTRL.cost_scale))
    o = DistributedOptimizer(0, 2, cost, CTRL)
    rng = np.random.default_rng(2)
    o.start_step(np.column_stack([rng.uniform(-5, 5, (2, 2)), rng.uniform(-3, 3, 2)]))
    u = o.view.copy()
    own, peer = o.propose(), u[1] + 0.001
    gamma = np.stack([own - u[0], peer - u[1]]) * 2  # γ_j = (u_j^[p+1] - u_j^[p]) / w_j
    singles = [cost.value(u + np.stack([gamma[0], 0 * gamma[1]])), cost.value(u + np.stack([0 * gamma[0], gamma[1]]))]
    blended = cost.value(u + gamma / 2)
    assert blended > (singles[0] + singles[1]) / 2  # the convex-like check fails: elimination must run
    o.update({0: own, 1: peer})
    assert o.stats.eliminations == 1
    keep = int(np.argmin(singles))  # the worst direction (largest J̃(ũ_j)) goes, the other takes its full step
    expected = u.copy()
    expected[keep] += gamma[keep]
    np.testing.assert_allclose(o.view, expected, rtol=0, atol=1e-15)
    assert o.last_cost == pytest.approx(singles[keep], rel=1e-14) and o.last_cost < blended


def test_search_ends_when_no_decrease_can_be_resolved():
    """Near convergence far from the origin, J̃'s rounding noise exceeds any decrease the search asks for."""
    task = FormationTask((-15.4, -6.9, 2.5), circle_offsets(2, 1.0, 0.4))
    cost = CompiledCost(2, H, CTRL.dt, CTRL.cost_variant, task.cost_parameters(Weights(), CTRL.cost_scale))
    o = DistributedOptimizer(0, 2, cost, CTRL)
    rng = np.random.default_rng(0)
    o.start_step(task.desired_poses() + rng.normal(0, 1e-9, (2, 3)))
    o.view[:] = rng.normal(0, 1e-9, o.view.shape)
    j0, g = cost.value_and_gradient(o.view)
    g = g.copy()
    # measured rounding noise: J̃ at inputs moved by 1e-14 (positions by a few ulps), the linear part removed
    # (the quadratic part, ~d2·s·(Hδt·1e-14)², is 1e-17, below the noise)
    noise = np.std([cost.value(o.view + d) - j0 - np.vdot(g, d)
                    for d in rng.normal(0, 1e-14, (200, *o.view.shape))])
    floor = o._rounding_level(j0)
    assert 0 < floor <= noise  # the estimate is the least rounding, not more
    nu = np.clip(o.view[0] - g[0], LO, HI) - o.view[0]
    assert -CTRL.sigma * CTRL.alpha_bar * np.vdot(g[0], nu) < floor  # even ᾱ asks for less than that
    start = o.view[0].copy()
    np.testing.assert_array_equal(o.propose(), start)  # no step, and no trial evaluated
    assert (o.stats.unresolved, o.stats.armijo_failures, o.stats.backtracks) == (1, 0, 0)


def reference_iteration(o: DistributedOptimizer, others: dict) -> tuple[np.ndarray, np.ndarray, int]:
    """Eq. 13-20 transcribed in numpy over J and ∇J alone: (own candidate, view after update, eliminations)."""
    u, i, n, s = o.view.copy(), o.i, o.n, CTRL
    j0, g = o.cost.value_and_gradient(u)
    nu = np.clip(u[i] - g[i], LO, HI) - u[i]
    slope, alpha = float(np.vdot(g[i], nu)), 0.0
    if slope < 0:
        a = s.alpha_bar
        for _ in range(s.max_backtracks):
            if -s.sigma * a * slope < o._rounding_level(j0):
                break
            trial = u.copy()
            trial[i] += a * nu
            if j0 - o.cost.value(trial) >= -s.sigma * a * slope:
                alpha = a
                break
            a *= s.beta
    own = u[i] + alpha / n * nu
    gamma = np.zeros_like(u)
    for j, c in {i: own, **others}.items():
        gamma[j] = (np.clip(c, LO, HI) - u[j]) * n
    singles = np.array([o.cost.value(u + np.eye(n)[j][:, None, None] * gamma) for j in range(n)])
    w, eliminated = np.full(n, 1.0 / n), 0
    while np.count_nonzero(w) > 1 and o.cost.value(u + w[:, None, None] * gamma) > w @ singles:
        w[np.argmax(np.where(w > 0, singles, -np.inf))] = 0.0
        w /= w.sum()
        eliminated += 1
    return own, u + w[:, None, None] * gamma, eliminated


def test_the_compiled_iteration_follows_eq_13_to_20():
    """agents/iteration.c against a numpy transcription of Algorithm 1 over J and ∇J, peers missing and
    far-off candidates included, so that both outcomes of the convex-like check occur."""
    outcomes = set()
    for seed in range(30):
        opts, _ = formation(3, seed)
        o, rng = opts[0], np.random.default_rng(1000 + seed)
        others = {j: o.view[j] + rng.normal(0, 0.3 * (seed % 3), (H, 2)) for j in (1, 2) if rng.random() > 0.2}
        own, view, eliminated = reference_iteration(o, others)
        before = o.stats.eliminations
        np.testing.assert_allclose(o.propose(), own, rtol=1e-12, atol=1e-15)
        o.update({0: own, **others})
        np.testing.assert_allclose(o.view, view, rtol=1e-12, atol=1e-15)
        assert o.stats.eliminations - before == eliminated
        outcomes.add(eliminated > 0)
    assert outcomes == {True, False}


def test_a_struct_mirror_out_of_step_with_the_c_is_refused(monkeypatch):
    """agents/iteration.c's dmpc_agent and its ctypes mirror must agree field for field, or the C writes
    through the wrong pointers; a field added on one side only is caught when the library loads."""
    import ctypes

    from agents import costfn

    path = str(costfn.build_library(2, H, CTRL.dt, CTRL.cost_variant))

    class Longer(costfn.AgentBuffers):
        _fields_ = [("extra", ctypes.c_double)]

    monkeypatch.setattr(costfn, "AgentBuffers", Longer)
    with pytest.raises(costfn.CostError, match="dmpc_agent has .* bytes, its mirror AgentBuffers"):
        costfn._load.__wrapped__(path)
