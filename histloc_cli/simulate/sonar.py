"""The Pioneer 2DX sonar ring: cones, first echoes, specular reflection, multipath, dropouts, crosstalk.

One *firing* of transducer ``i`` at time ``t`` uses the robot's true pose at ``t`` (transducers fire one
after another, ``robot.sonar.firing_period_s`` apart, in ``firing_order``, while the robot moves). The
transducer sits at ``mount_i`` in ``base_link`` and looks along its yaw; its cone of ``beam_width_deg``
is sampled by ``rays_per_beam`` rays spread evenly from edge to edge (one ray: the axis only). Each ray is
cast on the map (:mod:`histloc_cli.simulate.raycast`) up to ``range_max_m``. Then, in this order:

1. *dropout* (``noise.sonar.dropout``): with its probability the firing hears nothing: ``+inf``;
2. *crosstalk* (``noise.sonar.crosstalk``): with its probability the transducer hears another one's ping
   instead; that transducer is drawn uniformly from the others and its echo (geometry, step 3) is read;
3. *first echo inside the cone*: a ray returns an echo when it hits a surface at an incidence angle (to
   the face normal) of at most ``critical_angle_deg``; steeper hits reflect away (*specular*). The reading
   is the shortest returning ray. If no ray returns but some ray hit, the echo is lost (``+inf``), except
   with ``multipath_probability`` it comes back the long way: the nearest ray is mirrored at the face it
   hit and cast on, and the reading is the total path ``r_1 + r_2`` (if that is within range). With
   ``noise.sonar.specular.enabled: false`` every ray returns (the reading is the nearest hit). People
   (:mod:`~histloc_cli.simulate.people`) are circles at their positions at the firing's time: a ray's hit
   is the nearer of the grid hit and the nearest circle hit, a circle's normal points from its centre
   through the hit point, and a multipath ray leaving a circle is mirrored at its tangent
   (``d - 2 (d . n) n``); a second leg meets grid and people alike;
4. *range noise* (``noise.sonar.range``): Gaussian with standard deviation
   ``sigma_m + sigma_fraction * r``;
5. readings beyond ``range_max_m`` (nothing in range, or pushed there by noise) are ``+inf``, readings
   below ``range_min_m`` are clamped to it.

Random draws per firing, made up front in this order by the caller: one standard normal (range noise) and
four uniforms (dropout, crosstalk, crosstalk partner, multipath), whether or not an effect is enabled, so
switching one effect off leaves the others' draws unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from histloc_cli.jit import njit, njit_parallel
from histloc_cli.scenario import SonarConfig, SonarNoise
from histloc_cli.simulate.people import _cast_people
from histloc_cli.simulate.raycast import FACE_X, FACE_Y, _cast_ray

U_DROPOUT = 0
U_CROSSTALK = 1
U_PARTNER = 2
U_MULTIPATH = 3
N_UNIFORMS = 4


@njit
def _echo_range(
    occupied: np.ndarray,
    width: int,
    height: int,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    sensor_x_m: float,
    sensor_y_m: float,
    sensor_yaw_rad: float,
    ray_offsets_rad: np.ndarray,
    range_max_m: float,
    specular_enabled: bool,
    cos_critical: float,
    multipath_probability: float,
    u_multipath: float,
    people_xy: np.ndarray,
    people_radius_m: np.ndarray,
) -> float:
    """Noise-free echo range [m] of one cone (step 3 of the module docstring); ``inf`` if none.

    ``ray_offsets_rad``: float64 (R,) ray directions relative to the transducer axis; ``people_xy``
    float64 (P, 2) and ``people_radius_m`` (P,): the people at the firing's time (P may be 0).
    """
    with_people = people_xy.shape[0] > 0
    best = math.inf
    nearest = math.inf
    nearest_axis = -1
    nearest_dx = 0.0
    nearest_dy = 0.0
    nearest_person = False
    nearest_nx = 0.0
    nearest_ny = 0.0
    for k in range(ray_offsets_rad.shape[0]):
        angle = sensor_yaw_rad + ray_offsets_rad[k]
        dx = math.cos(angle)
        dy = math.sin(angle)
        r, axis = _cast_ray(
            occupied,
            width,
            height,
            resolution_m,
            origin_x_m,
            origin_y_m,
            sensor_x_m,
            sensor_y_m,
            dx,
            dy,
            range_max_m,
        )
        person = False
        p_cos = 1.0
        p_nx = 0.0
        p_ny = 0.0
        if with_people:
            rp, p_cos, p_nx, p_ny = _cast_people(
                people_xy, people_radius_m, sensor_x_m, sensor_y_m, dx, dy, range_max_m
            )
            if rp < r:
                r = rp
                person = True
        if not r < math.inf:
            continue
        if r < nearest:
            nearest = r
            nearest_axis = axis
            nearest_dx = dx
            nearest_dy = dy
            nearest_person = person
            nearest_nx = p_nx
            nearest_ny = p_ny
        returns = True
        if specular_enabled:
            if person:
                returns = p_cos >= cos_critical
            elif axis == FACE_X:
                returns = abs(dx) >= cos_critical
            elif axis == FACE_Y:
                returns = abs(dy) >= cos_critical
        if returns and r < best:
            best = r
    if best < math.inf or not nearest < math.inf:
        return best
    if not u_multipath < multipath_probability:
        return math.inf
    # the nearest ray, mirrored at the face (or the person's tangent) it hit, from just in front of it
    back = 1e-6 * resolution_m
    hx = sensor_x_m + (nearest - back) * nearest_dx
    hy = sensor_y_m + (nearest - back) * nearest_dy
    if nearest_person:
        dot = nearest_dx * nearest_nx + nearest_dy * nearest_ny
        rx = nearest_dx - 2.0 * dot * nearest_nx
        ry = nearest_dy - 2.0 * dot * nearest_ny
    else:
        rx = -nearest_dx if nearest_axis == FACE_X else nearest_dx
        ry = -nearest_dy if nearest_axis == FACE_Y else nearest_dy
    left = range_max_m - nearest
    if not left > 0.0:
        return math.inf
    r2, _ = _cast_ray(occupied, width, height, resolution_m, origin_x_m, origin_y_m, hx, hy, rx, ry, left)
    if with_people:
        rp, _, _, _ = _cast_people(people_xy, people_radius_m, hx, hy, rx, ry, left)
        r2 = min(r2, rp)
    return nearest + r2


@njit
def _sonar_reading(
    occupied: np.ndarray,
    width: int,
    height: int,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    robot_x_m: float,
    robot_y_m: float,
    robot_yaw_rad: float,
    transducer: int,
    mounts: np.ndarray,
    ray_offsets_rad: np.ndarray,
    range_min_m: float,
    range_max_m: float,
    specular_enabled: bool,
    cos_critical: float,
    multipath_probability: float,
    sigma_m: float,
    sigma_fraction: float,
    dropout_probability: float,
    crosstalk_probability: float,
    z_range: float,
    u: np.ndarray,
    people_xy: np.ndarray,
    people_radius_m: np.ndarray,
) -> float:
    """One firing of ``transducer`` from robot pose ``(x, y, yaw)`` (frame map): the reading [m] or ``inf``
    (module docstring). ``mounts``: float64 (n, 3) ``x, y [m], yaw [rad]`` in base_link; ``u``: float64
    (4,) uniform draws; ``people_xy`` float64 (P, 2) and ``people_radius_m`` (P,) the people then."""
    if u[U_DROPOUT] < dropout_probability:
        return math.inf
    n = mounts.shape[0]
    source = transducer
    if n > 1 and u[U_CROSSTALK] < crosstalk_probability:
        other = min(int(u[U_PARTNER] * (n - 1)), n - 2)
        source = (transducer + 1 + other) % n
    c = math.cos(robot_yaw_rad)
    s = math.sin(robot_yaw_rad)
    sx = robot_x_m + c * mounts[source, 0] - s * mounts[source, 1]
    sy = robot_y_m + s * mounts[source, 0] + c * mounts[source, 1]
    r = _echo_range(
        occupied,
        width,
        height,
        resolution_m,
        origin_x_m,
        origin_y_m,
        sx,
        sy,
        robot_yaw_rad + mounts[source, 2],
        ray_offsets_rad,
        range_max_m,
        specular_enabled,
        cos_critical,
        multipath_probability,
        u[U_MULTIPATH],
        people_xy,
        people_radius_m,
    )
    if not r < math.inf:
        return math.inf
    r += z_range * (sigma_m + sigma_fraction * r)
    if r > range_max_m:
        return math.inf
    return max(r, range_min_m)


@njit
def _fire_sonars_serial(
    occupied: np.ndarray,
    width: int,
    height: int,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    pose: np.ndarray,
    transducer: np.ndarray,
    mounts: np.ndarray,
    ray_offsets_rad: np.ndarray,
    range_min_m: float,
    range_max_m: float,
    specular_enabled: bool,
    cos_critical: float,
    multipath_probability: float,
    sigma_m: float,
    sigma_fraction: float,
    dropout_probability: float,
    crosstalk_probability: float,
    z_range: np.ndarray,
    u: np.ndarray,
    people_xy: np.ndarray,
    people_radius_m: np.ndarray,
    out_range_m: np.ndarray,
) -> None:
    """:func:`_sonar_reading` for every firing ``k``: ``pose`` float64 (K, 3), ``transducer`` int64 (K,),
    ``z_range`` float64 (K,), ``u`` float64 (K, 4), ``people_xy`` float64 (K, P, 2) (the people at each
    firing's time), ``people_radius_m`` float64 (P,), into ``out_range_m`` float64 (K,)."""
    for k in range(pose.shape[0]):
        out_range_m[k] = _sonar_reading(
            occupied,
            width,
            height,
            resolution_m,
            origin_x_m,
            origin_y_m,
            pose[k, 0],
            pose[k, 1],
            pose[k, 2],
            transducer[k],
            mounts,
            ray_offsets_rad,
            range_min_m,
            range_max_m,
            specular_enabled,
            cos_critical,
            multipath_probability,
            sigma_m,
            sigma_fraction,
            dropout_probability,
            crosstalk_probability,
            z_range[k],
            u[k],
            people_xy[k],
            people_radius_m,
        )


@njit_parallel
def _fire_sonars_parallel(
    occupied: np.ndarray,
    width: int,
    height: int,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    pose: np.ndarray,
    transducer: np.ndarray,
    mounts: np.ndarray,
    ray_offsets_rad: np.ndarray,
    range_min_m: float,
    range_max_m: float,
    specular_enabled: bool,
    cos_critical: float,
    multipath_probability: float,
    sigma_m: float,
    sigma_fraction: float,
    dropout_probability: float,
    crosstalk_probability: float,
    z_range: np.ndarray,
    u: np.ndarray,
    people_xy: np.ndarray,
    people_radius_m: np.ndarray,
    out_range_m: np.ndarray,
) -> None:
    """As :func:`_fire_sonars_serial`, the firings spread over numba's threads (each firing uses only its
    own draws, so the result does not depend on the thread count)."""
    for k in numba.prange(pose.shape[0]):
        out_range_m[k] = _sonar_reading(
            occupied,
            width,
            height,
            resolution_m,
            origin_x_m,
            origin_y_m,
            pose[k, 0],
            pose[k, 1],
            pose[k, 2],
            transducer[k],
            mounts,
            ray_offsets_rad,
            range_min_m,
            range_max_m,
            specular_enabled,
            cos_critical,
            multipath_probability,
            sigma_m,
            sigma_fraction,
            dropout_probability,
            crosstalk_probability,
            z_range[k],
            u[k],
            people_xy[k],
            people_radius_m,
        )


@dataclass(frozen=True)
class SonarModel:
    """The ring and its noise as the kernels take them (angles in radians)."""

    mounts: np.ndarray  # float64 (n, 3): x [m], y [m], yaw [rad] in base_link
    ray_offsets_rad: np.ndarray  # float64 (R,): ray directions across the cone, relative to the axis
    beam_width_rad: float
    range_min_m: float
    range_max_m: float
    specular_enabled: bool
    cos_critical: float  # cos(critical incidence angle)
    multipath_probability: float
    sigma_m: float
    sigma_fraction: float
    dropout_probability: float
    crosstalk_probability: float

    @classmethod
    def from_config(cls, sonar: SonarConfig, noise: SonarNoise) -> SonarModel:
        mounts = np.array(
            [(t.x_m, t.y_m, math.radians(t.yaw_deg)) for t in sonar.transducers], dtype=np.float64
        )
        width = math.radians(sonar.beam_width_deg)
        n = sonar.rays_per_beam
        offsets = np.zeros(1) if n == 1 else np.linspace(-0.5 * width, 0.5 * width, n)
        return cls(
            mounts=mounts,
            ray_offsets_rad=offsets,
            beam_width_rad=width,
            range_min_m=float(sonar.range_min_m),
            range_max_m=float(sonar.range_max_m),
            specular_enabled=bool(noise.specular.enabled),
            cos_critical=math.cos(math.radians(noise.specular.critical_angle_deg)),
            multipath_probability=float(noise.specular.multipath_probability),
            sigma_m=float(noise.range.sigma_m) if noise.range.enabled else 0.0,
            sigma_fraction=float(noise.range.sigma_fraction) if noise.range.enabled else 0.0,
            dropout_probability=float(noise.dropout.probability) if noise.dropout.enabled else 0.0,
            crosstalk_probability=float(noise.crosstalk.probability) if noise.crosstalk.enabled else 0.0,
        )


def fire_sonars(
    model: SonarModel,
    padded: np.ndarray,
    *,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    pose: np.ndarray,
    transducer: np.ndarray,
    z_range: np.ndarray,
    u: np.ndarray,
    parallel: bool = True,
    people_xy: np.ndarray | None = None,
    people_radius_m: np.ndarray | None = None,
) -> np.ndarray:
    """float64 (K,): sonar readings [m] (``inf`` = no echo) for firings at robot poses ``pose`` (K, 3,
    frame map) of transducers ``transducer`` (K,), with draws ``z_range`` (K,) and ``u`` (K, 4).
    ``padded``: :func:`histloc_cli.simulate.raycast.padded_occupancy` of the map. ``people_xy`` (K, P, 2)
    [m, frame map] and ``people_radius_m`` (P,) [m]: people at each firing's time (default: none)."""
    p = np.ascontiguousarray(pose, dtype=np.float64)
    ids = np.ascontiguousarray(transducer, dtype=np.int64)
    z = np.ascontiguousarray(z_range, dtype=np.float64)
    uu = np.ascontiguousarray(u, dtype=np.float64)
    k = p.shape[0] if p.ndim == 2 else -1
    if p.ndim != 2 or p.shape[1] != 3 or ids.shape != (k,) or z.shape != (k,) or uu.shape != (k, N_UNIFORMS):
        raise ValueError(
            f"expected pose (K, 3), transducer (K,), z_range (K,), u (K, {N_UNIFORMS}); got "
            f"{p.shape}, {ids.shape}, {z.shape}, {uu.shape}"
        )
    n = model.mounts.shape[0]
    if k and (ids.min() < 0 or ids.max() >= n):
        raise ValueError(f"transducer indices must lie in 0..{n - 1}")
    if people_xy is None:
        people_xy = np.zeros((max(k, 0), 0, 2))
        people_radius_m = np.zeros(0)
    pxy = np.ascontiguousarray(people_xy, dtype=np.float64)
    prad = np.ascontiguousarray(people_radius_m if people_radius_m is not None else [], dtype=np.float64)
    if pxy.ndim != 3 or pxy.shape[0] != k or pxy.shape[2] != 2 or prad.shape != (pxy.shape[1],):
        raise ValueError(
            f"expected people_xy (K, P, 2) with K = {k} and people_radius_m (P,); "
            f"got {pxy.shape}, {prad.shape}"
        )
    if not (np.isfinite(pxy).all() and (prad > 0.0).all()):
        raise ValueError("people positions must be finite and their radii > 0")
    if padded.dtype != np.uint8 or padded.ndim != 2 or not padded.flags.c_contiguous:
        raise ValueError("padded must be a C-contiguous uint8 (H + 2, W + 2) array (padded_occupancy)")
    out = np.empty(k)
    kernel = _fire_sonars_parallel if parallel else _fire_sonars_serial
    kernel(
        padded.reshape(-1),
        padded.shape[1] - 2,
        padded.shape[0] - 2,
        float(resolution_m),
        float(origin_x_m),
        float(origin_y_m),
        p,
        ids,
        model.mounts,
        model.ray_offsets_rad,
        model.range_min_m,
        model.range_max_m,
        model.specular_enabled,
        model.cos_critical,
        model.multipath_probability,
        model.sigma_m,
        model.sigma_fraction,
        model.dropout_probability,
        model.crosstalk_probability,
        z,
        uu,
        pxy,
        prad,
        out,
    )
    return out
