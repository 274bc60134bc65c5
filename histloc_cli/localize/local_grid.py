"""§2: the local occupancy grid, built from recent range readings with an inverse sensor model.

The grid has ``n x n`` cells of ``res`` metres, is aligned with the map axes (rotated by the heading the
caller gives) and centred on the robot: the robot centre is the corner shared by cells ``n/2 - 1`` and
``n/2``. Cell ``(r, c)`` covers ``x in [(c - n/2) res, (c - n/2 + 1) res)``,
``y in [(r - n/2) res, (r - n/2 + 1) res)`` relative to the robot, row 0 at the smallest y (like
:class:`histloc_cli.maps.GridMap`).

Inverse sensor model (one cone per reading): cells inside the cone closer than ``range - arc/2`` are
evidence for *empty*, cells on the arc ``|d - range| <= arc/2`` evidence for *occupied*. Evidence adds
up as log-odds over the window; the state is O (100) above ``occupied_threshold``, E (0) below
``-free_threshold`` and U (-1) otherwise, also where nothing was seen. A laser beam is a narrow cone.
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.jit import njit

STATE_OCCUPIED = 100
STATE_EMPTY = 0
STATE_UNKNOWN = -1


@njit
def _accumulate_cones(
    sensor_x_m: np.ndarray,
    sensor_y_m: np.ndarray,
    sensor_yaw_rad: np.ndarray,
    range_m: np.ndarray,
    half_angle_rad: np.ndarray,
    occupied_arc: np.ndarray,
    n: int,
    res_m: float,
    arc_half_m: float,
    logodds_occupied: float,
    logodds_free: float,
    logodds: np.ndarray,
) -> None:
    """Add the cone of every reading to ``logodds`` (float64 (n, n)), in place.

    Sensor poses are relative to the robot centre in map-aligned axes, float64 (K,) each;
    ``occupied_arc`` (bool (K,)) is False for readings without echo, whose cones are only empty.
    """
    half = n // 2
    for k in range(sensor_x_m.shape[0]):
        r = range_m[k]
        if not (r > 0.0):
            continue
        sx = sensor_x_m[k]
        sy = sensor_y_m[k]
        ux = math.cos(sensor_yaw_rad[k])
        uy = math.sin(sensor_yaw_rad[k])
        cos_half = math.cos(half_angle_rad[k])
        reach = r + arc_half_m
        # bounding box of the sector: apex, both arc ends, and the axis-extreme points inside the sector
        xs0 = sx
        xs1 = sx
        ys0 = sy
        ys1 = sy
        for sgn in (-1.0, 0.0, 1.0):
            a = sensor_yaw_rad[k] + sgn * half_angle_rad[k]
            px = sx + reach * math.cos(a)
            py = sy + reach * math.sin(a)
            xs0 = min(xs0, px)
            xs1 = max(xs1, px)
            ys0 = min(ys0, py)
            ys1 = max(ys1, py)
        for q in range(4):
            a = q * 0.5 * math.pi
            da = math.atan2(math.sin(a - sensor_yaw_rad[k]), math.cos(a - sensor_yaw_rad[k]))
            if abs(da) <= half_angle_rad[k]:
                px = sx + reach * math.cos(a)
                py = sy + reach * math.sin(a)
                xs0 = min(xs0, px)
                xs1 = max(xs1, px)
                ys0 = min(ys0, py)
                ys1 = max(ys1, py)
        c0 = max(0, int(math.floor(xs0 / res_m)) + half - 1)
        c1 = min(n - 1, int(math.floor(xs1 / res_m)) + half + 1)
        r0 = max(0, int(math.floor(ys0 / res_m)) + half - 1)
        r1 = min(n - 1, int(math.floor(ys1 / res_m)) + half + 1)
        # branch-free cell test, so the compiler vectorizes the row; adding 0.0 outside the cone and
        # x + (-l) for x - l leave every sum bit-identical to the per-cell if/continue form
        occ_value = logodds_occupied if occupied_arc[k] else 0.0
        near = r - arc_half_m
        half_res = 0.5 * res_m
        for row in range(r0, r1 + 1):
            cy = (row - half + 0.5) * res_m - sy
            lrow = logodds[row]
            for col in range(c0, c1 + 1):
                cx = (col - half + 0.5) * res_m - sx
                d = math.sqrt(cx * cx + cy * cy)
                along = cx * ux + cy * uy
                across = abs(cx * uy - cy * ux)
                # inside the reach, ahead of the sensor, and inside the cone or (narrow beams) within half a
                # cell of its axis
                inside = (d <= reach) & (along > 0.0) & ((along >= cos_half * d) | (across <= half_res))
                lrow[np.uint64(col)] += (-logodds_free if d < near else occ_value) if inside else 0.0


@njit
def _classify(
    logodds: np.ndarray, occupied_threshold: float, free_threshold: float, states: np.ndarray
) -> None:
    """States (int8 (n, n)): 100 where log-odds >= occupied_threshold, 0 where <= -free_threshold, else -1."""
    n0, n1 = logodds.shape
    for r in range(n0):
        for c in range(n1):
            v = logodds[r, c]
            if v >= occupied_threshold:
                states[r, c] = 100
            elif v <= -free_threshold:
                states[r, c] = 0
            else:
                states[r, c] = -1


def build_local_grid(
    *,
    sensor_x_m: np.ndarray,
    sensor_y_m: np.ndarray,
    sensor_yaw_rad: np.ndarray,
    range_m: np.ndarray,
    half_angle_rad: np.ndarray,
    occupied_arc: np.ndarray,
    size_cells: int,
    resolution_m: float,
    arc_thickness_m: float,
    logodds_occupied: float,
    logodds_free: float,
    occupied_threshold: float,
    free_threshold: float,
) -> np.ndarray:
    """The local grid (int8 (n, n), 100/0/-1) from K readings placed relative to the robot centre.

    All per-reading arrays have shape (K,); poses are in map-aligned axes centred on the robot [m, rad].
    """
    k = sensor_x_m.shape[0]
    arrays = (sensor_y_m, sensor_yaw_rad, range_m, half_angle_rad, occupied_arc)
    if any(a.shape != (k,) for a in arrays):
        raise ValueError("all per-reading arrays must have the same shape (K,)")
    if size_cells <= 0 or size_cells % 2 or resolution_m <= 0:
        raise ValueError("size_cells must be even and > 0, resolution_m > 0")
    logodds = np.zeros((size_cells, size_cells), dtype=np.float64)
    _accumulate_cones(
        np.ascontiguousarray(sensor_x_m, dtype=np.float64),
        np.ascontiguousarray(sensor_y_m, dtype=np.float64),
        np.ascontiguousarray(sensor_yaw_rad, dtype=np.float64),
        np.ascontiguousarray(range_m, dtype=np.float64),
        np.ascontiguousarray(half_angle_rad, dtype=np.float64),
        np.ascontiguousarray(occupied_arc, dtype=np.bool_),
        int(size_cells),
        float(resolution_m),
        0.5 * float(arc_thickness_m),
        float(logodds_occupied),
        float(logodds_free),
        logodds,
    )
    states = np.empty((size_cells, size_cells), dtype=np.int8)
    _classify(logodds, float(occupied_threshold), float(free_threshold), states)
    return states


def place_readings(
    *,
    reading_sensor_odom: np.ndarray,
    robot_odom: np.ndarray,
    heading_rad: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Place readings relative to the current robot pose, in map-aligned axes.

    ``reading_sensor_odom`` is float64 (K, 3): each reading's sensor pose in frame ``odom`` at its own
    stamp; ``robot_odom`` the robot's current odometry pose (3,). The odometry delta since each reading's
    stamp moves it into the current robot frame, and ``heading_rad`` (compass or estimate) rotates that
    frame onto the map axes. Returns x [m], y [m], yaw [rad], each (K,).
    """
    dx = reading_sensor_odom[:, 0] - robot_odom[0]
    dy = reading_sensor_odom[:, 1] - robot_odom[1]
    rot = heading_rad - robot_odom[2]
    c = math.cos(rot)
    s = math.sin(rot)
    return c * dx - s * dy, s * dx + c * dy, reading_sensor_odom[:, 2] + rot
