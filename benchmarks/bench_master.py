"""Wall time per robot-step of the FMU co-simulation master, beside the exact unicycle plant.

6 robots x 1800 steps (450 s at δt = 0.25 s); every plant gets the same inputs, and
the baseline (the closed-form ExactUnicyclePlant) is timed in the same run,
interleaved with the FMU plants (best of a few repeats each, the machine is shared).
One robot-step = set the two inputs, doStep(kδt, δt), get the three outputs.
Bar (issue 3): the FMU plant adds <= 50 µs per robot-step.

Two input profiles: "smooth" (sinusoids held for δt, like a closed loop's inputs) and
"random" (uniform within the bounds every step, a new transient of the multibody
robot's wheel loops at each step: its worst case). The bar is judged on both.

    .venv/bin/python benchmarks/bench_master.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cosim.plants.exact import ExactUnicyclePlant
from cosim.plants.fmu import FmuPlant
from cosim.plants.settings import FmuPlantSettings
from fmus.builder import build_all, fmu_path

N, STEPS, DT = 6, 1800, 0.25
BAR_US = 50.0


def input_profiles() -> dict[str, np.ndarray]:
    t = np.arange(STEPS)[:, None] * DT
    phase = np.arange(N)[None, :] * 2 * np.pi / N
    smooth = np.stack([0.3 * np.sin(2 * np.pi * t / 20 + phase), 0.3 * np.cos(2 * np.pi * t / 15 + phase)], -1)
    rng = np.random.default_rng(0)
    rand = np.stack([rng.uniform(-0.4, 0.4, (STEPS, N)), rng.uniform(-np.pi / 8, np.pi / 8, (STEPS, N))], -1)
    return {"smooth": smooth, "random": rand}


def initial() -> np.ndarray:
    a = np.arange(N) * 2 * np.pi / N
    return np.column_stack([np.cos(a), np.sin(a), a + np.pi / 2])


def time_plant(make, u: np.ndarray) -> tuple[float, float]:
    """Seconds per robot-step of the stepping loop, and integrator steps per doStep (FMUs)."""
    plant = make()
    try:
        plant.reset()
        t0 = time.perf_counter()
        for k in range(STEPS):
            plant.step(k, u[k])
        dt = time.perf_counter() - t0
        steps = float(np.mean(plant.values("solver.steps"))) / STEPS if isinstance(plant, FmuPlant) else float("nan")
    finally:
        plant.close()
    return dt / (N * STEPS), steps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs per plant")
    args = ap.parse_args()
    build_all()
    z0 = initial()
    plants = {"exact unicycle (baseline)": lambda: ExactUnicyclePlant(z0, DT)}
    for model in ("Unicycle", "DiffDriveRobot"):
        for fmi in (2, 3):
            path = str(fmu_path(model, fmi))
            plants[f"{model} FMI {fmi}.0"] = lambda path=path: FmuPlant(FmuPlantSettings(fmu=path), z0, DT)
    print(f"master: {N} robots x {STEPS} steps, best of {args.repeats}; bar: FMU adds <= {BAR_US:.0f} us/robot-step")
    ok = True
    for profile, u in input_profiles().items():
        best = {name: float("inf") for name in plants}
        work = {}
        for _ in range(args.repeats):  # interleaved: baseline and FMUs see the same machine load
            for name, make in plants.items():
                sec, steps = time_plant(make, u)
                best[name] = min(best[name], sec)
                work[name] = steps
        base = best["exact unicycle (baseline)"] * 1e6
        print(f"\n[{profile} inputs]")
        print(f"  {'exact unicycle (baseline)':28s} {base:8.2f} us/robot-step")
        for name in list(plants)[1:]:
            us = best[name] * 1e6
            added = us - base
            verdict = "PASS" if added <= BAR_US else "FAIL"
            ok &= added <= BAR_US
            print(f"  {name:28s} {us:8.2f} us/robot-step  adds {added:7.2f} us  "
                  f"({work[name]:6.1f} integrator steps/doStep)  {verdict}")
    print(f"\n{'PASS' if ok else 'FAIL'}: every FMU plant adds <= {BAR_US:.0f} us per robot-step")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
