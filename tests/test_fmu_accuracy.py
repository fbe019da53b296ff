"""Each plant FMU, FMI 2.0 and 3.0, against an independent integration of the same equations.

The references are written here from the paper (eq. 1; section 5.2 with the chassis
speed (ω_r + ω_l)·r_w/2), not from the Modelica sources, and integrated with
scipy's DOP853 at rtol 1e-12 step by step, the inputs held over each step exactly
as the master holds them. Standard of the issue: position error <= 1e-8 m over 200 s.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim.plants.exact import ExactUnicyclePlant
from cosim.plants.fmu import FmuPlant
from cosim.plants.settings import FmuPlantSettings
from fmus.builder import build_all, fmu_path

pytestmark = pytest.mark.fmu

DT, STEPS = 0.25, 800  # 200 s
Z0 = np.array([[-11.51, -10.22, -0.11], [3.0, 0.5, 2.9]])

# paper section 5.2
MC, MR, RK, RW, IC, IX, II = 1.73, 0.0368, 0.12, 0.035, 0.01814878, 2.254e-5, 1.1466e-5
KP, KI = 0.05, 0.5
D1 = IC * RW / (2 * RK) + IX * RK / RW + RK * RW * MR + II * RW / RK
D2, D3, D4 = RK / RW, (RW / 2) * (MC + 2 * MR + 2 / RW**2 * IX), 1 / RW


def unicycle(t, s, v, w):
    return [v * np.cos(s[2]), v * np.sin(s[2]), w]


def multibody(t, s, v, w):
    """State (x, y, θ, φ_l, φ_r, ω_l, ω_r, ∫e_l, ∫e_r); PI moments on the wheel-speed errors."""
    x, y, th, pl, pr, wl, wr, ql, qr = s
    el, er = (v - RK * w) / RW - wl, (v + RK * w) / RW - wr
    ml, mr = KP * el + KI * ql, KP * er + KI * qr
    vc = (wr + wl) * RW / 2
    return [vc * np.cos(th), vc * np.sin(th), (wr - wl) * RW / (2 * RK), wl, wr,
            ((D1 * D4 + D2 * D3) * ml + (D1 * D4 - D2 * D3) * mr) / (2 * D1 * D3),
            ((D1 * D4 - D2 * D3) * ml + (D1 * D4 + D2 * D3) * mr) / (2 * D1 * D3), el, er]


MODELS = {"Unicycle": (unicycle, 3), "DiffDriveRobot": (multibody, 9)}


def input_sequence(seed: int = 7) -> np.ndarray:
    """(STEPS, N, 2): uniform within the controller's bounds, with a stretch of rest and sign flips."""
    rng = np.random.default_rng(seed)
    u = np.stack([rng.uniform(-0.4, 0.4, (STEPS, len(Z0))), rng.uniform(-np.pi / 8, np.pi / 8, (STEPS, len(Z0)))], -1)
    u[300:340] = 0.0  # the robots stop
    u[500:600] *= -1.0
    return u


def reference(model: str, u: np.ndarray) -> np.ndarray:
    """Poses (STEPS+1, N, 3) of the independent integration."""
    f, nx = MODELS[model]
    out = np.empty((STEPS + 1, len(Z0), 3))
    out[0] = Z0
    for i, z0 in enumerate(Z0):
        s = np.concatenate([z0, np.zeros(nx - 3)])
        for k in range(STEPS):
            sol = solve_ivp(f, (k * DT, (k + 1) * DT), s, method="DOP853", rtol=1e-12, atol=1e-14,
                            args=tuple(u[k, i]))
            assert sol.success
            s = sol.y[:, -1]
            out[k + 1, i] = s[:3]
    return out


@pytest.fixture(scope="module")
def built():
    return build_all()


@pytest.fixture(scope="module")
def inputs():
    return input_sequence()


@pytest.fixture(scope="module")
def references(inputs):
    cache: dict[str, np.ndarray] = {}

    def get(model: str) -> np.ndarray:
        if model not in cache:
            cache[model] = reference(model, inputs)
        return cache[model]

    return get


def run(path, u, parameters=None) -> tuple[np.ndarray, np.ndarray]:
    """Poses (STEPS+1, N, 3) from the master, and solver.steps per instance."""
    with FmuPlant(FmuPlantSettings(fmu=str(path), parameters=parameters or {}), Z0, DT) as plant:
        poses = [plant.reset()]
        poses += [plant.step(k, u[k]) for k in range(STEPS)]
        return np.array(poses), plant.values("solver.steps")


def position_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.hypot(*(a[..., :2] - b[..., :2]).T).max())


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model", ["Unicycle", "DiffDriveRobot"])
def test_fmu_matches_an_independent_integration_over_200_s(built, inputs, references, model, fmi):
    ref = references(model)
    poses, steps = run(fmu_path(model, fmi), inputs)
    assert position_error(poses, ref) <= 1e-8
    assert np.abs(poses[..., 2] - ref[..., 2]).max() <= 1e-8
    assert np.all(steps >= STEPS)  # at least one integrator step per doStep: it did integrate
    # the two robots moved apart from their own starts (instances do not share state)
    assert np.abs(poses[-1] - poses[0]).min() > 1e-3


@pytest.mark.parametrize("model", ["Unicycle", "DiffDriveRobot"])
def test_fmi2_and_fmi3_builds_give_the_same_trajectories_bit_for_bit(built, inputs, model):
    """One core integrates in both builds, so the two adapters must hand it the same calls:
    same inputs, same communication points, same start values, same initialisation."""
    poses2, steps2 = run(fmu_path(model, 2), inputs)
    poses3, steps3 = run(fmu_path(model, 3), inputs)
    np.testing.assert_array_equal(poses2, poses3)
    np.testing.assert_array_equal(steps2, steps3)
    assert np.abs(poses2[-1] - poses2[0]).min() > 1e-3  # not trivially equal: the robots moved


@pytest.mark.parametrize("fmi", [2, 3])
def test_kinematic_fmu_agrees_with_the_exact_unicycle_oracle(built, inputs, fmi):
    poses, _ = run(fmu_path("Unicycle", fmi), inputs)
    exact = ExactUnicyclePlant(Z0, DT)
    want = np.array([exact.reset()] + [exact.step(k, inputs[k]) for k in range(STEPS)])
    assert position_error(poses, want) <= 1e-8
    np.testing.assert_allclose(poses[..., 2], want[..., 2], atol=1e-10)


def test_the_tolerance_parameter_controls_the_integration_error(built, inputs, references):
    """rtol is an FMU parameter: loosening it costs accuracy and saves steps (error control is live)."""
    ref = references("DiffDriveRobot")
    tight, n_tight = run(fmu_path("DiffDriveRobot", 2), inputs)
    loose, n_loose = run(fmu_path("DiffDriveRobot", 2), inputs, {"solver.rtol": 1e-4, "solver.atol": 1e-6})
    e_tight, e_loose = position_error(tight, ref), position_error(loose, ref)
    assert e_loose > 10 * e_tight
    assert np.all(n_loose < n_tight / 2)


def test_multibody_tracks_the_commanded_unicycle_after_its_transient(built):
    """Constant (v, ω): the PI loops settle (slowest time constant ~0.08 s) and the chassis
    then moves like the unicycle, offset by the start-up lag."""
    u = np.tile([[0.2, 0.1]], (len(Z0), 1))
    with FmuPlant(FmuPlantSettings(fmu=str(fmu_path("DiffDriveRobot", 2))), Z0, DT) as plant:
        plant.reset()
        for k in range(8):  # 2 s: 25 time constants
            plant.step(k, u)
        wheels = np.column_stack([plant.values("omega_l"), plant.values("omega_r")])
    np.testing.assert_allclose(wheels, [[(0.2 - RK * 0.1) / RW, (0.2 + RK * 0.1) / RW]] * len(Z0), rtol=1e-6)


@pytest.mark.parametrize("fmi", [2, 3])
def test_communication_points_are_k_dt_not_an_accumulated_sum(built, fmi):
    dt, steps = 0.1, 1000  # 0.1 is not a binary fraction: a running sum drifts
    with FmuPlant(FmuPlantSettings(fmu=str(fmu_path("Unicycle", fmi))), Z0, dt) as plant:
        plant.reset()
        seen = []
        inst = plant._instances[0]
        do_step = inst.do_step
        inst.do_step = lambda t: (seen.append(t), do_step(t))[1]
        for k in range(steps):
            plant.step(k, np.zeros((len(Z0), 2)))
        t_fmu = plant.values("time")
    assert seen == [k * dt for k in range(steps)]
    assert np.all(np.abs(t_fmu - steps * dt) <= 2e-14)
    running = 0.0
    for _ in range(steps):
        running += dt
    assert abs(running - steps * dt) > 1e-12  # what the test guards against is real
