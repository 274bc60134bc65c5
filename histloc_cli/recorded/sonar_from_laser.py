"""A Pioneer 2DX pseudo-sonar ring derived from a laser scan (``histloc import carmen --sonar-from-laser``).

This is **not** sonar data: it is what an ideal sonar would read if its echo came from the nearest laser
return inside its cone. For each scan and each covered transducer ``k`` (mount ``(x_k, y_k, yaw_k)`` in
``base_link``, DESIGN.md "Robot defaults"), every laser return is moved into ``base_link`` through the laser
mount; the pseudo-sonar reads the smallest distance from the transducer to a return whose bearing from
the transducer lies within ``±cone/2`` of ``yaw_k`` (a cone of :data:`CONE_DEG` = 15 deg, Stage's sonar
beam; the messages carry it as ``field_of_view``). A return closer than the minimum range reads the
minimum range (a sonar cannot measure closer); no return within the maximum range (5 m) reads ``+inf``
(REP 117: no echo). Specular reflection, crosstalk and the sonar's wide lobe are not modelled.

Coverage: transducer ``k`` is covered when the laser sees in its direction, i.e. its bearing lies within
the laser's angular span widened by half the cone, and, unless the laser covers the full circle, the
transducer sits at or ahead of the robot's centre (``x_k >= 0``). A 180 deg laser covers the 8 front
sonars (bearings ±10, ±30, ±50, ±90 deg); a full-circle laser all 16.
"""

from __future__ import annotations

import math

import numpy as np

#: Cone of each pseudo-sonar [deg] (full angle; Stage's sonar beam).
CONE_DEG = 15.0
RANGE_MIN_M = 0.1
RANGE_MAX_M = 5.0
#: What the metadata's ``sensor`` key says of a pseudo-sonar log.
SENSOR_DESCRIPTION = "pseudo-sonar from laser (min range in a 15 deg cone at each Pioneer sonar bearing)"


def pioneer_mounts() -> np.ndarray:
    """float64 (16, 3): the Pioneer 2DX ring from ARIA's ``p2dx.p`` (x [m], y [m], yaw [rad]), index order."""
    front = [(69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10)]
    rear = [(-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170)]

    def ring(half: list[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
        return half + [(x, -y, -h) for (x, y, h) in reversed(half)]

    rows = [(x / 1000.0, y / 1000.0, math.radians(h)) for x, y, h in ring(front) + ring(rear)]
    return np.array(rows, dtype=np.float64)


def covered_sonars(
    mounts: np.ndarray,
    *,
    laser_mount: tuple[float, float, float],
    angle_min_rad: float,
    angle_max_rad: float,
    cone_deg: float = CONE_DEG,
) -> np.ndarray:
    """Indices (int64) of the transducers the laser covers (module docstring)."""
    m = np.asarray(mounts, dtype=np.float64).reshape(-1, 3)
    half = 0.5 * math.radians(cone_deg)
    span = angle_max_rad - angle_min_rad
    if span >= 2.0 * math.pi - 2.0 * half:
        return np.arange(m.shape[0], dtype=np.int64)
    # transducer bearing in the laser's frame, wrapped to within pi of the middle of the laser's span
    mid = 0.5 * (angle_min_rad + angle_max_rad)
    rel = np.remainder(m[:, 2] - laser_mount[2] - mid + math.pi, 2.0 * math.pi) - math.pi + mid
    inside = (rel >= angle_min_rad - half - 1e-9) & (rel <= angle_max_rad + half + 1e-9)
    return np.flatnonzero(inside & (m[:, 0] >= 0.0)).astype(np.int64)


def pseudo_sonar_ranges(
    ranges_m: np.ndarray,
    *,
    angle_min_rad: float,
    angle_increment_rad: float,
    laser_max_m: float,
    laser_mount: tuple[float, float, float],
    sonar_mounts: np.ndarray,
    cone_deg: float = CONE_DEG,
    range_min_m: float = RANGE_MIN_M,
    range_max_m: float = RANGE_MAX_M,
    chunk: int = 512,
) -> np.ndarray:
    """float32 (N, K): pseudo-sonar readings of N scans ``ranges_m`` (N, n) for K transducers
    ``sonar_mounts`` (K, 3) (module docstring); ``+inf`` where no return lies in the cone within
    ``range_max_m``. Laser readings ``>= laser_max_m`` (no return), non-finite or <= 0 are ignored."""
    r_all = np.asarray(ranges_m, dtype=np.float64)
    n_scans, n_beams = r_all.shape
    sm = np.asarray(sonar_mounts, dtype=np.float64).reshape(-1, 3)
    beam = angle_min_rad + angle_increment_rad * np.arange(n_beams)
    lx, ly, lyaw = laser_mount
    ang = lyaw + beam  # beam directions in base_link
    cos_a, sin_a = np.cos(ang), np.sin(ang)
    half = 0.5 * math.radians(cone_deg)
    out = np.full((n_scans, sm.shape[0]), np.inf, dtype=np.float32)
    for lo in range(0, n_scans, chunk):
        r = r_all[lo : lo + chunk]
        valid = np.isfinite(r) & (r > 0.0) & (r < laser_max_m)
        px = lx + r * cos_a  # (c, n) returns in base_link
        py = ly + r * sin_a
        for k, (sx, sy, syaw) in enumerate(sm.tolist()):
            dx, dy = px - sx, py - sy
            dist = np.hypot(dx, dy)
            bearing = np.arctan2(dy, dx) - syaw
            bearing = np.remainder(bearing + math.pi, 2.0 * math.pi) - math.pi
            ok = valid & (np.abs(bearing) <= half)
            d = np.where(ok, dist, np.inf).min(axis=1)
            d = np.where(d < range_min_m, range_min_m, d)
            d = np.where(d <= range_max_m, d, np.inf)
            out[lo : lo + chunk, k] = d.astype(np.float32)
    return out
