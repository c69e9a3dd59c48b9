"""labkit.spatial: SE(3) log and jlog against SciPy, finite differences and mink."""

from __future__ import annotations

import mink
import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

from labkit import spatial


def _pose(rng, angle):
    axis = rng.normal(size=3)
    rot = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis))
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z]), rng.normal(size=3)


def _hat(xi):
    out = np.zeros((4, 4))
    out[:3, :3] = spatial.skew(xi[3:])
    out[:3, 3] = xi[:3]
    return out


def _matrix(quat, pos):
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat([*quat[1:], quat[0]]).as_matrix()
    out[:3, 3] = pos
    return out


ANGLES = [1e-7, 0.05, 1.0, 2.5, 3.1]


@pytest.mark.parametrize("angle", ANGLES)
def test_log_inverts_the_matrix_exponential(angle):
    rng = np.random.default_rng(1)
    quat, pos = _pose(rng, angle)
    xi = spatial.se3_log(quat, pos)
    np.testing.assert_allclose(scipy.linalg.expm(_hat(xi)), _matrix(quat, pos), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(xi[3:]), angle, rtol=1e-9)


@pytest.mark.parametrize("angle", [0.05, 1.0, 2.5])
def test_jlog_is_the_derivative_of_log(angle):
    rng = np.random.default_rng(2)
    quat, pos = _pose(rng, angle)
    base = _matrix(quat, pos)
    jac = np.empty((6, 6))
    h = 1e-6
    for k in range(6):
        cols = []
        for sign in (1.0, -1.0):
            delta = np.zeros(6)
            delta[k] = sign * h
            moved = base @ scipy.linalg.expm(_hat(delta))  # right perturbation
            r = Rotation.from_matrix(moved[:3, :3]).as_quat()
            cols.append(spatial.se3_log(np.array([r[3], *r[:3]]), moved[:3, 3]))
        jac[:, k] = (cols[0] - cols[1]) / (2 * h)
    np.testing.assert_allclose(
        spatial.se3_left_jacobian_inverse(-spatial.se3_log(quat, pos)), jac, atol=1e-7
    )


@pytest.mark.parametrize("angle", ANGLES)
def test_log_jlog_and_relative_pose_match_mink(angle):
    rng = np.random.default_rng(3)
    qa, pa = _pose(rng, angle)
    qb, pb = _pose(rng, 1.3)
    ta, tb = mink.SE3(np.concatenate([qa, pa])), mink.SE3(np.concatenate([qb, pb]))
    np.testing.assert_allclose(spatial.se3_log(qa, pa), ta.log(), atol=1e-13)
    np.testing.assert_allclose(
        spatial.se3_left_jacobian_inverse(-spatial.se3_log(qa, pa)), ta.jlog(), atol=1e-12
    )
    quat, pos = spatial.relative_pose(qa, pa, qb, pb)
    ref = (ta.inverse() @ tb).wxyz_xyz
    np.testing.assert_allclose(np.concatenate([quat, pos]), ref, atol=1e-13)
