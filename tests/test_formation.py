"""The formation model's outputs against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.formation import FormationTask
from cosim.tasks import circle_offsets, placement


@pytest.fixture
def task():
    return FormationTask((1.0, -2.0, 0.6), circle_offsets(3, 1.0, 0.2))


def test_desired_poses_are_the_offsets_rotated_into_the_inertial_frame(task):
    z = task.desired_poses()
    np.testing.assert_allclose(z, placement(task.goal, task.offsets))
    np.testing.assert_allclose(z[:, :2].mean(axis=0), task.goal[:2])  # offsets sum to zero
    c, s = math.cos(0.6), math.sin(0.6)
    np.testing.assert_allclose(z[0, :2] - task.goal[:2], [c * task.offsets[0, 0] - s * task.offsets[0, 1],
                                                           s * task.offsets[0, 0] + c * task.offsets[0, 1]])


def test_output_error_of_a_rigid_shift_is_the_shift(task):
    z = task.desired_poses()
    z[:, :2] += [0.3, -0.4]  # every robot moved alike: only the centre is off, by 0.5 m
    assert task.output_error(z) == pytest.approx(0.5, rel=1e-12)


def test_output_error_of_a_common_heading_error(task):
    z = task.desired_poses()
    z[:, 2] += 0.01  # centre heading and N robot headings each off by 0.01
    assert task.output_error(z) == pytest.approx(0.01 * math.sqrt(task.n + 1), rel=1e-12)
    assert task.output_error(task.desired_poses()) == 0.0
