"""The estimated <limit effort> bounds gravity: Pinocchio gravity torques over the joint range."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from urdf_gen.emit import EFFORT_MARGIN, emit_urdf
from urdf_gen.loader import load_robot_file

ROBOTS = Path(__file__).resolve().parents[2] / "robots"
DH_ROBOT_FILES = sorted(
    p
    for p in [*ROBOTS.glob("*.dh"), *ROBOTS.glob("*.toml")]
    if load_robot_file(p).urdf is None  # URDF input keeps its own efforts
)
SAMPLES = 4000


def _configurations(model: pin.Model, rng: np.random.Generator) -> np.ndarray:
    """SAMPLES configurations within the limits: half uniform, half at the limits' corners."""
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    uniform = rng.uniform(lower, upper, size=(SAMPLES // 2, model.nq))
    corners = np.where(rng.random((SAMPLES // 2, model.nq)) < 0.5, lower, upper)
    return np.vstack([uniform, corners])


@pytest.mark.parametrize("path", DH_ROBOT_FILES, ids=lambda p: p.name)
def test_gravity_torque_stays_within_half_the_estimated_effort(path: Path) -> None:
    """|τ_g,j(q)| ≤ <limit effort>_j / EFFORT_MARGIN [N·m or N] for every sampled q in limits.

    τ_g is Pinocchio's generalized gravity (g = 9.81 m/s²) on the emitted URDF's own model and
    inertials; max(10, ceil(EFFORT_MARGIN · bound)) ≥ EFFORT_MARGIN · bound, so the claim of
    effort_limits (no configuration loads a joint more than its bound) implies this. Joints
    whose effort the robot file gives (the Panda's datasheet torques) are not the estimate's.
    """
    rf = load_robot_file(path)
    urdf = emit_urdf(rf)
    given = {j.name for j in rf.joints if j.effort_limit is not None}
    model = pin.buildModelFromXML(urdf)  # Pinocchio reads <limit effort> into effortLimit
    assert model.nq == model.nv == len(rf.joints)
    data = model.createData()
    names = [model.names[i] for i in range(1, model.njoints)]
    half = np.asarray(model.effortLimit) / EFFORT_MARGIN
    assert np.all(np.isfinite(half) & (half > 0.0)), half
    checked = np.array([n not in given for n in names])
    assert checked.any()
    worst = np.zeros(model.nv)
    for q in _configurations(model, np.random.default_rng(15)):
        worst = np.maximum(worst, np.abs(pin.computeGeneralizedGravity(model, data, q)))
    over = [
        f"{n}: |τ| {w:.2f} > {h:.2f}"
        for n, w, h, c in zip(names, worst, half, checked, strict=True)
        if c and w > h
    ]
    assert not over, f"{path.name}: gravity above effort / {EFFORT_MARGIN}: {over}"
    assert worst.max() > 0.1  # the arm does carry a load somewhere: the check is not empty
