"""urdf_gen.dh: closed-form DH transforms and the rpy extraction used to write URDF origins."""

from __future__ import annotations

import math

import numpy as np
from _dh_reference import Rx, Ry, Rz, Tx, Tz

from urdf_gen.dh import dh_transform, modified_dh_transform, rpy_from_rotation, xyz_rpy_transform


def test_dh_transforms_equal_explicit_products() -> None:
    """dh_transform = Rz Tz Tx Rx and modified_dh_transform = Rx Tx Rz Tz at random rows."""
    rng = np.random.default_rng(5)
    for theta, d, a, alpha in rng.uniform(-3, 3, size=(200, 4)):
        standard = Rz(theta) @ Tz(d) @ Tx(a) @ Rx(alpha)
        modified = Rx(alpha) @ Tx(a) @ Rz(theta) @ Tz(d)
        np.testing.assert_allclose(dh_transform(theta, d, a, alpha), standard, atol=1e-14)
        np.testing.assert_allclose(modified_dh_transform(theta, d, a, alpha), modified, atol=1e-14)


def test_rpy_round_trip_is_exact_even_at_gimbal_lock() -> None:
    """Rz(y)Ry(p)Rx(r) of rpy_from_rotation(R) is R to 1e-14, also for |pitch| ≈ π/2."""
    rng = np.random.default_rng(6)
    for k in range(2000):
        roll, yaw = rng.uniform(-math.pi, math.pi, 2)
        pitch = rng.uniform(-math.pi / 2, math.pi / 2)
        if k % 2:
            pitch = math.copysign(math.pi / 2, pitch) - pitch * 10.0 ** rng.uniform(-17, -3)
        R = Rz(yaw) @ Ry(pitch) @ Rx(roll)
        T = xyz_rpy_transform((0.0, 0.0, 0.0), rpy_from_rotation(R))
        np.testing.assert_allclose(T, R, rtol=0, atol=1e-14)
