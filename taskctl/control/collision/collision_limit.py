"""CollisionLimit: self-collision and obstacle distances as velocity-damper rows on q̇.

For every checked pair closer than the detection distance d_i, one row bounds the rate of
change of its signed distance d [m] (coal, witness points p1 on the robot part, p2 on the
other geometry, unit normal n from p1 to p2):

    ḋ = nᵀ (v(p2) − v(p1)) = r(q) q̇  >=  −ξ · (d − d_a) / (d_i − d_a)      (d > d_a)
    ḋ >= 0                                                                 (d <= d_a)

with d_a = d_s + STEP_ALLOWANCE (1 mm, the linearisation allowance).

d_s is the safety distance, ξ [m/s] the largest approach speed (reached at d_i): the distance
decays at most exponentially onto d_s (Faverjon and Tournassoud's velocity damper). The bound
is also capped at −(d − d_a)/dt so that one step of length dt never crosses d_a to first order.
A pair already at or inside d_a may only separate (or slide): its row asks ḋ >= 0, never a
positive escape speed, so it cannot make the top level infeasible and lock the arm.
v(p) = v_O + ω × p is the velocity of the point of the moving body at p (world frame), from
Pinocchio's joint Jacobians (WORLD frame) over the joints that support the body.

Every pair is checked at every tick, exactly (no broad phase: reading one geometry placement
from Python alone costs more than a pair's distance). Where the robot is all capsules and the
obstacles spheres and capsules (DH and .toml robot files; `fused_scene`), the Controller's
fused C tick measures every pair itself (capsule_scene.py, _tick.c: segment distances at its
own kinematics, no Pinocchio or coal call) and, while the closest pair is at least d_i away,
settles the tick without rows and hands that pair to `note_nearest`. Otherwise (a pair within
d_i, a box obstacle, URDF meshes, the general tick) compute_rows runs: one Pinocchio call
computes all pair distances in C++ (coal, about 0.3 µs a pair for capsules and primitives)
and returns the closest; Python reads the other pairs' distances only when that one is closer
than d_i, and builds rows for the pairs closer than d_i.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.control import _kernel
from taskctl.control.collision.capsule_scene import CapsuleScene, capsule_scene
from taskctl.control.collision.geometry import CollisionModel, Part
from taskctl.control.collision.obstacles import Obstacle
from taskctl.control.limits.limit import Bounds, Limit, Rows
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]

DEFAULT_SAFETY_DISTANCE = 0.01
"""d_s [m]: the distance every checked pair keeps."""
DEFAULT_DETECTION_DISTANCE = 0.05
"""d_i [m]: pairs closer than this get a row."""
DEFAULT_DAMPER_SPEED = 1.0
"""ξ [m/s]: the approach speed allowed at d_i, falling linearly to 0 at d_s."""
STEP_ALLOWANCE = 1e-3
"""[m] the damper aims this far outside d_s. A row is exact to first order only: each step
adds the second-order term of d(q) (about 1e-6 m at 1 rad/s and 2 ms), and near d_s that
accumulates to about term / (slope·dt), some 1e-4 m; aiming 1 mm out keeps it outside d_s."""


@dataclass(frozen=True)
class ClosestPair:
    """The closest checked pair: names (robot link first), signed distance [m], kind."""

    first: str
    second: str
    distance: float
    obstacle: bool

    def to_dict(self) -> dict[str, object]:
        """Status / recording form."""
        return {
            "pair": [self.first, self.second],
            "distance": self.distance,
            "obstacle": self.obstacle,
        }


class CollisionLimit(Limit):
    """Rows keeping every checked pair (self and obstacles) at least `safety_distance` apart.

    safety_distance d_s [m] >= 0, detection_distance d_i [m] > d_s, damper_speed ξ [m/s] > 0.
    `set_obstacles` swaps the obstacle set (a new geometry model, built by the caller's
    thread; the next compute_rows uses it). Rows only, no box.
    """

    has_box = False

    def __init__(
        self,
        robot: RobotModel,
        parts: Sequence[Part],
        *,
        exclude: Sequence[tuple[str, str]] = (),
        obstacles: Sequence[Obstacle] = (),
        safety_distance: float = DEFAULT_SAFETY_DISTANCE,
        detection_distance: float = DEFAULT_DETECTION_DISTANCE,
        damper_speed: float = DEFAULT_DAMPER_SPEED,
    ) -> None:
        if not (math.isfinite(safety_distance) and safety_distance >= 0.0):
            raise TaskDefinitionError(
                f"collision limit: safety_distance must be >= 0 [m], got {safety_distance}"
            )
        if not (
            math.isfinite(detection_distance)
            and detection_distance > safety_distance + 2 * STEP_ALLOWANCE
        ):
            raise TaskDefinitionError(
                "collision limit: detection_distance must exceed safety_distance "
                f"({safety_distance} m) by more than {2 * STEP_ALLOWANCE} m, "
                f"got {detection_distance}"
            )
        if not (math.isfinite(damper_speed) and damper_speed > 0.0):
            raise TaskDefinitionError(
                f"collision limit: damper_speed must be > 0 [m/s], got {damper_speed}"
            )
        self.robot = robot
        self.parts = tuple(parts)
        self.exclude = tuple(exclude)
        self.safety_distance = float(safety_distance)
        self.detection_distance = float(detection_distance)
        self.damper_speed = float(damper_speed)
        self._aim = self.safety_distance + STEP_ALLOWANCE
        self._slope = self.damper_speed / (self.detection_distance - self._aim)
        model = robot.model
        masks = np.zeros((model.njoints, model.nv))
        for j in range(1, model.njoints):
            for k in model.supports[j]:
                if k > 0:
                    joint = model.joints[k]
                    masks[j, joint.idx_v : joint.idx_v + joint.nv] = 1.0
        self._masks = masks
        n = robot.nq
        self._box = Bounds(np.full(n, -np.inf), np.full(n, np.inf))
        self.collision_model = CollisionModel(robot, self.parts, obstacles, self.exclude)
        self._nearest: tuple[CollisionModel, int, float] | None = None
        self._noted: CapsuleScene | None = None
        """The scene whose `nearest` is the closest pair, when the fused tick measured it."""
        self._scene: tuple[CollisionModel, CapsuleScene | None] | None = None
        self._masks_of: tuple[CollisionModel, FloatArray] | None = None
        self._witness = np.empty((8, 3, 3))
        self.rows_last = 0
        """Rows of the last compute_rows (pairs closer than d_i)."""
        self.row_pairs: tuple[int, ...] = ()
        """Pair index (into collision_model.pairs) of each row of the last compute_rows."""
        self.row_distances: tuple[float, ...] = ()
        """Signed distance [m] of each row's pair at the last compute_rows."""

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        """The obstacle set in use."""
        return self.collision_model.obstacles

    def build(self, obstacles: Sequence[Obstacle]) -> CollisionModel:
        """The geometry of this robot with `obstacles` (any thread; `use` swaps it in)."""
        return CollisionModel(self.robot, self.parts, obstacles, self.exclude)

    def use(self, collision_model: CollisionModel) -> None:
        """Swap in a model from `build` (one assignment: call between ticks)."""
        self.collision_model = collision_model

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Replace the obstacles: build, then use."""
        self.use(self.build(obstacles))

    def fused_scene(self) -> CapsuleScene | None:
        """The collision model in use as the fused C tick's scene (None: not capsules only).

        Built on first use after `use` or `set_obstacles` swapped the model (capsule_scene.py).
        """
        cm = self.collision_model
        cached = self._scene
        if cached is None or cached[0] is not cm:
            cached = self._scene = (cm, capsule_scene(cm, self.detection_distance))
        return cached[1]

    def note_nearest(self, scene: CapsuleScene) -> None:
        """This tick's closest pair is the one the fused C tick measured in `scene` (>= d_i).

        The state compute_rows leaves when no pair is within d_i: no rows, and `closest()`
        that pair (read from scene.nearest when asked, so a tick pays for no conversion).
        """
        if self.rows_last:
            self.rows_last = 0
            self.row_pairs = ()
            self.row_distances = ()
        self._noted = scene

    def compute_bounds(self, configuration: Configuration, dt: float) -> Bounds:
        """No box: the limit is rows only (see compute_rows)."""
        return self._box

    def compute_rows(self, configuration: Configuration, dt: float) -> Rows | None:
        """One row per pair closer than d_i (None when there is none), nearest pair first.

        Every pair's exact distance is computed in C++ by one `pinocchio.computeDistances`
        call, which also returns the closest pair; while that one is at least d_i away (the
        usual tick) nothing else is read. Otherwise each pair's distance is read from the same
        call's results (no pair is computed twice) and the near ones get rows.
        """
        cm = self.collision_model
        self.rows_last = 0
        self.row_pairs = ()
        self.row_distances = ()
        self._noted = None
        results = cm.results
        if not results:
            self._nearest = None
            return None
        model, data = self.robot.model, configuration.data
        geometry, gdata = cm.geometry, cm.data
        pin.updateGeometryPlacements(model, data, geometry, gdata)
        k = int(pin.computeDistances(geometry, gdata))
        d = results[k].min_distance
        self._nearest = (cm, k, d)
        d_i = self.detection_distance
        if d >= d_i:
            return None
        near = sorted((r.min_distance, j) for j, r in enumerate(results) if r.min_distance < d_i)
        m = len(near)
        witness = self._witness
        if m > witness.shape[0]:  # more near pairs than ever: grow
            witness = self._witness = np.empty((2 * m, 3, 3))
        for row, (_, j) in enumerate(near):
            result = results[j]
            witness[row, 0] = result.normal
            witness[row, 1] = result.getNearestPoint1()
            witness[row, 2] = result.getNearestPoint2()
        found = [j for _, j in near]
        distances = [dist for dist, _ in near]
        self.rows_last = m
        self.row_pairs = tuple(found)
        self.row_distances = tuple(distances)
        C = np.empty((m, model.nv))
        lower = np.empty(m)
        # ḋ = nᵀ (v(p2) − v(p1)), v(p) = v_O + ω × p, nᵀ (ω × p) = (p × n)ᵀ ω; lower: bound()
        masks = self._pair_masks(cm)
        _kernel.collision_rows(
            witness, data.J, masks, found, distances, self._aim, self._slope, dt, C, lower
        )
        return Rows(C, lower, np.full(m, np.inf))

    def _pair_masks(self, cm: CollisionModel) -> FloatArray:
        """(2, P, nv): 1 where a joint moves pair k's first (0) / second (1) geometry."""
        cached = self._masks_of
        if cached is None or cached[0] is not cm:
            masks = self._masks[cm.bodies[cm.pairs.T]] if len(cm.pairs) else self._masks[:0]
            cached = self._masks_of = (cm, masks)
        return cached[1]

    def bound(self, d: float, dt: float) -> float:
        """Lower bound on ḋ [m/s] for a pair at signed distance d [m] and a step of dt [s].

        The damper aims at d_s + STEP_ALLOWANCE (see there); at or inside that distance the
        pair may only separate (0).
        """
        excess = d - self._aim
        if excess <= 0.0:
            return 0.0
        return -min(self._slope * excess, excess / dt)

    def closest(self, configuration: Configuration | None = None) -> ClosestPair | None:
        """The closest checked pair and its exact distance (None: no pairs).

        With a configuration: measured at its q (e.g. while the controller holds, when no
        rows are computed); without: the one found by the last compute_rows or fused tick.
        """
        if configuration is not None:
            cm = self.collision_model
            self._noted = None
            if cm.pairs.shape[0] == 0:
                return None
            model, data = self.robot.model, configuration.data
            pin.updateGeometryPlacements(model, data, cm.geometry, cm.data)
            k = int(pin.computeDistances(cm.geometry, cm.data))
            d = float(pin.computeDistance(cm.geometry, cm.data, k).min_distance)
            self._nearest = (cm, k, d)
        noted = self._noted
        if noted is not None:  # the fused tick's: pair index, distance
            self._noted = None
            k, d = noted.nearest.tolist()
            self._nearest = None if k < 0 else (noted.model, int(k), d)
        if self._nearest is None:
            return None
        cm, k, d = self._nearest
        first, second = cm.pair_names(k)
        return ClosestPair(first, second, d, bool(k >= cm.self_pairs))

    def __repr__(self) -> str:
        return (
            f"CollisionLimit(parts={len(self.parts)}, obstacles={len(self.obstacles)}, "
            f"safety_distance={self.safety_distance}, "
            f"detection_distance={self.detection_distance}, damper_speed={self.damper_speed})"
        )


__all__ = [
    "DEFAULT_DAMPER_SPEED",
    "DEFAULT_DETECTION_DISTANCE",
    "DEFAULT_SAFETY_DISTANCE",
    "ClosestPair",
    "CollisionLimit",
]
