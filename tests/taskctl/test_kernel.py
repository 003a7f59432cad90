"""control._kernel (C): the joint box and the integration, against the numpy they replace."""

from __future__ import annotations

import numpy as np
import pytest

from taskctl.control import _kernel


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(11)


def test_velocity_box_matches_numpy(rng: np.random.Generator) -> None:
    """Lower = max(k·q_min − k·q, −v), upper = min(k·q_max − k·q, v); False when empty."""
    for _ in range(50):
        n = 7
        q_min, q_max = -rng.uniform(1, 3, n), rng.uniform(1, 3, n)
        v = rng.uniform(0.5, 2, n)
        k = 250.0
        q = rng.uniform(q_min - 0.01, q_max + 0.01)
        lower, upper = np.empty(n), np.empty(n)
        ok = _kernel.velocity_box(q, k, k * q_min, k * q_max, -v, v, lower, upper)
        ref_lower = np.maximum(k * q_min - k * q, -v)
        ref_upper = np.minimum(k * q_max - k * q, v)
        np.testing.assert_allclose(lower, ref_lower, rtol=1e-15, atol=1e-12)
        np.testing.assert_allclose(upper, ref_upper, rtol=1e-15, atol=1e-12)
        assert ok == bool(np.all(ref_lower <= ref_upper))
    q = np.array([np.nan, 0.0])
    assert not _kernel.velocity_box(q, 1.0, -np.ones(2), np.ones(2), -np.ones(2), np.ones(2),
                                    np.empty(2), np.empty(2))  # fmt: skip


def test_integrate_matches_numpy(rng: np.random.Generator) -> None:
    """q_next = clip(q + q̇·dt) and active = in a margin or q̇ at the box, as in numpy."""
    n, dt = 7, 0.002
    q_min, q_max = -np.full(n, 2.0), np.full(n, 2.0)
    near_min, near_max = q_min + 0.02, q_max - 0.02
    for _ in range(50):
        q = rng.uniform(-2.0, 2.0, n)
        lower, upper = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        dq = np.clip(rng.normal(size=n) * 400, lower, upper)
        q_next, active = np.empty(n), np.empty(n, dtype=bool)
        _kernel.integrate(q, dq, dt, q_min, q_max, near_min, near_max, lower, upper, q_next,
                          active)  # fmt: skip
        np.testing.assert_array_equal(q_next, np.minimum(np.maximum(q + dq * dt, q_min), q_max))
        ref = (q < near_min) | (q > near_max) | (np.minimum(dq - lower, upper - dq) <= 1e-9)
        np.testing.assert_array_equal(active, ref)
    with pytest.raises(ValueError, match="active"):
        _kernel.integrate(q, dq, dt, q_min, q_max, near_min, near_max, lower, upper, q_next,
                          np.empty(n))  # type: ignore[arg-type]  # fmt: skip


def test_helpers_name_the_vector_of_the_wrong_length() -> None:
    """velocity_box and integrate: a vector shorter than q is a ValueError naming it."""
    z, short = np.zeros(3), np.zeros(2)
    with pytest.raises(ValueError, match="v_max: expected length 3"):
        _kernel.velocity_box(z, 1.0, z, z, z, short, np.empty(3), np.empty(3))
    with pytest.raises(ValueError, match="upper: expected length 3"):
        _kernel.integrate(z, z, 0.1, z, z, z, z, z, short, np.empty(3), np.empty(3, bool))
    with pytest.raises(ValueError, match="active: expected length 3"):
        _kernel.integrate(z, z, 0.1, z, z, z, z, z, z, np.empty(3), np.empty(2, bool))
    read_only = np.zeros(3)
    read_only.setflags(write=False)
    with pytest.raises(TypeError, match="lower"):  # an output that cannot be written
        _kernel.velocity_box(z, 1.0, z, z, z, z, read_only, np.empty(3))


def test_collision_rows_match_numpy(rng: np.random.Generator) -> None:
    """C = masks₂·(nᵀJ_v + (p₂×n)ᵀJ_ω) − masks₁·(nᵀJ_v + (p₁×n)ᵀJ_ω); lower = the damper bound."""
    nv, pairs, dt, aim, slope = 7, 9, 0.002, 0.011, 1.0 / 0.039
    for m in (1, 2, 5):
        witness = rng.normal(size=(m + 2, 3, 3))  # spare rows are ignored
        J = np.asfortranarray(rng.normal(size=(6, nv)))  # Pinocchio's data.J is column-major
        masks = (rng.uniform(size=(2, pairs, nv)) < 0.6).astype(float)
        found = [int(k) for k in rng.choice(pairs, m, replace=False)]
        distances = [float(x) for x in rng.uniform(-0.01, 0.05, m)]
        C, lower = np.empty((m, nv)), np.empty(m)
        _kernel.collision_rows(witness, J, masks, found, distances, aim, slope, dt, C, lower)
        n, p1, p2 = witness[:m, 0], witness[:m, 1], witness[:m, 2]
        rate = [n @ J[:3] + np.cross(p, n) @ J[3:] for p in (p1, p2)]
        ref = masks[1, found] * rate[1] - masks[0, found] * rate[0]
        np.testing.assert_allclose(C, ref, rtol=1e-13, atol=1e-13)
        e = np.array(distances) - aim
        ref_lower = np.where(e <= 0.0, 0.0, -np.minimum(slope * e, e / dt))
        np.testing.assert_allclose(lower, ref_lower, rtol=1e-15, atol=0.0)
    with pytest.raises(IndexError, match="found"):
        _kernel.collision_rows(witness, J, masks, [pairs], [0.0], aim, slope, dt,
                               np.empty((1, nv)), np.empty(1))  # fmt: skip
    with pytest.raises(ValueError, match="collision_rows"):
        _kernel.collision_rows(witness, J, masks, [0], [0.0, 1.0], aim, slope, dt,
                               np.empty((1, nv)), np.empty(1))  # fmt: skip
