"""The formation model's outputs against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.formation import CostParameters, FormationTask
from agents.settings import Weights
from cosim.tasks import circle_offsets


@pytest.fixture
def task():
    return FormationTask((1.0, -2.0, 0.6), circle_offsets(3, 1.0, 0.2))


def test_desired_poses_are_the_offsets_rotated_into_the_inertial_frame(task):
    z = task.desired_poses()
    np.testing.assert_allclose(z[:, :2].mean(axis=0), task.goal[:2])  # offsets sum to zero
    np.testing.assert_array_equal(z[:, 2], 0.6)
    c, s = math.cos(0.6), math.sin(0.6)
    for (ox, oy), (x, y, _) in zip(task.offsets, z):
        np.testing.assert_allclose([x - 1.0, y + 2.0], [c * ox - s * oy, s * ox + c * oy], atol=1e-15)


def test_cost_parameters_round_trip_through_their_layout(task):
    p = task.cost_parameters(Weights(q=(1.0, 2.0, 3.0), r=(4.0, 5.0)), scale=7.0)
    assert len(p) == CostParameters.size(3) == 15
    P = CostParameters.unpack(p, 3)
    assert (P.theta_d, P.q, P.r, P.scale) == (0.6, (1.0, 2.0, 3.0), (4.0, 5.0), 7.0)
    np.testing.assert_array_equal(np.array(P.offsets), task.offsets)
    c, s = math.cos(0.6), math.sin(0.6)  # the goal centre in the R frame (eq. 5)
    assert (P.x_d, P.y_d) == pytest.approx((c * 1.0 - s * 2.0, -s * 1.0 - c * 2.0), abs=1e-15)
    np.testing.assert_array_equal(P.vector(), p)


def test_output_error_of_a_rigid_shift_is_the_shift(task):
    z = task.desired_poses()
    z[:, :2] += [0.3, -0.4]  # every robot moved alike: only the centre is off, by 0.5 m
    assert task.output_error(z) == pytest.approx(0.5, rel=1e-12)


def test_output_error_of_a_common_heading_error(task):
    z = task.desired_poses()
    z[:, 2] += 0.01  # centre heading and N robot headings each off by 0.01
    assert task.output_error(z) == pytest.approx(0.01 * math.sqrt(task.n + 1), rel=1e-12)
    assert task.output_error(task.desired_poses()) == 0.0
