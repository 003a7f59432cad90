"""Rotation conversions against hand-built matrices; the BLAS thread cap through threadpoolctl."""

from __future__ import annotations

import math

import numpy as np
from threadpoolctl import threadpool_info

from taskctl.control.solvers.blas import limit_blas_threads
from taskctl.model.rotations import quat_xyzw_to_matrix, rpy_to_quat_xyzw


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_rpy_quaternion_matrix_equals_rz_ry_rx() -> None:
    """quat_xyzw_to_matrix(rpy_to_quat_xyzw(r, p, y)) is Rz(y)·Ry(p)·Rx(r) at 50 random angles."""
    rng = np.random.default_rng(7)
    for roll, pitch, yaw in rng.uniform(-math.pi, math.pi, size=(50, 3)):
        expected = _rz(yaw) @ _ry(pitch) @ _rx(roll)
        got = quat_xyzw_to_matrix(rpy_to_quat_xyzw(roll, pitch, yaw))
        np.testing.assert_allclose(got, expected, atol=1e-12)


def test_quaternion_is_normalised_before_conversion() -> None:
    """A quaternion scaled by 3 gives the same rotation: (0, 0, sin 45°, cos 45°) is Rz(90°)."""
    half = math.sqrt(0.5)
    got = quat_xyzw_to_matrix(3.0 * np.array([0.0, 0.0, half, half]))
    np.testing.assert_allclose(got, _rz(math.pi / 2), atol=1e-12)


def test_blas_is_limited_to_one_thread() -> None:
    """After limit_blas_threads(1) every BLAS that threadpoolctl sees runs one thread."""
    limit_blas_threads(1)
    blas = [info for info in threadpool_info() if info["user_api"] == "blas"]
    assert blas, "numpy loads a BLAS"
    assert all(info["num_threads"] == 1 for info in blas)
