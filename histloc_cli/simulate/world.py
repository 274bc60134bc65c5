"""The simulated world: the map as the sonar and the robot body meet it.

The world is the scenario's occupancy grid with its ``world_changes`` applied
(:mod:`~histloc_cli.simulate.changes`): occupied cells (100) are solid, free and unknown cells are empty
space (nothing echoes there, nothing blocks the robot), and the robot may not leave the grid. The
robot body is a disc of ``robot.radius_m``; it *overlaps* an occupied cell when the distance from its
centre to the cell's square is below the radius (:func:`_body_overlaps`). The physics step refuses a
move into overlap (the robot stalls and only turns), which the driver avoids by keeping clear of walls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from histloc_cli.distance import distance_to_obstacle_m
from histloc_cli.jit import njit
from histloc_cli.maps import OCCUPIED, GridMap
from histloc_cli.simulate.raycast import padded_occupancy

_HALF_DIAGONAL = math.sqrt(0.5)  # half the diagonal of a unit cell


@dataclass(frozen=True)
class World:
    """The arrays every kernel of one simulation reads (built once per map)."""

    grid: GridMap
    occupied: np.ndarray  # uint8 (H, W): 1 = occupied
    padded: np.ndarray  # uint8 (H + 2, W + 2): occupied with a free border, for the ray caster
    clearance_m: np.ndarray  # float64 (H, W): cell centre -> nearest occupied cell centre [m]; inf if none


def build_world(grid: GridMap) -> World:
    occupied = np.ascontiguousarray(grid.occupancy == OCCUPIED, dtype=np.uint8)
    if occupied.any():
        clearance = distance_to_obstacle_m(occupied, grid.resolution_m)
    else:
        clearance = np.full(occupied.shape, np.inf)
    return World(grid, occupied, padded_occupancy(grid), np.ascontiguousarray(clearance))


@njit
def _body_overlaps(
    occupied: np.ndarray,
    clearance_m: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x_m: float,
    y_m: float,
    radius_m: float,
) -> bool:
    """True if a disc of ``radius_m`` at ``(x_m, y_m)`` overlaps an occupied cell or reaches outside the
    grid. ``occupied``: uint8 (H, W); ``clearance_m``: float64 (H, W) as in :class:`World`.

    Fast path: the nearest occupied square is at least ``clearance - |p - c| - res / sqrt 2`` away from
    the point ``p`` in the cell with centre ``c``; only when that bound is below the radius are the cells
    under the disc's bounding box tested one by one.
    """
    h, w = occupied.shape
    if (
        x_m - radius_m < origin_x_m
        or y_m - radius_m < origin_y_m
        or x_m + radius_m > origin_x_m + w * resolution_m
        or y_m + radius_m > origin_y_m + h * resolution_m
    ):
        return True
    col = int(math.floor((x_m - origin_x_m) / resolution_m))
    row = int(math.floor((y_m - origin_y_m) / resolution_m))
    col = min(max(col, 0), w - 1)
    row = min(max(row, 0), h - 1)
    cx = origin_x_m + (col + 0.5) * resolution_m
    cy = origin_y_m + (row + 0.5) * resolution_m
    bound = clearance_m[row, col] - math.hypot(x_m - cx, y_m - cy) - _HALF_DIAGONAL * resolution_m
    if bound >= radius_m:
        return False
    c0 = max(int(math.floor((x_m - radius_m - origin_x_m) / resolution_m)), 0)
    c1 = min(int(math.floor((x_m + radius_m - origin_x_m) / resolution_m)), w - 1)
    r0 = max(int(math.floor((y_m - radius_m - origin_y_m) / resolution_m)), 0)
    r1 = min(int(math.floor((y_m + radius_m - origin_y_m) / resolution_m)), h - 1)
    r2 = radius_m * radius_m
    for r in range(r0, r1 + 1):
        y_lo = origin_y_m + r * resolution_m
        dy = max(y_lo - y_m, 0.0, y_m - (y_lo + resolution_m))
        for c in range(c0, c1 + 1):
            if not occupied[r, c]:
                continue
            x_lo = origin_x_m + c * resolution_m
            dx = max(x_lo - x_m, 0.0, x_m - (x_lo + resolution_m))
            if dx * dx + dy * dy < r2:
                return True
    return False


def body_overlaps(world: World, x_m: float, y_m: float, radius_m: float) -> bool:
    """True if the robot body (disc of ``radius_m`` [m]) at ``(x_m, y_m)`` [m, frame map] overlaps an occupied
    cell or leaves the map."""
    if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(radius_m) and radius_m >= 0):
        raise ValueError(f"position and radius must be finite (radius >= 0), got ({x_m}, {y_m}), {radius_m}")
    g = world.grid
    return bool(
        _body_overlaps(
            world.occupied,
            world.clearance_m,
            g.resolution_m,
            g.origin_x_m,
            g.origin_y_m,
            float(x_m),
            float(y_m),
            float(radius_m),
        )
    )
