"""World changes: the simulated world differs from the map the localizer is given.

``world_changes`` in the scenario (:class:`histloc_cli.scenario.BoxChange`, :class:`ClearChange`) are
rotated rectangles applied, in list order, to a copy of the map's occupancy grid: a ``box`` makes every
cell whose centre lies inside the rectangle occupied (furniture that was moved there), a ``clear`` makes
those cells free (furniture that is gone). The result is the simulation's world: the sonar casts on it,
the robot collides with it and the navigation plans on it (the robot is driven round a box as a person
steering it would). ``/map`` in the log stays the original map, so the localizer meets a world that
disagrees with its map, as after any refurnishing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from histloc_cli.maps import FREE, OCCUPIED, GridMap
from histloc_cli.scenario import BoxChange, WorldChange


def rectangle_cells(
    grid: GridMap, x_m: float, y_m: float, size_x_m: float, size_y_m: float, yaw_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` (int64 arrays) of the cells of ``grid`` whose centres lie inside the rectangle
    centred at ``(x, y)`` [m, frame map] with sides ``size_x`` along its own x axis (turned ``yaw_rad`` from
    +x) and ``size_y``; only the cells under the rectangle's bounding circle are tested."""
    res = grid.resolution_m
    half = 0.5 * math.hypot(size_x_m, size_y_m)
    c0 = max(int(math.floor((x_m - half - grid.origin_x_m) / res)), 0)
    c1 = min(int(math.ceil((x_m + half - grid.origin_x_m) / res)), grid.width - 1)
    r0 = max(int(math.floor((y_m - half - grid.origin_y_m) / res)), 0)
    r1 = min(int(math.ceil((y_m + half - grid.origin_y_m) / res)), grid.height - 1)
    if c0 > c1 or r0 > r1:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    cx = grid.origin_x_m + (np.arange(c0, c1 + 1) + 0.5) * res
    cy = grid.origin_y_m + (np.arange(r0, r1 + 1) + 0.5) * res
    dx = cx[None, :] - x_m
    dy = cy[:, None] - y_m
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    u = c * dx + s * dy  # cell centre in the rectangle's own axes
    v = -s * dx + c * dy
    rows, cols = np.nonzero((np.abs(u) <= 0.5 * size_x_m) & (np.abs(v) <= 0.5 * size_y_m))
    return (rows + r0).astype(np.int64), (cols + c0).astype(np.int64)


def rectangle_mask(
    grid: GridMap, x_m: float, y_m: float, size_x_m: float, size_y_m: float, yaw_rad: float
) -> np.ndarray:
    """bool (H, W): :func:`rectangle_cells` as a mask over ``grid``."""
    mask = np.zeros((grid.height, grid.width), dtype=bool)
    mask[rectangle_cells(grid, x_m, y_m, size_x_m, size_y_m, yaw_rad)] = True
    return mask


def change_cells(grid: GridMap, change: WorldChange) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` of the cells ``change`` sets (:func:`rectangle_cells`)."""
    return rectangle_cells(
        grid, change.x_m, change.y_m, change.size_x_m, change.size_y_m, math.radians(change.yaw_deg)
    )


def apply_world_changes(grid: GridMap, changes: Sequence[WorldChange]) -> GridMap:
    """The simulated world: ``grid`` with ``changes`` applied in order (module docstring); ``grid`` itself
    when there are none. The returned map owns its occupancy array."""
    if not changes:
        return grid
    occupancy = grid.occupancy.copy()
    for change in changes:
        occupancy[change_cells(grid, change)] = OCCUPIED if isinstance(change, BoxChange) else FREE
    return replace(grid, occupancy=occupancy)
