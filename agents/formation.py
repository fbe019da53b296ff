"""The formation model of paper section 3.1: unicycle kinematics, output map y^R, cost J.

Everything here is written once against an abstract array module so the same
expressions build the CasADi graph (compiled by :mod:`agents.costfn`) and serve
as a readable reference. Shapes: a formation state ``z`` is (N, 3) rows
(x, y, θ); an input trajectory ``u`` is (N, H, 2) with (v, ω) per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.settings import FormationSettings, Weights


@dataclass(frozen=True)
class FormationTask:
    """Set-point of the formation: centre goal (x̂_d, ŷ_d, θ̂_d) and R-frame offsets."""

    goal: tuple[float, float, float]
    offsets: np.ndarray  # (N, 2), sums to zero (eq. 7)

    @classmethod
    def from_settings(cls, s: FormationSettings) -> "FormationTask":
        return cls((s.goal.x, s.goal.y, s.goal.theta), np.asarray(s.offsets, dtype=float))

    @property
    def n(self) -> int:
        return len(self.offsets)

    def desired_poses(self) -> np.ndarray:
        """Each robot's goal pose in the inertial frame, (N, 3)."""
        gx, gy, gth = self.goal
        c, s = math.cos(gth), math.sin(gth)
        rot = np.array([[c, -s], [s, c]])  # R frame -> inertial frame
        pos = np.array([gx, gy]) + self.offsets @ rot.T
        return np.column_stack([pos, np.full(self.n, gth)])

    def output_error(self, z: np.ndarray) -> float:
        """Δy = ‖y^R(z, θ̂_d) − y_d^R‖₂ (eq. 4 and 6), the paper's overall output error."""
        def y_r(poses: np.ndarray) -> np.ndarray:
            centre, rel = output_map([tuple(p) for p in poses], self.goal[2], np)
            return np.concatenate([centre, np.ravel(rel)])

        # the desired poses have output y_d^R exactly (θ_j,d = θ̂_d, eq. 7)
        return float(np.linalg.norm(y_r(np.asarray(z, dtype=float)) - y_r(self.desired_poses())))

    def cost_parameters(self, weights: Weights, scale: float = 1.0) -> np.ndarray:
        """Parameter vector p of the compiled cost: [θ̂_d, x̂_d^R, ŷ_d^R, offsets, q, r, scale]."""
        gx, gy, gth = self.goal
        c, s = math.cos(gth), math.sin(gth)
        xr, yr = c * gx + s * gy, -s * gx + c * gy  # eq. 5 applied to the goal centre
        return np.concatenate(
            [[gth, xr, yr], self.offsets.ravel(), weights.q, weights.r, [scale]]
        ).astype(float)


def n_parameters(n: int) -> int:
    """Length of the cost parameter vector for N robots."""
    return 3 + 2 * n + 3 + 2 + 1


def euler_step(z, u, dt, xp):
    """Forward-Euler prediction of all robots, the controller's model (section 4).

    z: (N, 3) rows, u: (N, 2) rows; xp is numpy or a CasADi-compatible namespace.
    """
    x, y, th = z[0], z[1], z[2]
    v, w = u[0], u[1]
    return (x + dt * v * xp.cos(th), y + dt * v * xp.sin(th), th + dt * w)


def output_map(poses, theta_d, xp):
    """Output y^R (eq. 4): centre and relative positions in the R frame, headings.

    poses: list of (x, y, θ) per robot. Returns (centre (x̂, ŷ, θ̂), [(x_rel, y_rel, θ_j)]).
    """
    c, s = xp.cos(theta_d), xp.sin(theta_d)
    n = len(poses)
    rotated = [(c * x + s * y, -s * x + c * y, th) for x, y, th in poses]
    cx = sum(p[0] for p in rotated) / n
    cy = sum(p[1] for p in rotated) / n
    cth = sum(p[2] for p in rotated) / n
    return (cx, cy, cth), [(p[0] - cx, p[1] - cy, p[2]) for p in rotated]


def stage_cost(poses, inputs, p, xp):
    """Non-quadratic stage cost l(z, u) of eq. 8-11 (scaled by p[-1]).

    x-type and θ errors enter with exponent 4, y errors with exponent 2, inputs with 4.
    """
    n = len(poses)
    theta_d, xd, yd = p[0], p[1], p[2]
    q1, q2, q3 = p[3 + 2 * n], p[4 + 2 * n], p[5 + 2 * n]
    r1, r2 = p[6 + 2 * n], p[7 + 2 * n]
    (cx, cy, cth), rel = output_map(poses, theta_d, xp)
    cost = q1 * (cx - xd) ** 4 + q2 * (cy - yd) ** 2 + q3 * (cth - theta_d) ** 4
    for j, (xj, yj, thj) in enumerate(rel):
        ox, oy = p[3 + 2 * j], p[4 + 2 * j]
        cost += q1 * (xj - ox) ** 4 + q2 * (yj - oy) ** 2 + q3 * (thj - theta_d) ** 4
        vj, wj = inputs[j]
        cost += r1 * vj**4 + r2 * wj**4
    return p[-1] * cost


def predict(z0, u_i, dt, xp):
    """Forward-Euler prediction of one robot: poses z_0..z_H for inputs u_i[0..H-1]."""
    poses = [tuple(z0)]
    for uk in u_i:
        poses.append(euler_step(poses[-1], uk, dt, xp))
    return poses


def trajectory_cost(trajectories, u, p, variant, xp):
    """J (eq. 12) of predicted trajectories: Σ_k l(z_{k+1}, u_k) or Σ_k l(z_k, u_k).

    trajectories[i] = poses z_0..z_H of robot i, u[i][k] = (v, ω).
    """
    n, horizon = len(u), len(u[0])
    shift = 1 if variant == "next_state" else 0
    return sum(
        stage_cost([trajectories[i][k + shift] for i in range(n)], [u[i][k] for i in range(n)], p, xp)
        for k in range(horizon)
    )


def horizon_cost(z0, u, p, dt, variant, xp):
    """J with the prediction substituted; z0: N poses (x, y, θ), u: nested u[i][k] = (v, ω)."""
    trajectories = [predict(z0[i], u[i], dt, xp) for i in range(len(z0))]
    return trajectory_cost(trajectories, u, p, variant, xp)


def reference_cost(z0: np.ndarray, u: np.ndarray, p: np.ndarray, dt: float, variant: str) -> float:
    """Plain-numpy evaluation of J, the independent check of the compiled cost."""
    return float(horizon_cost([tuple(r) for r in z0], u.tolist(), p, dt, variant, np))
