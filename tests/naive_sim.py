"""Plain-Python twins of the simulator's numba kernels (``histloc_cli.simulate``).

Each twin is a short loop written for clarity, not speed; the tests in ``tests/test_sim_*.py`` compare the
kernels against them on many random inputs. Twins named ``*_same`` repeat the kernel's algorithm (exact
agreement expected); the others compute the same quantity independently (agreement within a stated
tolerance).
"""

from __future__ import annotations

import heapq
import math
from typing import Any

import numpy as np

FACE_NONE = -1
FACE_X = 0
FACE_Y = 1

# ---------------------------------------------------------------------------------------------- raycast


def cast_ray_same(
    occupied_padded: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x_m: float,
    y_m: float,
    angle_rad: float,
    max_range_m: float,
) -> tuple[float, int]:
    """The kernel's major-axis DDA with a 32.32 fixed-point minor coordinate, as plain Python."""
    return cast_ray_dir_same(
        occupied_padded,
        resolution_m,
        origin_x_m,
        origin_y_m,
        x_m,
        y_m,
        math.cos(angle_rad),
        math.sin(angle_rad),
        max_range_m,
    )


def cast_ray_dir_same(
    occupied_padded: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x_m: float,
    y_m: float,
    dir_x: float,
    dir_y: float,
    max_range_m: float,
) -> tuple[float, int]:
    """:func:`cast_ray_same` for a unit direction vector."""
    height = occupied_padded.shape[0] - 2
    width = occupied_padded.shape[1] - 2
    inv_res = 1.0 / resolution_m
    gx = (x_m - origin_x_m) * inv_res
    gy = (y_m - origin_y_m) * inv_res
    max_t = max_range_m * inv_res
    t0 = 0.0
    entry_axis = FACE_NONE
    if not (0.0 <= gx < width and 0.0 <= gy < height):
        t_enter, t_leave = 0.0, math.inf
        for g, d, size, face in ((gx, dir_x, width, FACE_X), (gy, dir_y, height, FACE_Y)):
            if d != 0.0:
                ta, tb = -g / d, (size - g) / d
                if ta > tb:
                    ta, tb = tb, ta
                if ta > t_enter:
                    t_enter, entry_axis = ta, face
                t_leave = min(t_leave, tb)
            elif not 0.0 <= g < size:
                return math.inf, FACE_NONE
        if t_enter >= t_leave or t_enter > max_t:
            return math.inf, FACE_NONE
        t0 = t_enter
        gx = min(max(gx + t_enter * dir_x, 0.0), float(width))
        gy = min(max(gy + t_enter * dir_y, 0.0), float(height))
        max_t -= t_enter

    def occ(r: int, c: int) -> bool:
        return bool(occupied_padded[r + 1, c + 1])

    col0, row0 = int(gx + 1.0) - 1, int(gy + 1.0) - 1
    if occ(row0, col0):
        return t0 * resolution_m, entry_axis
    x_major = abs(dir_x) >= abs(dir_y)
    if x_major:
        a0, b0, da, db, a_size, b_size, ca, cb = gx, gy, dir_x, dir_y, width, height, col0, row0
        major_face = FACE_X
    else:
        a0, b0, da, db, a_size, b_size, ca, cb = gy, gx, dir_y, dir_x, height, width, row0, col0
        major_face = FACE_Y

    def cell(a: int, b: int) -> bool:
        return occ(b, a) if x_major else occ(a, b)

    inv_da = 1.0 / da
    inv_db = 1.0 / db if db != 0.0 else math.inf
    if da > 0.0:
        step, exit_edge, t_stop = 1, ca + 1, (a_size - a0) * inv_da
    else:
        step, exit_edge, t_stop = -1, ca, -a0 * inv_da
    if db > 0.0:
        t_stop = min(t_stop, (b_size - b0) * inv_db)
    elif db < 0.0:
        t_stop = min(t_stop, -b0 * inv_db)
    t_stop = min(t_stop, max_t)
    end_a = int(a0 + t_stop * da + 1.0) - 1
    one = 1 << 32
    bias = 1.5 * 2.0**52  # rounds to an integer: float64 spacing is 1 in [2^52, 2^53)
    slope = db * inv_da
    b_exit = b0 + (exit_edge - a0) * slope
    b_fix = int(b_exit * one + bias) - int(bias)
    step_fix = int(slope * step * one + bias) - int(bias)
    row_b = b_fix >> 32
    hit_minor = row_b != cb and cell(ca, row_b)
    if not hit_minor:
        for k in range(1, (end_a - ca) * step + 1):
            a = ca + k * step
            row_enter = row_b
            b_fix += step_fix
            row_b = b_fix >> 32
            if cell(a, row_enter):
                t = ((a if step > 0 else a + 1) - a0) * inv_da
                return ((t0 + t) * resolution_m, major_face) if t <= max_t else (math.inf, FACE_NONE)
            if cell(a, row_b):
                hit_minor = True
                break
    if not hit_minor:
        return math.inf, FACE_NONE
    t = ((row_b if db > 0.0 else row_b + 1) - b0) * inv_db
    return ((t0 + t) * resolution_m, 1 - major_face) if t <= max_t else (math.inf, FACE_NONE)


def cast_ray_amanatides_woo(
    occupied: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x_m: float,
    y_m: float,
    angle_rad: float,
    max_range_m: float,
) -> tuple[float, int]:
    """Amanatides & Woo's traversal as in the paper (floating point ``t_max``/``t_delta``), origin inside the
    grid; ``occupied`` uint8 (H, W) *unpadded*. Independent twin of the kernel."""
    height, width = occupied.shape
    dx, dy = math.cos(angle_rad), math.sin(angle_rad)
    gx, gy = (x_m - origin_x_m) / resolution_m, (y_m - origin_y_m) / resolution_m
    max_t = max_range_m / resolution_m
    col, row = math.floor(gx), math.floor(gy)
    if occupied[row, col]:
        return 0.0, FACE_NONE
    step_c = 1 if dx > 0 else -1
    step_r = 1 if dy > 0 else -1
    t_max_x = ((col + 1 - gx) / dx if dx > 0 else (col - gx) / dx) if dx != 0 else math.inf
    t_max_y = ((row + 1 - gy) / dy if dy > 0 else (row - gy) / dy) if dy != 0 else math.inf
    t_delta_x = abs(1.0 / dx) if dx != 0 else math.inf
    t_delta_y = abs(1.0 / dy) if dy != 0 else math.inf
    while True:
        if t_max_x < t_max_y:
            t, axis = t_max_x, FACE_X
            col += step_c
            t_max_x += t_delta_x
        else:
            t, axis = t_max_y, FACE_Y
            row += step_r
            t_max_y += t_delta_y
        if t > max_t or not (0 <= col < width and 0 <= row < height):
            return math.inf, FACE_NONE
        if occupied[row, col]:
            return t * resolution_m, axis


def cast_ray_march(
    occupied: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x_m: float,
    y_m: float,
    angle_rad: float,
    max_range_m: float,
    *,
    step_cells: float = 1e-3,
) -> float:
    """Independent twin: sample the ray every ``step_cells`` and return the first sample's distance [m]
    that falls in an occupied cell (``occupied`` uint8 (H, W) unpadded; outside is free)."""
    height, width = occupied.shape
    t = np.arange(0.0, max_range_m / resolution_m + step_cells, step_cells)
    t = t[t <= max_range_m / resolution_m]
    gx = (x_m - origin_x_m) / resolution_m + t * math.cos(angle_rad)
    gy = (y_m - origin_y_m) / resolution_m + t * math.sin(angle_rad)
    col = np.floor(gx).astype(np.int64)
    row = np.floor(gy).astype(np.int64)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    hit = np.zeros(t.shape, dtype=bool)
    hit[inside] = occupied[row[inside], col[inside]] != 0
    if not hit.any():
        return math.inf
    return float(t[int(np.argmax(hit))] * resolution_m)


# ------------------------------------------------------------------------------------------- navigation

NEIGHBOURS = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, math.sqrt(2.0)),
    (1, -1, math.sqrt(2.0)),
    (-1, 1, math.sqrt(2.0)),
    (-1, -1, math.sqrt(2.0)),
]


def squared_distance_transform_brute(occupied: np.ndarray) -> np.ndarray:
    """Independent twin: min over all obstacle cells of the squared centre distance [cells^2]."""
    h, w = occupied.shape
    obstacles = [(r, c) for r in range(h) for c in range(w) if occupied[r, c]]
    out = np.full((h, w), math.inf)
    for r in range(h):
        for c in range(w):
            for orow, ocol in obstacles:
                d = (r - orow) ** 2 + (c - ocol) ** 2
                if d < out[r, c]:
                    out[r, c] = d
    return out


def _move_ok(cost: np.ndarray, r: int, c: int, dr: int, dc: int) -> bool:
    h, w = cost.shape
    rr, cc = r + dr, c + dc
    if not (0 <= rr < h and 0 <= cc < w) or not math.isfinite(cost[rr, cc]):
        return False
    if dr != 0 and dc != 0:
        return math.isfinite(cost[r, cc]) and math.isfinite(cost[rr, c])
    return True


def navigation_function_dijkstra(
    cost: np.ndarray, goal: tuple[int, int], *, stop: tuple[int, int] | None = None, margin: float = math.inf
) -> np.ndarray:
    """Independent twin: textbook Dijkstra with ``heapq`` (same move costs). With ``stop``, cells are settled
    up to the kernel's bucket boundary ``floor(N(stop) + margin) + 1`` and the rest is ``inf``."""
    h, w = cost.shape
    nav = np.full((h, w), math.inf)
    gr, gc = goal
    if not (0 <= gr < h and 0 <= gc < w) or not math.isfinite(cost[gr, gc]):
        return nav
    nav[gr, gc] = 0.0
    heap = [(0.0, gr, gc)]
    done = np.zeros((h, w), dtype=bool)
    bound = math.inf
    while heap:
        d, r, c = heapq.heappop(heap)
        if done[r, c]:
            continue
        if d >= bound:
            break
        done[r, c] = True
        if stop is not None and (r, c) == stop:
            bound = math.floor(d + margin) + 1
        for dr, dc, length in NEIGHBOURS:
            if not _move_ok(cost, r, c, dr, dc) or done[r + dr, c + dc]:
                continue
            nd = d + length * 0.5 * (cost[r, c] + cost[r + dr, c + dc])
            if nd < nav[r + dr, c + dc]:
                nav[r + dr, c + dc] = nd
                heapq.heappush(heap, (nd, r + dr, c + dc))
    nav[~done] = math.inf
    return nav


def flood_fill_bfs(cost: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Twin of the components labelling: bool (H, W) cells reachable from ``start``, plain BFS."""
    h, w = cost.shape
    out = np.zeros((h, w), dtype=bool)
    r0, c0 = start
    if not (0 <= r0 < h and 0 <= c0 < w) or not math.isfinite(cost[r0, c0]):
        return out
    out[r0, c0] = True
    queue = [(r0, c0)]
    while queue:
        r, c = queue.pop()
        for dr, dc, _ in NEIGHBOURS:
            if _move_ok(cost, r, c, dr, dc) and not out[r + dr, c + dc]:
                out[r + dr, c + dc] = True
                queue.append((r + dr, c + dc))
    return out


def line_of_sight_same(
    cost: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
) -> bool:
    """Twin of ``_line_of_sight`` (same quarter-cell sampling)."""
    h, w = cost.shape
    n = math.ceil(4.0 * math.hypot(x1 - x0, y1 - y0) / resolution_m)
    start = (math.floor((y0 - origin_y_m) / resolution_m), math.floor((x0 - origin_x_m) / resolution_m))
    for i in range(1, n + 1):
        f = i / n
        r = math.floor((y0 + f * (y1 - y0) - origin_y_m) / resolution_m)
        c = math.floor((x0 + f * (x1 - x0) - origin_x_m) / resolution_m)
        if (r, c) == start:
            continue
        if not (0 <= r < h and 0 <= c < w) or not math.isfinite(cost[r, c]):
            return False
    return True


def carrot_same(
    nav: np.ndarray,
    cost: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x: float,
    y: float,
    goal_x: float,
    goal_y: float,
    lookahead_cells: int,
) -> tuple[float, float, int]:
    """Twin of ``_carrot``: (x, y, status) with status 0 lost, 1 ok."""
    h, w = nav.shape
    r, c = math.floor((y - origin_y_m) / resolution_m), math.floor((x - origin_x_m) / resolution_m)
    if 0 <= r < h and 0 <= c < w and math.isfinite(nav[r, c]):
        best, br, bc = nav[r, c], r, c
    else:
        best, br, bc = math.inf, -1, -1
        for dr in range(-2, 3):
            for dc in range(-2, 3):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and nav[rr, cc] < best:
                    best, br, bc = nav[rr, cc], rr, cc
    if br < 0:
        return x, y, 0
    if best == 0.0:
        return goal_x, goal_y, 1

    def centre(row: int, col: int) -> tuple[float, float]:
        return origin_x_m + (col + 0.5) * resolution_m, origin_y_m + (row + 0.5) * resolution_m

    carrot = centre(br, bc)
    r, c = br, bc
    seen = False
    for _ in range(lookahead_cells):
        low, nxt = nav[r, c], None
        for dr, dc, _len in NEIGHBOURS:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w):
                continue
            if dr != 0 and dc != 0 and not (math.isfinite(cost[r, cc]) and math.isfinite(cost[rr, c])):
                continue
            if nav[rr, cc] < low:
                low, nxt = nav[rr, cc], (rr, cc)
        if nxt is None:
            break
        r, c = nxt
        p = (goal_x, goal_y) if low == 0.0 else centre(r, c)
        if line_of_sight_same(cost, resolution_m, origin_x_m, origin_y_m, x, y, p[0], p[1]):
            carrot, seen = p, True
        elif seen:
            break
        else:
            carrot, seen = p, True
        if low == 0.0:
            break
    return carrot[0], carrot[1], 1


# ------------------------------------------------------------------------------------------------ world


def body_overlaps_brute(
    occupied: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x: float,
    y: float,
    radius_m: float,
) -> bool:
    """Independent twin: distance from (x, y) to every occupied square, and the map's bounds."""
    h, w = occupied.shape
    if (
        x - radius_m < origin_x_m
        or y - radius_m < origin_y_m
        or x + radius_m > origin_x_m + w * resolution_m
        or y + radius_m > origin_y_m + h * resolution_m
    ):
        return True
    rows, cols = np.nonzero(occupied)
    if rows.size == 0:
        return False
    x_lo = origin_x_m + cols * resolution_m
    y_lo = origin_y_m + rows * resolution_m
    dx = np.maximum.reduce([x_lo - x, np.zeros_like(x_lo), x - (x_lo + resolution_m)])
    dy = np.maximum.reduce([y_lo - y, np.zeros_like(y_lo), y - (y_lo + resolution_m)])
    return bool((dx * dx + dy * dy < radius_m * radius_m).any())


# ----------------------------------------------------------------------------------------------- motion


def wrap_angle(a: float) -> float:
    """(-pi, pi], independently of the kernel's formula."""
    while a > math.pi:
        a -= 2.0 * math.pi
    while a <= -math.pi:
        a += 2.0 * math.pi
    return a


def advance_pose_euler(
    x: float, y: float, th: float, v: float, w: float, tau: float, n: int = 20000
) -> tuple[float, float, float]:
    """Independent twin of ``_advance_pose``: midpoint integration in ``n`` sub-steps."""
    h = tau / n
    for _ in range(n):
        mid = th + 0.5 * w * h
        x += v * h * math.cos(mid)
        y += v * h * math.sin(mid)
        th += w * h
    return x, y, wrap_angle(th)


def limit_velocity_same(
    v_cmd: float,
    w_cmd: float,
    v: float,
    w: float,
    dt: float,
    v_max: float,
    w_max: float,
    a_max: float,
    alpha_max: float,
) -> tuple[float, float]:
    v_t = min(max(v_cmd, 0.0), v_max)
    w_t = min(max(w_cmd, -w_max), w_max)
    return min(max(v_t, v - a_max * dt), v + a_max * dt), min(
        max(w_t, w - alpha_max * dt), w + alpha_max * dt
    )


def steer_same(
    x: float, y: float, th: float, cx: float, cy: float, final: float, v_max: float, a_max: float, gain: float
) -> tuple[float, float]:
    err = wrap_angle(math.atan2(cy - y, cx - x) - th)
    c = math.cos(err)
    v = v_max * c * c if c > 0 else 0.0
    if math.isfinite(final):
        v = min(v, math.sqrt(2.0 * a_max * max(final, 0.0)))
    return v, gain * err


# --------------------------------------------------------------------------------------------- odometry


def odometry_increment_umbmark(
    v: float,
    w: float,
    dt: float,
    *,
    wheel_diameter_m: float,
    track_m: float,
    ed_actual: float,
    eb_actual: float,
    ed_cal: float,
    eb_cal: float,
    sigma_d: float,
    sigma_th: float,
    z_d: float,
    z_th: float,
) -> tuple[float, float]:
    """Independent twin of ``_odometry_increment``, written from the UMBmark definitions."""
    d_r = wheel_diameter_m * 2 * ed_actual / (ed_actual + 1)
    d_l = wheel_diameter_m * 2 / (ed_actual + 1)
    cd_r = wheel_diameter_m * 2 * ed_cal / (ed_cal + 1)
    cd_l = wheel_diameter_m * 2 / (ed_cal + 1)
    b_actual, b_cal = track_m * eb_actual, track_m * eb_cal
    slip_s = sigma_d * math.sqrt(abs(v * dt)) * z_d
    slip_th = sigma_th * math.sqrt(abs(w * dt)) * z_th
    travel_r = v * dt + w * dt * b_actual / 2 + slip_s + slip_th * b_actual / 2
    travel_l = v * dt - w * dt * b_actual / 2 + slip_s - slip_th * b_actual / 2
    ticks_r = travel_r / (math.pi * d_r)  # revolutions
    ticks_l = travel_l / (math.pi * d_l)
    odo_r = ticks_r * math.pi * cd_r
    odo_l = ticks_l * math.pi * cd_l
    return (odo_r + odo_l) / 2, (odo_r - odo_l) / b_cal


# ---------------------------------------------------------------------------------------------- compass


def compass_heading_loop(
    x: float,
    y: float,
    yaw: float,
    speed: float,
    *,
    mount: tuple[float, float],
    bias: float,
    iron: tuple[float, float, float, float],
    disturbances: list[tuple[float, float, float, float]],
    sigma: float,
    drive: float,
    z1: float,
    z2: float,
) -> float:
    """Twin of ``_compass_headings`` for one reading (independent wrap)."""
    px = x + math.cos(yaw) * mount[0] - math.sin(yaw) * mount[1]
    py = y + math.sin(yaw) * mount[0] + math.cos(yaw) * mount[1]
    a, b, c, d = iron
    h = yaw + bias + a * math.sin(yaw) + b * math.cos(yaw) + c * math.sin(2 * yaw) + d * math.cos(2 * yaw)
    for dx0, dy0, r, defl in disturbances:
        h += defl * math.exp(-((px - dx0) ** 2 + (py - dy0) ** 2) / (2 * r * r))
    return wrap_angle(h + sigma * z1 + drive * abs(speed) * z2)


# ----------------------------------------------------------------------------------------------- people


def person_position_walk(
    path: list[tuple[float, float]], speed_mps: float, loop: bool, start_time_s: float, t_s: float
) -> tuple[float, float]:
    """Independent twin of ``people_positions`` for one person and time: walk the legs one by one."""
    legs = list(zip(path[:-1], path[1:], strict=True))
    if loop and len(path) > 1:
        legs.append((path[-1], path[0]))
    total = sum(math.dist(a, b) for a, b in legs)
    if not legs or total == 0.0:
        return path[0]
    left = speed_mps * max(t_s - start_time_s, 0.0)
    if loop:
        left -= total * math.floor(left / total)
    elif left >= total:
        return path[-1]
    for a, b in legs:
        length = math.dist(a, b)
        if left < length:
            f = left / length
            return a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])
        left -= length
    return path[0] if loop else path[-1]


def cast_people_same(
    people_xy: np.ndarray, radius: np.ndarray, x: float, y: float, dx: float, dy: float, max_range_m: float
) -> tuple[float, float, float, float]:
    """The kernel's ray-circle intersection (``_cast_people``), as plain Python."""
    best, best_cos, best_nx, best_ny = math.inf, 0.0, 0.0, 0.0
    for p in range(people_xy.shape[0]):
        fx, fy = x - people_xy[p, 0], y - people_xy[p, 1]
        r = radius[p]
        c = fx * fx + fy * fy - r * r
        if c <= 0.0:
            return 0.0, 1.0, -dx, -dy
        b = fx * dx + fy * dy
        if b >= 0.0 or b * b - c < 0.0:
            continue
        root = math.sqrt(b * b - c)
        t = -b - root
        if t < best and t <= max_range_m:
            best, best_cos = t, root / r
            best_nx, best_ny = (fx + t * dx) / r, (fy + t * dy) / r
    return best, best_cos, best_nx, best_ny


def ray_circle_geometric(
    centres: np.ndarray, radius: np.ndarray, x: float, y: float, angle: float, max_range_m: float
) -> tuple[float, float]:
    """Independent twin of ``_cast_people``: ``(range, cos incidence)`` by projecting each centre onto the
    ray (closest approach ``h``, half chord ``sqrt(R^2 - h^2)``)."""
    d = np.array([math.cos(angle), math.sin(angle)])
    best, best_cos = math.inf, 0.0
    for (cx, cy), r in zip(centres, radius, strict=True):
        if math.hypot(x - cx, y - cy) <= r:
            return 0.0, 1.0
        along = (cx - x) * d[0] + (cy - y) * d[1]
        h2 = (cx - x) ** 2 + (cy - y) ** 2 - along * along
        if along <= 0.0 or h2 > r * r:
            continue
        t = along - math.sqrt(r * r - h2)
        if t < best and t <= max_range_m:
            hx, hy = x + t * d[0], y + t * d[1]
            best, best_cos = t, abs(d[0] * (hx - cx) + d[1] * (hy - cy)) / r
    return best, best_cos


def people_block_loop(
    people_xy: np.ndarray, radius: np.ndarray, reach_m: float, x: float, y: float, nx: float, ny: float
) -> bool:
    """Twin of ``_people_block``."""
    return any(
        math.dist((nx, ny), q) < reach_m + r and math.dist((nx, ny), q) < math.dist((x, y), q)
        for q, r in zip(people_xy.tolist(), radius.tolist(), strict=True)
    )


# ------------------------------------------------------------------------------------------------ sonar


def sonar_reading_same(
    padded: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    pose: tuple[float, float, float],
    transducer: int,
    mounts: np.ndarray,
    offsets: np.ndarray,
    *,
    range_min_m: float,
    range_max_m: float,
    specular: bool,
    cos_critical: float,
    p_multipath: float,
    sigma_m: float,
    sigma_fraction: float,
    p_dropout: float,
    p_crosstalk: float,
    z: float,
    u: np.ndarray,
    people_xy: np.ndarray | None = None,
    people_radius: np.ndarray | None = None,
) -> float:
    """Twin of ``_sonar_reading`` on top of :func:`cast_ray_same` and :func:`cast_people_same`; people
    ``people_xy`` (P, 2), ``people_radius`` (P,) at the firing's time."""
    pxy = np.zeros((0, 2)) if people_xy is None else people_xy
    prad = np.zeros(0) if people_radius is None else people_radius
    if u[0] < p_dropout:
        return math.inf
    n = mounts.shape[0]
    source = transducer
    if n > 1 and u[1] < p_crosstalk:
        source = (transducer + 1 + min(int(u[2] * (n - 1)), n - 2)) % n
    x, y, yaw = pose
    sx = x + math.cos(yaw) * mounts[source, 0] - math.sin(yaw) * mounts[source, 1]
    sy = y + math.sin(yaw) * mounts[source, 0] + math.cos(yaw) * mounts[source, 1]
    heading = yaw + mounts[source, 2]
    best, nearest, near_axis, near_angle, near_normal = math.inf, math.inf, -1, 0.0, None
    for off in offsets:
        angle = heading + off
        r, axis = cast_ray_same(padded, resolution_m, origin_x_m, origin_y_m, sx, sy, angle, range_max_m)
        rp, p_cos, pnx, pny = cast_people_same(
            pxy, prad, sx, sy, math.cos(angle), math.sin(angle), range_max_m
        )
        person = rp < r
        if person:
            r = rp
        if math.isinf(r):
            continue
        if r < nearest:
            nearest, near_axis, near_angle = r, axis, angle
            near_normal = (pnx, pny) if person else None
        normal_cos = (
            p_cos
            if person
            else abs(math.cos(angle))
            if axis == FACE_X
            else abs(math.sin(angle))
            if axis == FACE_Y
            else 1.0
        )
        if (not specular or normal_cos >= cos_critical) and r < best:
            best = r
    if math.isinf(best) and math.isfinite(nearest):
        if u[3] < p_multipath and range_max_m - nearest > 0:
            back = 1e-6 * resolution_m
            hx = sx + (nearest - back) * math.cos(near_angle)
            hy = sy + (nearest - back) * math.sin(near_angle)
            dx, dy = math.cos(near_angle), math.sin(near_angle)
            if near_normal is not None:  # mirrored at the person's tangent
                dot = dx * near_normal[0] + dy * near_normal[1]
                rx, ry = dx - 2.0 * dot * near_normal[0], dy - 2.0 * dot * near_normal[1]
            else:
                rx = -dx if near_axis == FACE_X else dx
                ry = -dy if near_axis == FACE_Y else dy
            r2, _ = cast_ray_dir_same(
                padded, resolution_m, origin_x_m, origin_y_m, hx, hy, rx, ry, range_max_m - nearest
            )
            r2 = min(r2, cast_people_same(pxy, prad, hx, hy, rx, ry, range_max_m - nearest)[0])
            best = nearest + r2
    if math.isinf(best):
        return math.inf
    best += z * (sigma_m + sigma_fraction * best)
    if best > range_max_m:
        return math.inf
    return max(best, range_min_m)


# ------------------------------------------------------------------------------------------ drive loop


def drive_loop(
    *,
    n_steps: int,
    dt_ns: int,
    limits: tuple[float, float, float, float],
    heading_gain: float,
    control_steps: int,
    radius_m: float,
    occupied: np.ndarray,
    map_geometry: tuple[float, float, float],
    nav_cost: np.ndarray,
    nav_geometry: tuple[float, float, float],
    margin: float,
    lookahead_cells: int,
    goal_tolerance_m: float,
    goals: np.ndarray,
    loop_goals: bool,
    wheels: tuple[float, ...],
    slip_z: np.ndarray,
    kidnap_step: np.ndarray,
    kidnap_pose: np.ndarray,
    sample_t_ns: np.ndarray,
    start: tuple[float, float, float],
    odom_start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    people_xy: np.ndarray | None = None,
    people_radius: np.ndarray | None = None,
    people_reach_m: float = 0.0,
) -> dict[str, Any]:
    """Twin of the engine's ``_drive`` over the whole run, built from the twins above.

    ``odom_start``: the odometry's first pose (frame odom); ``people_xy`` (n_steps + 1, P, 2): the people
    at each step boundary, with ``people_radius`` (P,) and the robot's ``people_reach_m``.

    ``limits`` = (max speed, max turn rate, max accel, max turn accel); ``map_geometry`` and
    ``nav_geometry`` = (resolution, origin x, origin y); ``wheels`` = WheelModel.kernel_args() as
    (track_a, r_right_a, r_left_a, track_c, r_right_c, r_left_c, sigma_d, sigma_theta).
    """
    v_max, w_max, a_max, alpha_max = limits
    map_res, map_ox, map_oy = map_geometry
    nav_res, nav_ox, nav_oy = nav_geometry
    ta, rra, rla, tc, rrc, rlc, sd, sth = wheels
    dt = dt_ns * 1e-9
    x, y, th = start
    v = w = 0.0
    ox, oy, oth = odom_start
    ov = ow = 0.0
    v_cmd = w_cmd = 0.0
    goal, s, kid, nav_valid = 0, 0, 0, False
    nav = np.full(nav_cost.shape, math.inf)
    stats = {"replans": 0, "stalls": 0, "goals_reached": 0, "lost": 0, "people_stops": 0}
    n_s = sample_t_ns.shape[0]
    out_pose = np.zeros((n_s, 3))
    out_odom = np.zeros((n_s, 3))
    out_twist = np.zeros((n_s, 2))
    out_speed = np.zeros(n_s)

    def arc(px: float, py: float, pth: float, pv: float, pw: float, tau: float) -> tuple[float, float, float]:
        dth = pw * tau
        if abs(dth) < 1e-9:
            mid = pth + 0.5 * dth
            return px + pv * tau * math.cos(mid), py + pv * tau * math.sin(mid), kernel_wrap(pth + dth)
        rad = pv / pw
        return (
            px + rad * (math.sin(pth + dth) - math.sin(pth)),
            py - rad * (math.cos(pth + dth) - math.cos(pth)),
            kernel_wrap(pth + dth),
        )

    def replan(gx: float, gy: float) -> None:
        h = nav_cost.shape[0]
        sr, sc = math.floor((y - nav_oy) / nav_res), math.floor((x - nav_ox) / nav_res)
        stop = (sr, sc) if 0 <= sr < h and 0 <= sc < nav_cost.shape[1] else None
        goal_cell = (math.floor((gy - nav_oy) / nav_res), math.floor((gx - nav_ox) / nav_res))
        nav[:, :] = navigation_function_dijkstra(nav_cost, goal_cell, stop=stop, margin=margin)
        stats["replans"] += 1

    def emit(t_ns: int) -> None:
        nonlocal s
        while s < n_s and sample_t_ns[s] < t_ns + dt_ns:
            tau = (sample_t_ns[s] - t_ns) * 1e-9
            out_pose[s] = arc(x, y, th, v, w, tau)
            out_odom[s] = arc(ox, oy, oth, ov, ow, tau)
            out_twist[s] = (ov, ow)
            out_speed[s] = v
            s += 1

    for i in range(n_steps + 1):
        t_ns = i * dt_ns
        while kid < kidnap_step.shape[0] and kidnap_step[kid] <= i:
            x, y, th = (float(c) for c in kidnap_pose[kid])
            v = w = 0.0
            nav_valid = False
            kid += 1
        if i == n_steps:
            emit(t_ns)
            break
        if not nav_valid or i % control_steps == 0:
            v_cmd = w_cmd = 0.0
            if goal >= 0:
                gx, gy = float(goals[goal, 0]), float(goals[goal, 1])
                if not nav_valid:
                    replan(gx, gy)
                    nav_valid = True
                cx, cy, status = carrot_same(
                    nav, nav_cost, nav_res, nav_ox, nav_oy, x, y, gx, gy, lookahead_cells
                )
                if status == 0:
                    replan(gx, gy)
                    cx, cy, status = carrot_same(
                        nav, nav_cost, nav_res, nav_ox, nav_oy, x, y, gx, gy, lookahead_cells
                    )
                if status == 0:
                    stats["lost"] += 1
                else:
                    final = math.inf
                    if not loop_goals and goal == goals.shape[0] - 1:
                        final = math.hypot(gx - x, gy - y) - 0.5 * goal_tolerance_m
                    v_cmd, w_cmd = steer_same(x, y, th, cx, cy, final, v_max, a_max, heading_gain)
        v, w = limit_velocity_same(v_cmd, w_cmd, v, w, dt, v_max, w_max, a_max, alpha_max)
        nx, ny, nth = arc(x, y, th, v, w, dt)
        if v != 0.0 and body_overlaps_brute(occupied, map_res, map_ox, map_oy, nx, ny, radius_m):
            v = 0.0
            stats["stalls"] += 1
            nx, ny, nth = arc(x, y, th, 0.0, w, dt)
        if (
            v != 0.0
            and people_xy is not None
            and people_radius is not None
            and people_block_loop(people_xy[i + 1], people_radius, people_reach_m, x, y, nx, ny)
        ):
            v = 0.0
            stats["people_stops"] += 1
            nx, ny, nth = arc(x, y, th, 0.0, w, dt)
        s_r = (v + 0.5 * w * ta) * dt
        s_l = (v - 0.5 * w * ta) * dt
        e_s = sd * math.sqrt(abs(v * dt)) * slip_z[i, 0]
        e_th = sth * math.sqrt(abs(w * dt)) * slip_z[i, 1]
        o_r = (s_r + e_s + 0.5 * e_th * ta) / rra * rrc
        o_l = (s_l + e_s - 0.5 * e_th * ta) / rla * rlc
        ov, ow = 0.5 * (o_r + o_l) / dt, (o_r - o_l) / tc / dt
        emit(t_ns)
        x, y, th = nx, ny, nth
        ox, oy, oth = arc(ox, oy, oth, ov, ow, dt)
        passed = 0
        while goal >= 0 and math.hypot(goals[goal, 0] - x, goals[goal, 1] - y) <= goal_tolerance_m:
            stats["goals_reached"] += 1
            nav_valid = False
            passed += 1
            goal = goal + 1 if goal + 1 < goals.shape[0] else (0 if loop_goals else -1)
            if passed >= goals.shape[0]:
                goal = -1
    return {"pose": out_pose, "odom": out_odom, "twist": out_twist, "speed": out_speed, **stats}


def kernel_wrap(a: float) -> float:
    """The kernels' wrap formula (floor based), for exact comparisons."""
    two_pi = 2.0 * math.pi
    b = a + math.pi
    b -= two_pi * math.floor(b / two_pi)
    if b <= 0.0:
        b += two_pi
    return b - math.pi
