"""Plain-Python twins of the localizer's numba kernels, and a small synthetic sonar run for tests.

Each twin is the slowest obvious loop that follows the docstring of its kernel; the tests in
``test_loc_kernels.py`` compare both on many random inputs.
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.log.records import EPOCH_NS, SimulationRecord, SonarSetup
from histloc_cli.maps import GridMap
from histloc_cli.scenario import pioneer_2dx_sonars

# ----------------------------------------------------------------------------------- local grid


def accumulate_cones(sx, sy, syaw, rng, half, arc, n, res, arc_half, l_occ, l_free):  # type: ignore[no-untyped-def]
    """Twin of ``local_grid._accumulate_cones``: every cell of the grid tested against every reading."""
    out = np.zeros((n, n))
    for k in range(len(sx)):
        r = rng[k]
        if not r > 0:
            continue
        ux, uy = math.cos(syaw[k]), math.sin(syaw[k])
        for row in range(n):
            for col in range(n):
                cx = (col - n // 2 + 0.5) * res - sx[k]
                cy = (row - n // 2 + 0.5) * res - sy[k]
                d = math.hypot(cx, cy)
                if d > r + arc_half:
                    continue
                along = cx * ux + cy * uy
                if along <= 0:
                    continue
                across = abs(cx * uy - cy * ux)
                if along < math.cos(half[k]) * d and across > 0.5 * res:
                    continue
                if d < r - arc_half:
                    out[row, col] -= l_free
                elif arc[k]:
                    out[row, col] += l_occ
    return out


def classify(logodds, occ_t, free_t):  # type: ignore[no-untyped-def]
    out = np.full(logodds.shape, -1, dtype=np.int8)
    for r in range(logodds.shape[0]):
        for c in range(logodds.shape[1]):
            if logodds[r, c] >= occ_t:
                out[r, c] = 100
            elif logodds[r, c] <= -free_t:
                out[r, c] = 0
    return out


# ----------------------------------------------------------------------------------- histograms


def xy_histograms(states):  # type: ignore[no-untyped-def]
    h, w = states.shape
    hx = np.zeros((w, 3), dtype=np.int64)
    hy = np.zeros((h, 3), dtype=np.int64)
    for r in range(h):
        for c in range(w):
            ch = {100: 0, 0: 1}.get(int(states[r, c]), 2)
            hx[c, ch] += 1
            hy[r, ch] += 1
    return hx, hy


def match_score(node_h, node, cur_h, pad, s):  # type: ignore[no-untyped-def]
    """Eq. 1 count for one node and one shift s (robot at node + s cells)."""
    total = 0
    for j in range(cur_h.shape[0]):
        for ch in range(3):
            total += min(int(node_h[j + pad + s, ch, node]), int(cur_h[j, ch]))
    return total


def match_all(node_h, cur_h, pad, max_shift):  # type: ignore[no-untyped-def]
    out = np.zeros((2 * max_shift + 1, node_h.shape[2]), dtype=np.int64)
    for si, s in enumerate(range(-max_shift, max_shift + 1)):
        for m in range(node_h.shape[2]):
            out[si, m] = match_score(node_h, m, cur_h, pad, s)
    return out


# ---------------------------------------------------------------------------------- hybrid map


def visible_window(occ, px, py, window, n_rays, range_cells, through_unknown=True):  # type: ignore[no-untyped-def]
    """Twin of ``hybrid_map._visible_window`` by fine ray marching (1/64 cell steps), not grid traversal.

    With ``through_unknown`` a ray passes through map-unknown cells as through free ones and marks them -2
    (unknown within reach), else they stop it. Precedence over all rays: O, E > -2 > -1."""
    h, w = occ.shape
    states = np.full((window, window), -1, dtype=np.int8)
    wx0 = px - 0.5 * window
    wy0 = py - 0.5 * window
    step = 1.0 / 64.0
    for k in range(n_rays):
        a = 2 * math.pi * (k + 0.5) / n_rays
        dx, dy = math.cos(a), math.sin(a)
        t = 0.0
        last = None
        while t <= range_cells:
            ix = math.floor(px + t * dx)
            iy = math.floor(py + t * dy)
            t += step
            if (ix, iy) == last:
                continue
            last = (ix, iy)
            if not (0 <= ix < w and 0 <= iy < h):
                break
            v = occ[iy, ix]
            wc = math.floor(ix + 0.5 - wx0)
            wr = math.floor(iy + 0.5 - wy0)
            inside = 0 <= wc < window and 0 <= wr < window
            if v not in (0, 100):  # unknown to the map: seen through, as if free
                if not through_unknown:
                    break
                if inside and states[wr, wc] == -1:
                    states[wr, wc] = -2
                continue
            if v == 100:
                if inside:
                    states[wr, wc] = 100
                break
            if inside and states[wr, wc] != 100:
                states[wr, wc] = 0
    return states


def window_histograms(states, n, pad, credit_o, credit_e):  # type: ignore[no-untyped-def]
    """Twin of ``hybrid_map._window_histograms``, per cell: (hx, hy) int (n + 2 pad, 3) of the central
    band, -1 and -2 counted as U, and round(credit_o * w) added to O, round(credit_e * w) to E, w the
    number of -2 cells per column (hx) / row (hy)."""
    window = n + 2 * pad
    hx = np.zeros((window, 3), dtype=np.int64)
    hy = np.zeros((window, 3), dtype=np.int64)
    for j in range(window):
        col = states[pad:pad + n, j]
        row = states[j, pad:pad + n]
        for h, cells in ((hx, col), (hy, row)):
            h[j, 0] = int((cells == 100).sum())
            h[j, 1] = int((cells == 0).sum())
            h[j, 2] = int(((cells != 100) & (cells != 0)).sum())
            w = int((cells == -2).sum())
            h[j, 0] += math.floor(credit_o * w + 0.5)
            h[j, 1] += math.floor(credit_e * w + 0.5)
    return hx, hy


# ------------------------------------------------------------------------------------------ OVT


def ovt_polar(states, res, sectors):  # type: ignore[no-untyped-def]
    n = states.shape[0]
    polar = np.zeros(sectors)
    for r in range(n):
        for c in range(n):
            if states[r, c] != 100:
                continue
            x = (c - n // 2 + 0.5) * res
            y = (r - n // 2 + 0.5) * res
            beta = math.atan2(y, x) % (2 * math.pi)
            k = min(int(beta / (2 * math.pi) * sectors), sectors - 1)
            d = math.hypot(x, y)
            if polar[k] == 0 or d < polar[k]:
                polar[k] = d
    return polar


def chi2(current, reference, s):  # type: ignore[no-untyped-def]
    n = len(current)
    acc = 0.0
    for b in range(n):
        h = current[(b + s) % n]
        g = reference[b]
        if h + g == 0:
            continue
        acc += (h - g) ** 2 / (h + g)
    return acc


# ------------------------------------------------------------------------------ synthetic runs


def best_shift(scores, subcell):  # type: ignore[no-untyped-def]
    """Twin of ``histograms._best_shift``: per column, first maximum, parabola refinement."""
    n_s, n = scores.shape
    best = np.zeros(n)
    pos = np.zeros(n)
    for m in range(n):
        col = [float(v) for v in scores[:, m]]
        i = col.index(max(col))
        best[m] = col[i]
        pos[m] = i
        if subcell and n_s >= 3 and 0 < i < n_s - 1:
            denom = col[i - 1] - 2 * col[i] + col[i + 1]
            if denom < 0:
                pos[m] = i + min(max(0.5 * (col[i - 1] - col[i + 1]) / denom, -0.5), 0.5)
    return best, pos


def select_candidates(xy, score, count, separation_m):  # type: ignore[no-untyped-def]
    """Twin of ``hypotheses._select_candidates``: repeated argmax with suppression of the neighbours."""
    remaining = [m for m in range(len(score)) if math.isfinite(score[m])]
    chosen = []
    while remaining and len(chosen) < count:
        best = max(remaining, key=lambda m: (score[m], -m))
        chosen.append(best)
        remaining = [m for m in remaining if math.dist(xy[m], xy[best]) >= separation_m]
    return chosen


def merge(xy, log_p, distance_m):  # type: ignore[no-untyped-def]
    """Twin of ``hypotheses._merge``: most probable first; returns (kept ids, merged log-probabilities)."""
    order = sorted(range(len(log_p)), key=lambda i: (-log_p[i], i))
    kept: list[int] = []
    out = list(log_p)
    for i in order:
        target = next((j for j in kept if math.dist(xy[i], xy[j]) < distance_m), -1)
        if target < 0:
            kept.append(i)
        else:
            out[target] = math.log(math.exp(out[target]) + math.exp(out[i]))
    return kept, out


def _cast(occ: np.ndarray, res: float, x: float, y: float, a: float, rmax: float) -> float:
    step = res * 0.25
    t = 0.0
    c, s = math.cos(a), math.sin(a)
    h, w = occ.shape
    while t < rmax:
        ix = int(math.floor((x + t * c) / res))
        iy = int(math.floor((y + t * s) / res))
        if not (0 <= ix < w and 0 <= iy < h) or occ[iy, ix] == 100:
            return t
        t += step
    return math.inf


def synthetic_run(
    grid: GridMap,
    waypoints: list[tuple[float, float]],
    *,
    seed: int = 0,
    speed_mps: float = 0.5,
    beam_width_deg: float = 30.0,
    range_max_m: float = 5.0,
    odom_heading_drift: float = 0.01,
    compass_sigma_deg: float = 2.0,
    kidnap: tuple[float, tuple[float, float, float]] | None = None,
    dropout: tuple[float, float] | None = None,
) -> SimulationRecord:
    """A robot driving straight legs between waypoints (map frame, origin 0), 16 Pioneer sonars at 25 Hz.

    Sonar: nearest of 5 rays in the cone plus 1 cm noise; odometry: heading scaled by
    ``1 + odom_heading_drift``; compass: white noise. ``kidnap`` = (time [s], new pose) moves the truth
    only; ``dropout`` = (start, end) [s] removes all sonar readings in between.
    """
    gen = np.random.default_rng(seed)
    mounts = np.array([(t.x_m, t.y_m, math.radians(t.yaw_deg)) for t in pioneer_2dx_sonars()])
    dt = 0.02
    truth = [
        (
            waypoints[0][0],
            waypoints[0][1],
            math.atan2(waypoints[1][1] - waypoints[0][1], waypoints[1][0] - waypoints[0][0]),
        )
    ]
    odom = [(0.0, 0.0, 0.0)]
    goal = 1
    t = 0.0
    times = [0.0]
    kidnapped = False
    while goal < len(waypoints):
        x, y, th = truth[-1]
        gx, gy = waypoints[goal]
        want = math.atan2(gy - y, gx - x)
        err = math.atan2(math.sin(want - th), math.cos(want - th))
        w = max(-1.2, min(1.2, 3.0 * err))
        v = speed_mps if abs(err) < 0.3 else 0.05
        if math.hypot(gx - x, gy - y) < 0.15:
            goal += 1
            continue
        t += dt
        nx, ny, nth = x + v * dt * math.cos(th), y + v * dt * math.sin(th), th + w * dt
        if kidnap is not None and not kidnapped and t >= kidnap[0]:
            nx, ny, nth = kidnap[1]
            kidnapped = True
            # the robot now continues to the remaining goals from the new place
        truth.append((nx, ny, nth))
        ox, oy, oth = odom[-1]
        oth2 = oth + w * dt * (1 + odom_heading_drift)
        odom.append((ox + v * dt * math.cos(oth), oy + v * dt * math.sin(oth), oth2))
        times.append(t)
    tr = np.array(truth)
    od = np.array(odom)
    tt = np.array(times)
    # sonar firing
    firing = np.arange(0.0, tt[-1], 0.04)
    ids = np.arange(firing.size) % 16
    rng = np.empty(firing.size, dtype=np.float32)
    half = math.radians(beam_width_deg) / 2
    for i, (tf, sid) in enumerate(zip(firing, ids, strict=True)):
        j = min(int(round(tf / dt)), tr.shape[0] - 1)
        x, y, th = tr[j]
        mx, my, my_yaw = mounts[sid]
        sx = x + math.cos(th) * mx - math.sin(th) * my
        sy = y + math.sin(th) * mx + math.cos(th) * my
        best = math.inf
        for a in np.linspace(-half, half, 5):
            best = min(best, _cast(grid.occupancy, grid.resolution_m, sx, sy, th + my_yaw + a, range_max_m))
        rng[i] = best + gen.normal(0, 0.01) if math.isfinite(best) else math.inf
    keep = np.ones(firing.size, dtype=bool)
    if dropout is not None:
        keep = (firing < dropout[0]) | (firing >= dropout[1])
    comp = tr[:, 2] + gen.normal(0, math.radians(compass_sigma_deg), tr.shape[0])
    ct = tt[::5]
    comp = comp[::5]

    def to_ns(s: object) -> np.ndarray:
        return (EPOCH_NS + np.round(np.asarray(s) * 1e9)).astype(np.int64)

    kid = []
    if kidnap is not None:
        from histloc_cli.log.records import KidnapMark

        kid = [KidnapMark(int(to_ns(kidnap[0])), kidnap[1])]
    return SimulationRecord(
        scenario_name="synthetic",
        scenario_yaml="",
        seed=seed,
        duration_s=float(tt[-1]),
        grid=grid,
        sonar=SonarSetup(mounts, math.radians(beam_width_deg), 0.1, range_max_m),
        compass_mount=(0.0, 0.0),
        gt_t_ns=to_ns(tt),
        gt_pose=tr,
        odom_t_ns=to_ns(tt),
        odom_pose=od,
        odom_twist=np.zeros((tt.size, 2)),
        sonar_t_ns=to_ns(firing)[keep],
        sonar_id=ids[keep].astype(np.int16),
        sonar_range_m=rng[keep],
        compass_t_ns=to_ns(ct),
        compass_heading_rad=np.arctan2(np.sin(comp), np.cos(comp)),
        kidnaps=kid,
    )


# ------------------------------------------------------------------------------------------- IMM


def imm_mix(x, P, mu, trans):  # type: ignore[no-untyped-def]
    """Twin of ``imm._mix``: Bar-Shalom's mixing step written out per hypothesis and model pair."""
    n_h, n_m = mu.shape
    x0 = np.zeros((n_h, n_m, 2))
    P0 = np.zeros((n_h, n_m, 2, 2))
    c = np.zeros((n_h, n_m))
    for h in range(n_h):
        for j in range(n_m):
            c[h, j] = max(sum(mu[h, i] * trans[i, j] for i in range(n_m)), 1e-300)
            w = [mu[h, i] * trans[i, j] / c[h, j] for i in range(n_m)]
            x0[h, j] = sum(w[i] * x[h, i] for i in range(n_m))
            for i in range(n_m):
                d = x[h, i] - x0[h, j]
                P0[h, j] += w[i] * (P[h, i] + np.outer(d, d))
    return x0, P0, c


def imm_update(x, P, c, z, R, valid):  # type: ignore[no-untyped-def]
    """Twin of ``imm._update``: textbook Kalman update with numpy's inverse and the Gaussian density."""
    n_h, n_m = c.shape
    x_out = x.copy()
    P_out = P.copy()
    mu = c.copy()
    for h in range(n_h):
        if not valid[h]:
            continue
        lam = np.zeros(n_m)
        for j in range(n_m):
            S = P[h, j] + R[h]
            Si = np.linalg.inv(S)
            K = P[h, j] @ Si
            nu = z[h] - x[h, j]
            x_out[h, j] = x[h, j] + K @ nu
            Pn = (np.eye(2) - K) @ P[h, j]
            P_out[h, j] = 0.5 * (Pn + Pn.T)
            lam[j] = math.exp(-0.5 * nu @ Si @ nu) / (2 * math.pi * math.sqrt(np.linalg.det(S)))
        w = lam * c[h]
        mu[h] = w / w.sum()
    return x_out, P_out, mu


def imm_combine(x, P, mu):  # type: ignore[no-untyped-def]
    """Twin of ``imm._combine``."""
    n_h, n_m = mu.shape
    xc = np.zeros((n_h, 2))
    Pc = np.zeros((n_h, 2, 2))
    for h in range(n_h):
        xc[h] = sum(mu[h, j] * x[h, j] for j in range(n_m))
        for j in range(n_m):
            d = x[h, j] - xc[h]
            Pc[h] += mu[h, j] * (P[h, j] + np.outer(d, d))
    return xc, Pc


def node_match(  # type: ignore[no-untyped-def]
    node_hx, node_hy, node, hx, hy, pad, center, half, subcell, kappa, res, s_min, s_max, spread_max=0.0
):
    """Twin of ``histograms._node_match``: eq. 1 per shift with :func:`match_score`, then the best shift and
    the Laplace std of (M / M*)^kappa per axis (with ``spread`` at least its weighted spread about the best
    shift, capped at ``spread_max`` > 0, by numpy)."""
    out = np.zeros((2, 4))
    for axis, (node_h, cur_h) in enumerate(((node_hx, hx), (node_hy, hy))):
        c = min(max(center[axis], -pad), pad)
        lo, hi = max(c - half[axis], -pad), min(c + half[axis], pad)
        scores = np.array([match_score(node_h, node, cur_h, pad, s) for s in range(lo, hi + 1)])
        b, p = best_shift(scores[:, None], subcell)
        i = int(np.argmax(scores))
        sigma = s_max
        if 0 < i < len(scores) - 1:
            curv = kappa * (2 * scores[i] - scores[i - 1] - scores[i + 1]) / max(scores[i], 1)
            if curv > 0:
                sigma = min(max(res / math.sqrt(curv), s_min), s_max)
                if spread_max > 0:
                    w = (scores.astype(float) / float(scores[i])) ** kappa
                    off = np.arange(len(scores)) - i
                    width = res * math.sqrt(float(np.sum(w * off**2) / np.sum(w)))
                    sigma = max(sigma, min(width, spread_max))
        out[axis] = (lo + p[0], b[0], scores[c - lo], sigma)
    return out


def mean_threshold(polar):  # type: ignore[no-untyped-def]
    """Twin of ``ovt._mean_threshold``: the mean of the non-empty sectors by ``statistics.fmean``."""
    import statistics

    active = [v for v in polar if v > 0]
    if not active:
        return np.array(polar, dtype=float)
    mean = statistics.fmean(active)
    return np.array([0.0 if v < mean else v for v in polar])


def nearest_node(lattice_index, node_xy, ox, oy, spacing, x, y):  # type: ignore[no-untyped-def]
    """Twin of ``hybrid_map.nearest_node``: every node within 3 lattice rings, nearest of the first ring that
    holds any (the lattice point itself first)."""
    ci, ri = round((x - ox) / spacing), round((y - oy) / spacing)
    lh, lw = lattice_index.shape
    if 0 <= ri < lh and 0 <= ci < lw and lattice_index[ri, ci] >= 0:
        return int(lattice_index[ri, ci])
    for radius in range(4):
        ring = [
            int(lattice_index[r, c])
            for r in range(ri - radius, ri + radius + 1)
            for c in range(ci - radius, ci + radius + 1)
            if max(abs(r - ri), abs(c - ci)) == radius
            and 0 <= r < lh
            and 0 <= c < lw
            and lattice_index[r, c] >= 0
        ]
        if ring:
            return min(
                ring, key=lambda m: ((node_xy[m, 0] - x) ** 2 + (node_xy[m, 1] - y) ** 2, ring.index(m))
            )
    return -1


def pair_direction_histogram(x, y, w, pair_min_m, pair_max_m, bins):  # type: ignore[no-untyped-def]
    """Twin of ``structure.pair_direction_histogram``: every pair (i < j) in [min, max] apart adds
    w_i w_j d to the bin of its direction modulo pi."""
    hist = [0.0] * bins
    count = 0
    for i in range(len(x)):
        for j in range(i + 1, len(x)):
            dx, dy = x[j] - x[i], y[j] - y[i]
            d = math.hypot(dx, dy)
            if d * d < pair_min_m * pair_min_m or d * d > pair_max_m * pair_max_m:
                continue
            a = math.atan2(dy, dx) % math.pi
            hist[min(int(a * bins / math.pi), bins - 1)] += w[i] * w[j] * d
            count += 1
    return hist, count


def boundary_direction_histogram(boundary, resolution_m, pair_min_m, pair_max_m, bins):  # type: ignore[no-untyped-def]
    """Twin of ``structure.boundary_direction_histogram``: every pair of boundary cells once, its
    direction from the integer cell offsets, its distance compared in cells, weight = distance [m]."""
    cells = [(i, j) for i in range(boundary.shape[0]) for j in range(boundary.shape[1]) if boundary[i, j]]
    lo2, hi2 = (pair_min_m / resolution_m) ** 2, (pair_max_m / resolution_m) ** 2
    hist = [0.0] * bins
    count = 0
    for a in range(len(cells)):
        for b in range(a + 1, len(cells)):
            di, dj = cells[b][0] - cells[a][0], cells[b][1] - cells[a][1]
            d2 = float(di * di + dj * dj)
            if d2 < lo2 or d2 > hi2:
                continue
            ang = math.atan2(di, dj) % math.pi
            hist[min(int(ang * bins / math.pi), bins - 1)] += math.sqrt(d2) * resolution_m
            count += 1
    return hist, count


def smooth_circular(hist, sigma_bins):  # type: ignore[no-untyped-def]
    """Twin of ``structure.smooth_circular``: its weights (``structure.gaussian_kernel``) summed by
    ``np.roll`` copies, as the code before the compiled sum did."""
    from histloc_cli.localize.structure import gaussian_kernel

    h = np.asarray(hist, dtype=np.float64)
    if sigma_bins <= 0:
        return h.copy()
    kern, half = gaussian_kernel(h.shape[0], sigma_bins)
    out = np.zeros(h.shape[0])
    for off, wgt in zip(range(-half, half + 1), kern, strict=True):
        out += wgt * np.roll(h, off)
    return out


def circular_correlation(h_obs, h_map):  # type: ignore[no-untyped-def]
    """c[delta] = sum_k h_obs[k] h_map[(k + delta) mod B], as a loop."""
    n = len(h_obs)
    return [sum(h_obs[k] * h_map[(k + d) % n] for k in range(n)) for d in range(n)]


# ------------------------------------------------------------------------------------------ 2-D fit


def fit_search(ex, ey, centres, offsets, rotations, log_field, far, ox, oy, res):  # type: ignore[no-untyped-def]
    """Twin of ``scan_fit.fit_search``: every pose of the box scored by the mean of the cells' values under
    the turned and shifted end points (off the map: ``far``); the first best wins."""
    rows, cols = log_field.shape
    out = []
    for cx, cy in centres:
        best = (-math.inf, float(cx), float(cy), 0.0)
        for dx, dy in offsets:
            for rot in rotations:
                c, s = math.cos(rot), math.sin(rot)
                vals = []
                for x, y in zip(ex, ey, strict=True):
                    gx = (cx + dx - ox) / res + (c * x - s * y) / res
                    gy = (cy + dy - oy) / res + (s * x + c * y) / res
                    inside = 0 <= gx < cols and 0 <= gy < rows
                    vals.append(float(log_field[int(gy), int(gx)]) if inside else far)
                if vals and sum(vals) / len(vals) > best[0]:
                    best = (sum(vals) / len(vals), float(cx + dx), float(cy + dy), float(rot))
        out.append(best)
    return out


def fit_alternating(ex, ey, centres, offsets, rotations, log_field, far, ox, oy, res):  # type: ignore[no-untyped-def]
    """Twin of ``scan_fit.fit_alternating``: the twin of ``fit_search`` four times per centre (rotations,
    offsets with the end points turned, rotations, offsets); the third stage's rotation is the result's."""
    out = []
    for cx, cy in centres:
        _, x, y, r1 = fit_search(ex, ey, [(cx, cy)], [(0.0, 0.0)], rotations, log_field, far, ox, oy, res)[0]
        c, s = math.cos(r1), math.sin(r1)
        tx = [c * a - s * b for a, b in zip(ex, ey, strict=True)]
        ty = [s * a + c * b for a, b in zip(ex, ey, strict=True)]
        _, x, y, _ = fit_search(tx, ty, [(x, y)], offsets, [0.0], log_field, far, ox, oy, res)[0]
        _, x, y, r3 = fit_search(ex, ey, [(x, y)], [(0.0, 0.0)], rotations, log_field, far, ox, oy, res)[0]
        c, s = math.cos(r3), math.sin(r3)
        tx = [c * a - s * b for a, b in zip(ex, ey, strict=True)]
        ty = [s * a + c * b for a, b in zip(ex, ey, strict=True)]
        v, x, y, _ = fit_search(tx, ty, [(x, y)], offsets, [0.0], log_field, far, ox, oy, res)[0]
        out.append((v, x, y, r3))
    return out
