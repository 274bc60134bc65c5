"""Measurement models of the MCL baseline: likelihood field and beam model, for laser and sonar.

*Likelihood field* (Probabilistic Robotics Table 6.3; AMCL ``likelihood_field``): a beam's end point is
projected into the map and scored by the distance d to the nearest occupied cell,
``p_k = z_hit exp(-d^2 / (2 sigma_hit^2)) + z_rand / z_max``, with d capped at ``likelihood_max_dist``
(also off the map). Readings at or beyond the maximum range carry no end point and are skipped, as AMCL
skips them. The distances come from an exact Euclidean distance transform of the map
(:func:`histloc_cli.distance.distance_to_obstacle_m`, the project's one, shared with the simulator), and the
Gaussian factor is tabulated once per cell (:func:`build_likelihood_field`), so a lookup is one load.

*Beam model* (Table 6.1; AMCL ``beam``): the expected range z* is ray cast through the map from the
particle's sensor pose with the project's grid traversal
(:func:`histloc_cli.localize.hybrid_map._ray_distance`: unknown cells and the map border stop a ray, as
in AMCL's ``map_calc_range``); for a sonar the minimum over ``cone_rays`` rays spread across the cone is
the first echo. As AMCL (amcl_laser.cpp)::

    p_k  = z_hit exp(-(z - z*)^2 / (2 sigma_hit^2))
         + z_short lambda exp(-lambda z)        if z < z*
         + z_max                                if z >= z_max (no echo)
         + z_rand / z_max                       if z < z_max

*Combination* of the K beams: AMCL's ``1 + sum_k p_k^3`` (mode 0) or the textbook product (mode 1, as
``sum_k log p_k``). Both kernels return the log of the combined likelihood per particle.

Beam geometry is given in the robot frame at the update time (sensor pose x, y, yaw per beam), so the
readings of a sonar ring fired while the robot moved are placed where odometry says they were taken.
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.distance import distance_to_obstacle_m
from histloc_cli.jit import njit
from histloc_cli.localize.hybrid_map import _ray_distance
from histloc_cli.maps import GridMap

COMBINE_AMCL = 0
COMBINE_PRODUCT = 1



def build_likelihood_field(
    grid: GridMap, *, sigma_hit_m: float, max_dist_m: float, dist_m: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """The Gaussian factor ``exp(-d^2 / (2 sigma^2))`` per map cell, d the distance [m] to the nearest
    occupied cell capped at ``max_dist_m``; and the same factor at the cap (used off the map).

    Returns (float32 (H, W), float); float32 halves the table the kernel looks up at random. Only occupied
    cells are obstacles (AMCL ``map_update_cspace``). ``dist_m``: :func:`map_distance_m` of ``grid`` when
    the caller has it already (one distance transform for several fields of the same map).
    """
    if dist_m is None:
        dist_m = map_distance_m(grid)
    dist_m = np.minimum(dist_m, max_dist_m)
    two_s2 = 2.0 * sigma_hit_m * sigma_hit_m
    table = np.exp(-(dist_m * dist_m) / two_s2).astype(np.float32)
    return table, float(np.float32(math.exp(-(max_dist_m * max_dist_m) / two_s2)))


def map_distance_m(grid: GridMap) -> np.ndarray:
    """float64 (H, W): distance [m] from each cell to the nearest occupied cell (inf without any)."""
    return distance_to_obstacle_m(np.ascontiguousarray(grid.occupancy == 100), grid.resolution_m)


@njit
def likelihood_field_loglik(
    poses: np.ndarray,
    beams: np.ndarray,
    ranges_m: np.ndarray,
    range_max_m: np.ndarray,
    field: np.ndarray,
    far_value: float,
    origin_x_m: float,
    origin_y_m: float,
    resolution_m: float,
    z_hit: float,
    z_rand: float,
    combine: int,
    out: np.ndarray,
) -> None:
    """Log-likelihood of the beams for every particle with the likelihood field (Table 6.3).

    ``poses`` float64 (N, 3) frame map; ``beams`` float64 (K, 3) sensor pose in the robot frame (x, y [m],
    yaw [rad]); ``ranges_m``, ``range_max_m`` float64 (K,); ``field`` float32 (H, W) from
    :func:`build_likelihood_field`; ``out`` float64 (N,). Beams with a range >= range max (or not finite)
    are skipped.
    """
    k_all = beams.shape[0]
    h, w = field.shape
    # end points in the robot frame (the same for every particle), of the beams with an echo only
    ex = np.empty(k_all)
    ey = np.empty(k_all)
    rnd = np.empty(k_all)
    k_beams = 0
    for k in range(k_all):
        r = ranges_m[k]
        if math.isfinite(r) and r < range_max_m[k]:
            ex[k_beams] = beams[k, 0] + r * math.cos(beams[k, 2])
            ey[k_beams] = beams[k, 1] + r * math.sin(beams[k, 2])
            rnd[k_beams] = z_rand / range_max_m[k]
            k_beams += 1
    inv_res = 1.0 / resolution_m
    n = poses.shape[0]
    # each particle's pose in cell units (one multiply-add per coordinate and beam below)
    ox = np.empty(n)
    oy = np.empty(n)
    cr = np.empty(n)
    sr = np.empty(n)
    acc = np.empty(n)
    for i in range(n):
        ox[i] = (poses[i, 0] - origin_x_m) * inv_res
        oy[i] = (poses[i, 1] - origin_y_m) * inv_res
        cr[i] = math.cos(poses[i, 2]) * inv_res
        sr[i] = math.sin(poses[i, 2]) * inv_res
        acc[i] = 1.0 if combine == COMBINE_AMCL else 0.0
    # beams outside, particles inside: one beam's end points over a concentrated cloud fall in a small
    # patch of the table, which stays in cache; the lookups and the arithmetic in separate loops (5 000
    # particles x 60 beams, Intel lab map, CPU time: one loop per particle 1.50 ms, this 1.13 ms)
    flat = field.reshape(-1)
    g = np.empty(n)
    for k in range(k_beams):
        bx = ex[k]
        by = ey[k]
        r0 = rnd[k]
        for i in range(n):  # the lookups (a gather) ...
            gx = ox[i] + cr[i] * bx - sr[i] * by
            gy = oy[i] + sr[i] * bx + cr[i] * by
            v = far_value
            if gx >= 0.0 and gy >= 0.0 and gx < w and gy < h:
                v = flat[int(gy) * w + int(gx)]
            g[i] = v
        if combine == COMBINE_AMCL:  # ... then the arithmetic, in loops the compiler can vectorize
            for i in range(n):
                pz = z_hit * g[i] + r0
                acc[i] += pz * pz * pz
        else:
            for i in range(n):
                pz = z_hit * g[i] + r0
                acc[i] += math.log(pz) if pz > 0.0 else -1.0e300
    for i in range(n):
        out[i] = math.log(acc[i]) if combine == COMBINE_AMCL else acc[i]


@njit
def beam_pz(
    z: float,
    z_star: float,
    z_max_m: float,
    z_hit: float,
    z_short: float,
    z_max: float,
    z_rand: float,
    sigma_hit_m: float,
    lambda_short: float,
) -> float:
    """One beam's AMCL beam-model probability for measured range ``z`` and expected ``z_star`` [m]."""
    d = z - z_star
    pz = z_hit * math.exp(-(d * d) / (2.0 * sigma_hit_m * sigma_hit_m))
    if d < 0.0:
        pz += z_short * lambda_short * math.exp(-lambda_short * z)
    if z >= z_max_m:
        pz += z_max
    else:
        pz += z_rand / z_max_m
    return pz


@njit
def beam_model_loglik(
    poses: np.ndarray,
    beams: np.ndarray,
    ranges_m: np.ndarray,
    range_max_m: np.ndarray,
    half_angle_rad: np.ndarray,
    cone_rays: int,
    obstacles: np.ndarray,
    origin_x_m: float,
    origin_y_m: float,
    resolution_m: float,
    z_hit: float,
    z_short: float,
    z_max: float,
    z_rand: float,
    sigma_hit_m: float,
    lambda_short: float,
    combine: int,
    out: np.ndarray,
) -> None:
    """Log-likelihood of the beams for every particle with the beam model (Table 6.1, AMCL's terms).

    ``obstacles`` uint8 (H, W), nonzero where a ray stops (occupied or unknown); ``half_angle_rad`` (K,) the
    cone half angle, over which ``cone_rays`` rays are spread (1: along the axis). A range that is not
    finite or >= range max counts as a max-range reading (``z = z_max``). Other arguments as
    :func:`likelihood_field_loglik`.
    """
    k_beams = beams.shape[0]
    inv_res = 1.0 / resolution_m
    for i in range(poses.shape[0]):
        c = math.cos(poses[i, 2])
        s = math.sin(poses[i, 2])
        acc = 1.0 if combine == COMBINE_AMCL else 0.0
        for k in range(k_beams):
            zmax_m = range_max_m[k]
            px = (poses[i, 0] + c * beams[k, 0] - s * beams[k, 1] - origin_x_m) * inv_res
            py = (poses[i, 1] + s * beams[k, 0] + c * beams[k, 1] - origin_y_m) * inv_res
            axis = poses[i, 2] + beams[k, 2]
            best = math.inf
            for j in range(cone_rays):
                a = axis
                if cone_rays > 1:
                    a = axis + half_angle_rad[k] * (2.0 * j / (cone_rays - 1) - 1.0)
                dist = _ray_distance(obstacles, px, py, math.cos(a), math.sin(a), zmax_m * inv_res)
                if dist < best:
                    best = dist
            z_star = min(best * resolution_m, zmax_m)
            z = ranges_m[k]
            if not math.isfinite(z) or z > zmax_m:
                z = zmax_m
            pz = beam_pz(z, z_star, zmax_m, z_hit, z_short, z_max, z_rand, sigma_hit_m, lambda_short)
            if combine == COMBINE_AMCL:
                acc += pz * pz * pz
            else:
                acc += math.log(pz) if pz > 0.0 else -1.0e300
        out[i] = math.log(acc) if combine == COMBINE_AMCL else acc
