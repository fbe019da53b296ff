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
        return placement(self.goal, self.offsets)

    def output_error(self, z: np.ndarray) -> float:
        """Δy = ‖y^R(z, θ̂_d) − y_d^R‖₂ (eq. 4 and 6), the paper's overall output error."""
        def y_r(poses: np.ndarray) -> np.ndarray:
            centre, rel = output_map([tuple(p) for p in poses], self.goal[2], np)
            return np.concatenate([centre, np.ravel(rel)])

        # the desired poses have output y_d^R exactly (θ_j,d = θ̂_d, eq. 7)
        return float(np.linalg.norm(y_r(np.asarray(z, dtype=float)) - y_r(self.desired_poses())))

    def cost_parameters(self, weights: Weights, scale: float = 1.0) -> np.ndarray:
        """Parameter vector p of the compiled cost, laid out by :class:`CostParameters`."""
        gx, gy, gth = self.goal
        c, s = math.cos(gth), math.sin(gth)
        xr, yr = c * gx + s * gy, -s * gx + c * gy  # eq. 5 applied to the goal centre
        return CostParameters(gth, xr, yr, tuple(map(tuple, self.offsets)), weights.q, weights.r, scale).vector()


def placement(centre: tuple[float, float, float], offsets: np.ndarray) -> np.ndarray:
    """Robot poses (N, 3) at their desired placement around a centre pose (offsets in its frame)."""
    x, y, th = centre
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, -s], [s, c]])  # R frame -> inertial frame
    pos = np.array([x, y]) + np.asarray(offsets) @ rot.T
    return np.column_stack([pos, np.full(len(offsets), th)])


@dataclass(frozen=True)
class CostParameters:
    """The runtime parameters p of J, and their one layout in the flat vector of the compiled cost.

    Layout: [θ̂_d, x̂_d^R, ŷ_d^R, (x_{ẑ→j,d}, y_{ẑ→j,d}) for j = 1..N, d1, d2, d3, r1, r2, scale].
    :meth:`unpack` reads the same layout from any indexable vector (numpy or CasADi).
    """

    theta_d: object
    x_d: object  # x̂_d^R
    y_d: object  # ŷ_d^R
    offsets: tuple  # N pairs (x_{ẑ→j,d}, y_{ẑ→j,d})
    q: tuple  # (d1, d2, d3)
    r: tuple  # (r1, r2)
    scale: object

    @staticmethod
    def size(n: int) -> int:
        """Length of the vector for N robots."""
        return 3 + 2 * n + 3 + 2 + 1

    @classmethod
    def unpack(cls, p, n: int) -> "CostParameters":
        k = 3 + 2 * n
        offsets = tuple((p[3 + 2 * j], p[4 + 2 * j]) for j in range(n))
        return cls(p[0], p[1], p[2], offsets, (p[k], p[k + 1], p[k + 2]), (p[k + 3], p[k + 4]), p[k + 5])

    def vector(self) -> np.ndarray:
        return np.concatenate([[self.theta_d, self.x_d, self.y_d], np.ravel(self.offsets), self.q, self.r,
                               [self.scale]]).astype(float)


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
    """Non-quadratic stage cost l(z, u) of eq. 8-11, times the solver scale; p laid out by CostParameters.

    x-type and θ errors enter with exponent 4, y errors with exponent 2, inputs with 4.
    """
    P = CostParameters.unpack(p, len(poses))
    theta_d, xd, yd = P.theta_d, P.x_d, P.y_d
    (q1, q2, q3), (r1, r2) = P.q, P.r
    (cx, cy, cth), rel = output_map(poses, theta_d, xp)
    cost = q1 * (cx - xd) ** 4 + q2 * (cy - yd) ** 2 + q3 * (cth - theta_d) ** 4
    for j, (xj, yj, thj) in enumerate(rel):
        ox, oy = P.offsets[j]
        cost += q1 * (xj - ox) ** 4 + q2 * (yj - oy) ** 2 + q3 * (thj - theta_d) ** 4
        vj, wj = inputs[j]
        cost += r1 * vj**4 + r2 * wj**4
    return P.scale * cost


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

