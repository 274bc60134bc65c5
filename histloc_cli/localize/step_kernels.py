"""Per-update drivers: the stage kernels of one update step chained in one compiled call.

An update (see :mod:`pipeline`) used to cross from Python into numba a dozen times for the local grid,
the polar histograms, the map's expected grid and the orientation match, and as many times again for each
hypothesis's windowed match; the argument checks and conversions of those crossings cost about as much
as the kernels themselves (``bench/bench_localize.py``, measured before and after). These drivers call the
very same kernels (:mod:`local_grid`, :mod:`ovt`, :mod:`hybrid_map`, :mod:`histograms`) in the same order
with the same floating-point operations, so the estimates are bit-identical to the step-by-step path;
the tests compare each driver with the step-by-step Python calls on many random inputs.
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.jit import njit
from histloc_cli.localize.histograms import (
    INT16_MAX,
    _best_shift,
    _match_all_serial,
    _match_all_serial16,
    _node_match,
    _xy_histograms,
)
from histloc_cli.localize.hybrid_map import _cast_cones, nearest_node
from histloc_cli.localize.imm import _combine, _mix_predict, _update
from histloc_cli.localize.local_grid import _accumulate_cones, _classify
from histloc_cli.localize.ovt import _chi2_shifts, _mean_threshold, _ovt_polar_from_tables


@njit
def _place(
    sensor_odom: np.ndarray,
    robot_odom: np.ndarray,
    heading: float,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
) -> None:
    """:func:`local_grid.place_readings` into x, y, yaw (K,): readings relative to the robot, map axes."""
    rot = heading - robot_odom[2]
    c = math.cos(rot)
    s = math.sin(rot)
    for k in range(sensor_odom.shape[0]):
        dx = sensor_odom[k, 0] - robot_odom[0]
        dy = sensor_odom[k, 1] - robot_odom[1]
        x[k] = c * dx - s * dy
        y[k] = s * dx + c * dy
        yaw[k] = sensor_odom[k, 2] + rot


@njit
def _grid_and_polar(
    placed: np.ndarray,
    range_m: np.ndarray,
    half_angle_rad: np.ndarray,
    occupied_arc: np.ndarray,
    grid: tuple,
    ovt: tuple,
    threshold: bool,
    want_polar: bool,
    states: np.ndarray,
    polar: np.ndarray,
) -> int:
    """The local grid of readings already placed (``placed`` float64 (3, K): x, y, yaw relative to the
    robot) and, when ``want_polar``, its OVT polar histogram; returns the occupied cell count used.

    ``grid`` = (n, res_m, arc_half_m, logodds_occupied, logodds_free, occupied_threshold, free_threshold),
    the inverse sensor model's settings (:func:`local_grid.build_local_grid`); ``ovt`` = (d, k0, k1), the
    tables of :class:`ovt.OvtTables` for that grid."""
    n, res_m, arc_half_m, logodds_occupied, logodds_free, occupied_threshold, free_threshold = grid
    logodds = np.zeros((n, n), dtype=np.float64)
    _accumulate_cones(
        placed[0], placed[1], placed[2], range_m, half_angle_rad, occupied_arc, n, res_m, arc_half_m,
        logodds_occupied, logodds_free, logodds,
    )  # fmt: skip
    _classify(logodds, occupied_threshold, free_threshold, states)
    if not want_polar:
        return 0
    raw = np.empty(polar.shape[0], dtype=np.float64)
    count = _ovt_polar_from_tables(states, ovt[0], ovt[1], ovt[2], polar.shape[0], raw)
    if threshold:
        _mean_threshold(raw, polar)
    else:
        polar[:] = raw
    return count


@njit
def observe(
    sensor_odom: np.ndarray,
    robot_odom: np.ndarray,
    heading: float,
    range_m: np.ndarray,
    half_angle_rad: np.ndarray,
    occupied_arc: np.ndarray,
    grid: tuple,
    ovt: tuple,
    threshold: bool,
    want_polar: bool,
    placed: np.ndarray,
    states: np.ndarray,
    polar: np.ndarray,
) -> int:
    """The local grid of a window of readings built along ``heading`` and its OVT polar histogram.

    ``sensor_odom`` float64 (K, 3) are the readings' sensor poses in frame odom, ``robot_odom`` (3,) the
    robot's odometry pose now; per-reading arrays (K,). Fills ``placed`` float64 (3, K) (x, y, yaw of each
    reading relative to the robot, :func:`local_grid.place_readings`), ``states`` int8 (n, n)
    (:func:`local_grid.build_local_grid`) and ``polar`` float64 (sectors,) (eq. 3-5 with the cell
    footprint from the tables of :class:`ovt.OvtTables`, then the mean threshold of §3.2 when
    ``threshold``; only when ``want_polar``). Returns the occupied cell count (0 without the polar).
    """
    _place(sensor_odom, robot_odom, heading, placed[0], placed[1], placed[2])
    return _grid_and_polar(
        placed, range_m, half_angle_rad, occupied_arc, grid, ovt, threshold, want_polar, states, polar
    )


@njit
def map_reference_polar(
    occ: np.ndarray,
    origin_x_m: float,
    origin_y_m: float,
    map_res_m: float,
    placed: np.ndarray,
    est_x_m: float,
    est_y_m: float,
    half_angle_rad: np.ndarray,
    range_max_m: np.ndarray,
    n_sub: int,
    grid: tuple,
    ovt: tuple,
    threshold: bool,
    polar: np.ndarray,
) -> int:
    """The polar histogram the map predicts for the same readings seen from the estimate (est_x, est_y).

    Each reading's cone (``placed`` float64 (3, K) from :func:`observe`) is cast in the map
    (:func:`hybrid_map.expected_ranges`, ``n_sub`` rays, up to the window's largest maximum range), a cone
    whose expected range is below 0.999 of its own maximum range is an echo, and the resulting readings
    build a local grid and its polar histogram as in :func:`observe`. Fills ``polar`` float64 (sectors,);
    returns its number of non-zero sectors.
    """
    k_n = placed.shape[1]
    px = np.empty(k_n, dtype=np.float64)
    py = np.empty(k_n, dtype=np.float64)
    r_max = -math.inf
    for k in range(k_n):
        px[k] = (placed[0, k] + est_x_m - origin_x_m) / map_res_m
        py[k] = (placed[1, k] + est_y_m - origin_y_m) / map_res_m
        if range_max_m[k] > r_max:
            r_max = range_max_m[k]
    exp_r = np.empty(k_n, dtype=np.float64)
    _cast_cones(occ, px, py, placed[2], half_angle_rad, n_sub, r_max / map_res_m, exp_r)
    echo = np.empty(k_n, dtype=np.bool_)
    rng = np.empty(k_n, dtype=np.float64)
    for k in range(k_n):
        r = exp_r[k] * map_res_m
        echo[k] = math.isfinite(r) and r < range_max_m[k] * 0.999
        rng[k] = r if echo[k] else 0.0
    n = grid[0]
    states = np.empty((n, n), dtype=np.int8)
    _grid_and_polar(placed, rng, half_angle_rad, echo, grid, ovt, threshold, bool(True), states, polar)  # noqa: UP018
    sectors = polar.shape[0]
    nonzero = 0
    for i in range(sectors):
        if polar[i] != 0.0:
            nonzero += 1
    return nonzero


@njit
def _wrap(a: float) -> float:
    """Angle [rad] wrapped to [-pi, pi) (as :func:`ovt.wrap_angle`)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit
def matching_orientation(
    current: np.ndarray,
    reference: np.ndarray,
    theta_used_rad: float,
    theta_pred_rad: float,
    max_shift: int,
    tie_tolerance: float,
) -> float:
    """:func:`ovt.matching_orientation` in one call: Theta_M [rad] over shifts ``-max_shift..max_shift``."""
    n = current.shape[0]
    alpha = 2.0 * math.pi / n
    m2 = 2 * max_shift + 1
    shifts = np.empty(m2, dtype=np.int64)
    for i in range(m2):
        shifts[i] = (i - max_shift) % n
    chi = np.empty(m2, dtype=np.float64)
    _chi2_shifts(current, reference, shifts, chi)  # eq. 6
    lo = math.inf
    for i in range(m2):
        if chi[i] < lo:
            lo = chi[i]
    limit = lo + tie_tolerance * max(abs(lo), 1e-12)
    best = math.inf
    theta_m = theta_used_rad
    for i in range(m2):
        if chi[i] <= limit:
            cand = theta_used_rad - float(i - max_shift) * alpha
            d = abs(_wrap(cand - theta_pred_rad))
            if d < best:
                best = d
                theta_m = cand
    return _wrap(theta_m)


@njit
def weighted_histograms(states: np.ndarray, w: np.ndarray, hx: np.ndarray, hy: np.ndarray) -> None:
    """x/y histograms of ``states`` (:func:`histograms.xy_histograms`) times the channel weights w (3,)."""
    _xy_histograms(states, hx, hy)
    for j in range(hx.shape[0]):
        for ch in range(3):
            hx[j, ch] *= w[ch]
    for j in range(hy.shape[0]):
        for ch in range(3):
            hy[j, ch] *= w[ch]


@njit
def _node_major(
    node_hx: np.ndarray,
    node_hy: np.ndarray,
    node: int,
    major_hx: np.ndarray,
    major_hy: np.ndarray,
    major_ok: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Node ``node``'s histograms as (L, 3, 1) arrays, contiguous: copied once from the node-innermost
    layout (L, 3, N) into major_hx/major_hy (N, L, 3) when first needed (major_ok (N,) says which are).
    Matching one node on the node-innermost layout reads 3 L values N * 2 bytes apart, a cache and TLB
    miss each on a large map (tracking update 0.12 ms on 2709 nodes, 0.22 ms on 38 749, measured);
    the copies keep the tracking cost flat in the map size. The arrays are allocated with np.empty, so
    the pages of nodes never visited are never touched."""
    length = node_hx.shape[0]
    if not major_ok[node]:
        for j in range(length):
            for ch in range(3):
                major_hx[node, j, ch] = node_hx[j, ch, node]
                major_hy[node, j, ch] = node_hy[j, ch, node]
        major_ok[node] = True
    return major_hx[node].reshape((length, 3, 1)), major_hy[node].reshape((length, 3, 1))


@njit
def window_match(
    maps: tuple,
    hx: np.ndarray,
    hy: np.ndarray,
    xp: np.ndarray,
    S: np.ndarray,
    widen: int,
    match: tuple,
    scale2: float,
    out: np.ndarray,
) -> bool:
    """The windowed match of one hypothesis (``pipeline._Localizer.match_in_window``, node reference).

    ``maps`` = (node_hx, node_hy, major_hx, major_hy, major_ok, lattice_index, node_xy_m, lattice_ox,
    lattice_oy, spacing_m): the hybrid map's weighted histograms (L, 3, N), their node-major copies
    (:func:`_node_major`) and the node lattice; ``match`` = (pad, res_m, gate_chi2, min_cells, max_cells,
    subcell, kappa, sigma_min_m, sigma_max_m, spread_max_m): the gate and eq. 2 settings (pipeline builds both
    once per replay; :func:`tracking_step` and :func:`search_step` take the same two tuples). The
    validation box of innovation covariance S (2, 2) around the prediction xp (2,) (gating.py), widened
    ``widen`` times but never past ``max_cells``, is searched at the node nearest xp (eq. 1).
    Fills out float64 (6,): matched position x, y [m], score, score at the prediction, std x, y [m];
    returns whether the match lies inside the (widened) validation ellipse. Returns False with out[0] =
    nan when no node is near xp.
    """
    node_hx, node_hy, major_hx, major_hy, major_ok, lattice_index, node_xy_m, lat_ox, lat_oy, spacing_m = maps
    pad, res_m, gate_chi2, min_cells, max_cells, subcell, kappa, sigma_min_m, sigma_max_m, spread_m = match
    gx = int(min(max(math.ceil(math.sqrt(max(gate_chi2 * S[0, 0], 0.0)) / res_m), min_cells), max_cells))
    gy = int(min(max(math.ceil(math.sqrt(max(gate_chi2 * S[1, 1], 0.0)) / res_m), min_cells), max_cells))
    gx = min(gx * widen, max_cells)
    gy = min(gy * widen, max_cells)
    node = nearest_node(lattice_index, node_xy_m, lat_ox, lat_oy, spacing_m, xp[0], xp[1])
    if node < 0:
        out[0] = math.nan
        return False
    ox = node_xy_m[node, 0]
    oy = node_xy_m[node, 1]
    cx = int(np.rint((xp[0] - ox) / res_m))
    cy = int(np.rint((xp[1] - oy) / res_m))
    res = np.empty((2, 4), dtype=np.float64)
    _node_match(
        node_hx,
        node_hy,
        node,
        hx,
        hy,
        pad,
        cx,
        cy,
        gx,
        gy,
        subcell,
        kappa,
        res_m,
        sigma_min_m,
        sigma_max_m,
        spread_m,
        res,
    )
    zx = ox + res[0, 0] * res_m
    zy = oy + res[1, 0] * res_m
    out[0] = zx
    out[1] = zy
    out[2] = res[0, 1] * res[1, 1] * scale2
    out[3] = res[0, 2] * res[1, 2] * scale2
    out[4] = res[0, 3]
    out[5] = res[1, 3]
    # gating.inside_gate with gate_chi2 * widen^2
    nx = zx - xp[0]
    ny = zy - xp[1]
    s00, s01, s10, s11 = S[0, 0], S[0, 1], S[1, 0], S[1, 1]
    det = s00 * s11 - s01 * s10
    d2 = (nx * (s11 * nx - s01 * ny) + ny * (s00 * ny - s10 * nx)) / det
    return d2 <= gate_chi2 * widen * widen


@njit
def _axis_global(
    node_h: np.ndarray,
    cur: np.ndarray,
    pad: int,
    max_shift: int,
    subcell: bool,
    best: np.ndarray,
    pos: np.ndarray,
) -> None:
    """One axis of :func:`global_match`: eq. 1 of every node and shift, then the best shift per node."""
    scores = np.empty((2 * max_shift + 1, node_h.shape[2]), dtype=np.int32)
    total = 0
    for j in range(cur.shape[0]):
        for ch in range(3):
            total += cur[j, ch]
    if total <= INT16_MAX:
        _match_all_serial16(node_h, cur, pad, max_shift, scores)
    else:
        _match_all_serial(node_h, cur, pad, max_shift, scores)
    _best_shift(scores, subcell, best, pos)


@njit
def global_match(
    node_hx: np.ndarray,
    node_hy: np.ndarray,
    hx: np.ndarray,
    hy: np.ndarray,
    pad: int,
    max_shift: int,
    subcell: bool,
    node_xy_m: np.ndarray,
    res_m: float,
    scale2: float,
    xy_out: np.ndarray,
    score_out: np.ndarray,
) -> None:
    """The global step's eq. 1 at every node over +-max_shift cells on both axes (``pipeline`` global_step).

    Per axis :func:`histograms.match_all_nodes` (in int16 where the current histogram's sum cannot
    overflow it) and :func:`histograms.best_shift`; fills the best position of every node xy_out float64
    (N, 2) [m] and its score SCALE^2 M_x* M_y* floored at 1e-12, score_out float64 (N,).
    """
    n_nodes = node_xy_m.shape[0]
    best = np.empty((2, n_nodes), dtype=np.float64)
    pos = np.empty((2, n_nodes), dtype=np.float64)
    # (x and y on two threads with prange: 1.7-1.9x for this kernel alone, but a whole replay only ~5 %
    # faster for twice the CPU time on the 2-core machine, measured: kept serial)
    _axis_global(node_hx, hx, pad, max_shift, subcell, best[0], pos[0])
    _axis_global(node_hy, hy, pad, max_shift, subcell, best[1], pos[1])
    for m in range(n_nodes):
        xy_out[m, 0] = node_xy_m[m, 0] + (pos[0, m] - max_shift) * res_m
        xy_out[m, 1] = node_xy_m[m, 1] + (pos[1, m] - max_shift) * res_m
        score_out[m] = max(best[0, m] * best[1, m] * scale2, 1e-12)


@njit
def belief_add_hypotheses(
    img: np.ndarray, xy: np.ndarray, mass: np.ndarray, ox: float, oy: float, spacing_m: float
) -> None:
    """Add each hypothesis's mass (H,) to the lattice cell nearest its position xy (H, 2) [m] (clamped to
    the lattice), in order: ``np.add.at`` of the same values (``pipeline._belief_image``)."""
    lh, lw = img.shape
    for h in range(xy.shape[0]):
        ci = min(max(int(np.rint((xy[h, 0] - ox) / spacing_m)), 0), lw - 1)
        ri = min(max(int(np.rint((xy[h, 1] - oy) / spacing_m)), 0), lh - 1)
        img[ri, ci] += mass[h]


@njit
def belief_quantize(img: np.ndarray, total: float, out: np.ndarray) -> None:
    """out int8 = clip(round(100 img / total), 0, 100) (img / total skipped when total <= 0)."""
    lh, lw = img.shape
    for r in range(lh):
        for c in range(lw):
            v = img[r, c] / total if total > 0 else img[r, c]
            q = np.rint(v * 100.0)
            out[r, c] = np.int8(min(max(q, 0.0), 100.0))


@njit
def best_far_node(
    node_xy_m: np.ndarray, node_log_l: np.ndarray, x: float, y: float, distance_m: float
) -> int:
    """The node with the largest log-likelihood (first of equals) among those farther than distance_m
    from (x, y), -1 if none is: the global step's challenger of the best hypothesis."""
    best = -1
    # squared distances decide all but the nodes within a relative 1e-9 of the distance, which take the
    # hypot the step-by-step version used (the same decision, exactly; hypot is ~5x a multiply-add)
    lo = distance_m * distance_m * (1.0 - 1e-9)
    hi = distance_m * distance_m * (1.0 + 1e-9)
    for m in range(node_xy_m.shape[0]):
        dx = node_xy_m[m, 0] - x
        dy = node_xy_m[m, 1] - y
        d2 = dx * dx + dy * dy
        far = d2 > hi or (d2 >= lo and math.hypot(dx, dy) > distance_m)
        if far and (best < 0 or node_log_l[m] > node_log_l[best]):
            best = m
    return best


TRACK_OK = 0
TRACK_FAILED = 1  # fail_updates missed gates in a row: the caller goes back to the global search


@njit
def _feasible(score: float, mean: float, count: int, ratio: float) -> bool:
    """:meth:`gating.FeasibilityMonitor.feasible`."""
    return count < 3 or score >= ratio * mean


@njit
def _accept(
    m: np.ndarray,
    laplace_noise: bool,
    sigma_m: float,
    i: int,
    R: np.ndarray,
    z: np.ndarray,
    valid: np.ndarray,
) -> None:
    """Hypothesis i takes the match m (window_match's output) as its measurement: z[i], valid[i], and R[i]
    scaled per column by the match's (Laplace) variance over sigma_m^2 (``R @ diag(d)``, pipeline's form)."""
    for b in range(2):
        d = (m[4 + b] if laplace_noise else sigma_m) / sigma_m
        d2 = d * d
        for a in range(2):
            R[i, a, b] = R[i, a, b] * d2
    z[i, 0] = m[0]
    z[i, 1] = m[1]
    valid[i] = True


@njit
def tracking_step(
    x: np.ndarray,
    P: np.ndarray,
    mu: np.ndarray,
    trans: np.ndarray,
    u: np.ndarray,
    q_sigma_m: np.ndarray,
    R0: np.ndarray,
    maps: tuple,
    hx: np.ndarray,
    hy: np.ndarray,
    match: tuple,
    laplace_noise: bool,
    scale2: float,
    feasible_ratio: float,
    feasible_length: int,
    fail_updates: int,
    redraw_attempts: int,
    monitor_mean: np.ndarray,
    monitor_counts: np.ndarray,
    x_out: np.ndarray,
    P_out: np.ndarray,
    mu_out: np.ndarray,
    xc: np.ndarray,
    Pc: np.ndarray,
) -> int:
    """One update of the single tracked hypothesis (``pipeline._Localizer.position_update`` in tracking
    mode with the node reference), in one compiled call: IMM mixing and prediction, the windowed match
    at the nearest node with soft gating (redraws in wider boxes until a feasible match), the
    feasibility monitor, the IMM update with the match's noise, and the combined estimate.

    The state x (1, M, 2), P (1, M, 2, 2), mu (1, M) is not modified; the updated one goes to x_out,
    P_out, mu_out and its combination to xc (1, 2), Pc (1, 2, 2). The monitor (running mean
    monitor_mean (1,), count and failures in a row monitor_counts int64 (2,)) is updated in place.
    Returns TRACK_FAILED (outputs undefined) when the gate has now failed ``fail_updates`` times in a
    row, else TRACK_OK.
    """
    sigma_m = match[7]
    n_m = mu.shape[1]
    xp_m = np.empty((1, n_m, 2))
    Pp_m = np.empty((1, n_m, 2, 2))
    c = np.empty((1, n_m))
    xp = np.empty((1, 2))
    Pp = np.empty((1, 2, 2))
    _mix_predict(x, P, mu, trans, u, q_sigma_m, xp_m, Pp_m, c, xp, Pp)
    S = np.empty((2, 2))
    for a in range(2):
        for b in range(2):
            S[a, b] = Pp[0, a, b] + R0[a, b]
    R = np.empty((1, 2, 2))
    R[0] = R0
    z = np.zeros((1, 2))
    valid = np.zeros(1, dtype=np.bool_)
    m = np.empty(6)
    inside = window_match(maps, hx, hy, xp[0], S, int(1), match, scale2, m)  # noqa: UP018 - not a literal
    if math.isnan(m[0]):  # predicted off the map's free space: a missed gate
        monitor_counts[1] += 1
        if monitor_counts[1] >= fail_updates:
            return TRACK_FAILED
    else:
        ok = inside and _feasible(m[2], monitor_mean[0], monitor_counts[0], feasible_ratio)
        # the monitor records the first match: a redrawn candidate keeps the estimate going, but the
        # gate still counts as missed
        if ok:
            monitor_counts[1] = 0
            monitor_counts[0] = min(monitor_counts[0] + 1, feasible_length)
            monitor_mean[0] += (m[2] - monitor_mean[0]) / monitor_counts[0]
        else:
            monitor_counts[1] += 1
        failed = monitor_counts[1] >= fail_updates
        widen = 1
        m2 = np.empty(6)
        while not ok and widen <= redraw_attempts:
            widen += 1
            window_match(maps, hx, hy, xp[0], S, widen, match, scale2, m2)
            if not math.isnan(m2[0]) and _feasible(m2[2], monitor_mean[0], monitor_counts[0], feasible_ratio):
                m[:] = m2
                ok = True
                for a in range(2):
                    for b in range(2):
                        R[0, a, b] = R0[a, b] * widen * widen
        if failed:
            return TRACK_FAILED
        if ok:
            _accept(m, laplace_noise, sigma_m, int(0), R, z, valid)  # noqa: UP018
    _update(xp_m, Pp_m, c, z, R, valid, x_out, P_out, mu_out)
    _combine(x_out, P_out, mu_out, xc, Pc)
    return TRACK_OK


@njit
def search_step(
    x: np.ndarray,
    P: np.ndarray,
    mu: np.ndarray,
    trans: np.ndarray,
    u: np.ndarray,
    q_sigma_m: np.ndarray,
    R0: np.ndarray,
    maps: tuple,
    hx: np.ndarray,
    hy: np.ndarray,
    match: tuple,
    laplace_noise: bool,
    scale2: float,
    x_out: np.ndarray,
    P_out: np.ndarray,
    mu_out: np.ndarray,
    xc: np.ndarray,
    Pc: np.ndarray,
    log_l: np.ndarray,
) -> None:
    """The hypotheses' update while searching globally (``pipeline._Localizer.position_update`` in global
    mode with the node reference), in one compiled call: IMM mixing and prediction of every hypothesis,
    its windowed match, the IMM update with the matches inside their validation regions, and the
    combination. Fills the new state (x_out (H, M, 2), P_out, mu_out), its combination (xc, Pc) and each
    hypothesis's log-likelihood log_l (H,): kappa log of its best score (inside the region) or of the score
    at its prediction (outside), kappa log 1e-6 where no node is near."""
    kappa = match[6]
    sigma_m = match[7]
    n_h, n_m = mu.shape
    xp_m = np.empty((n_h, n_m, 2))
    Pp_m = np.empty((n_h, n_m, 2, 2))
    c = np.empty((n_h, n_m))
    xp = np.empty((n_h, 2))
    Pp = np.empty((n_h, 2, 2))
    _mix_predict(x, P, mu, trans, u, q_sigma_m, xp_m, Pp_m, c, xp, Pp)
    R = np.empty((n_h, 2, 2))
    z = np.zeros((n_h, 2))
    valid = np.zeros(n_h, dtype=np.bool_)
    S = np.empty((2, 2))
    m = np.empty(6)
    for i in range(n_h):
        for a in range(2):
            for b in range(2):
                R[i, a, b] = R0[a, b]
                S[a, b] = Pp[i, a, b] + R0[a, b]
        inside = window_match(maps, hx, hy, xp[i], S, 1, match, scale2, m)
        if math.isnan(m[0]):  # predicted off the map's free space: no node to match against
            log_l[i] = kappa * math.log(1e-6)
            continue
        if inside:
            _accept(m, laplace_noise, sigma_m, i, R, z, valid)
            log_l[i] = kappa * math.log(max(m[2], 1e-12))
        else:
            log_l[i] = kappa * math.log(max(m[3], 1e-12))
    _update(xp_m, Pp_m, c, z, R, valid, x_out, P_out, mu_out)
    _combine(x_out, P_out, mu_out, xc, Pc)
