"""The MCL kernels (histloc_cli/localize/mcl/) against plain-Python twins written from the textbook.

Each twin is a short loop that follows Probabilistic Robotics (Tables 4.4, 5.6, 6.1, 6.3), Fox 2003
(eq. 13) or the brute-force definition (the distance transform, the clusters); the kernels are compared
on many random inputs with the stated tolerances.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from histloc_cli.distance import squared_distance_transform
from histloc_cli.localize.hybrid_map import _ray_distance
from histloc_cli.localize.mcl.motion import odometry_deltas, sample_motion_odometry, wrap_angle
from histloc_cli.localize.mcl.resample import (
    BinGrid,
    cluster_particles,
    cluster_stats,
    kld_limit,
    kld_resample,
    low_variance_indices,
    van_der_corput_order,
)
from histloc_cli.localize.mcl.sensor import (
    COMBINE_AMCL,
    COMBINE_PRODUCT,
    beam_model_loglik,
    build_likelihood_field,
    likelihood_field_loglik,
)
from histloc_cli.maps import GridMap

# ------------------------------------------------------------------------------------------ twins


def naive_motion(poses, deltas, alphas, noise):
    """Table 5.6 with AMCL's noise folding; deltas = (rot1, trans, rot2, rot1_noise, rot2_noise)."""
    rot1, trans, rot2, r1n, r2n = deltas
    a1, a2, a3, a4 = alphas
    out = []
    for (x, y, th), (e1, e2, e3) in zip(poses, noise, strict=True):
        r1 = rot1 - math.sqrt(a1 * r1n**2 + a2 * trans**2) * e1
        tr = trans - math.sqrt(a3 * trans**2 + a4 * (r1n**2 + r2n**2)) * e2
        r2 = rot2 - math.sqrt(a1 * r2n**2 + a2 * trans**2) * e3
        out.append((x + tr * math.cos(th + r1), y + tr * math.sin(th + r1), th + r1 + r2))
    return np.array(out)


def naive_edt_sq(sites):
    h, w = sites.shape
    pts = np.argwhere(sites)
    out = np.empty((h, w))
    for r in range(h):
        for c in range(w):
            out[r, c] = min((r - pr) ** 2 + (c - pc) ** 2 for pr, pc in pts)
    return out


def naive_field_value(grid, x, y, sigma, max_d):
    """exp(-d^2/2s^2) at the cell containing (x, y), d by brute force over occupied cells, capped."""
    res = grid.resolution_m
    ix = math.floor((x - grid.origin_x_m) / res)
    iy = math.floor((y - grid.origin_y_m) / res)
    if not (0 <= ix < grid.width and 0 <= iy < grid.height):
        d = max_d
    else:
        occ = np.argwhere(grid.occupancy == 100)
        d = min(math.hypot(iy - r, ix - c) for r, c in occ) * res
        d = min(d, max_d)
    return math.exp(-d * d / (2 * sigma * sigma))


def naive_lf_loglik(poses, beams, ranges, rmax, grid, sigma, max_d, z_hit, z_rand, combine):
    out = []
    for x, y, th in poses:
        acc = 1.0 if combine == COMBINE_AMCL else 0.0
        for (mx, my, myaw), r, zm in zip(beams, ranges, rmax, strict=True):
            if not math.isfinite(r) or r >= zm:
                continue
            ex, ey = mx + r * math.cos(myaw), my + r * math.sin(myaw)
            wx = x + math.cos(th) * ex - math.sin(th) * ey
            wy = y + math.sin(th) * ex + math.cos(th) * ey
            pz = z_hit * naive_field_value(grid, wx, wy, sigma, max_d) + z_rand / zm
            acc = acc + pz**3 if combine == COMBINE_AMCL else acc + math.log(pz)
        out.append(math.log(acc) if combine == COMBINE_AMCL else acc)
    return np.array(out)


def naive_beam_loglik(poses, beams, ranges, rmax, half, rays, grid_obst, grid, p, combine):
    z_hit, z_short, z_max, z_rand, sigma, lam = p
    res = grid.resolution_m
    out = []
    for x, y, th in poses:
        acc = 1.0 if combine == COMBINE_AMCL else 0.0
        for (mx, my, myaw), z, zm, ha in zip(beams, ranges, rmax, half, strict=True):
            sx = x + math.cos(th) * mx - math.sin(th) * my
            sy = y + math.sin(th) * mx + math.cos(th) * my
            best = math.inf
            for j in range(rays):
                a = th + myaw + (0.0 if rays == 1 else ha * (2.0 * j / (rays - 1) - 1.0))
                d = _ray_distance.py_func(
                    grid_obst,
                    (sx - grid.origin_x_m) / res,
                    (sy - grid.origin_y_m) / res,
                    math.cos(a),
                    math.sin(a),
                    zm / res,
                )
                best = min(best, d)
            z_star = min(best * res, zm)
            if not math.isfinite(z) or z > zm:
                z = zm
            pz = z_hit * math.exp(-((z - z_star) ** 2) / (2 * sigma**2))
            if z < z_star:
                pz += z_short * lam * math.exp(-lam * z)
            pz += z_max if z >= zm else z_rand / zm
            acc = acc + pz**3 if combine == COMBINE_AMCL else acc + math.log(pz)
        out.append(math.log(acc) if combine == COMBINE_AMCL else acc)
    return np.array(out)


def naive_low_variance(w, r, m):
    """Table 4.4 with r in [0, 1/m)."""
    out = []
    c = w[0]
    i = 0
    for j in range(m):
        u = r + j / m
        while u > c and i < len(w) - 1:
            i += 1
            c += w[i]
        out.append(i)
    return out


def naive_kld_bound(k, err, z):
    if k <= 1:
        return 0.0
    return math.ceil((k - 1) / (2 * err) * (1 - 2 / (9 * (k - 1)) + math.sqrt(2 / (9 * (k - 1))) * z) ** 3)


def naive_clusters(poses, bins: BinGrid):
    """Connected components of occupied bins (26-neighbourhood, yaw wrapping) by breadth-first search."""

    def key(p):
        ix = min(max(math.floor((p[0] - bins.x0_m) / bins.size_m), 0), bins.nx - 1)
        iy = min(max(math.floor((p[1] - bins.y0_m) / bins.size_m), 0), bins.ny - 1)
        return ix, iy, math.floor(p[2] / bins.size_rad) % bins.na

    keys = [key(p) for p in poses]
    occupied = set(keys)
    comp: dict[tuple[int, int, int], int] = {}
    n = 0
    for start in keys:
        if start in comp:
            continue
        comp[start] = n
        todo = [start]
        while todo:
            ix, iy, ia = todo.pop()
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for da in (-1, 0, 1):
                        nb = (ix + dx, iy + dy, (ia + da) % bins.na)
                        if nb in occupied and nb not in comp:
                            comp[nb] = n
                            todo.append(nb)
        n += 1
    return [comp[k] for k in keys], n


# ------------------------------------------------------------------------------------------ helpers


def random_grid(rng, h=24, w=30, p_occ=0.08, res=0.1):
    occ = np.where(rng.random((h, w)) < p_occ, 100, 0).astype(np.int8)
    occ[rng.random((h, w)) < 0.03] = -1
    occ[0, 0] = 100
    return GridMap(occ, res, float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)))


def random_poses(rng, grid, n):
    w, h = grid.size_m
    return np.column_stack(
        [
            grid.origin_x_m + rng.uniform(-0.2, w + 0.2, n),
            grid.origin_y_m + rng.uniform(-0.2, h + 0.2, n),
            rng.uniform(-math.pi, math.pi, n),
        ]
    )


# -------------------------------------------------------------------------------------------- tests


def test_motion_sample_matches_twin_with_the_same_noise():
    rng = np.random.default_rng(1)
    for _ in range(200):
        n = int(rng.integers(1, 40))
        poses = rng.normal(0, 3, (n, 3))
        prev = rng.normal(0, 2, 3)
        cur = prev + rng.normal(0, 0.3, 3) * rng.choice([0.01, 1.0])
        deltas = odometry_deltas(prev, cur)
        alphas = tuple(rng.uniform(0, 0.5, 4))
        noise = rng.standard_normal((n, 3))
        got = poses.copy()
        sample_motion_odometry(got, *deltas, *alphas, noise)
        np.testing.assert_allclose(got, naive_motion(poses, deltas, alphas, noise), rtol=1e-12, atol=1e-12)


def test_motion_without_noise_reproduces_the_odometry_step():
    rng = np.random.default_rng(2)
    for _ in range(100):
        prev = rng.normal(0, 2, 3)
        cur = prev + rng.normal(0, 0.5, 3)
        deltas = odometry_deltas(prev, cur)
        pose = np.array([prev])
        sample_motion_odometry(pose, *deltas, 0.2, 0.2, 0.2, 0.2, np.zeros((1, 3)))
        assert pose[0, :2] == pytest.approx(cur[:2], abs=1e-9)
        assert wrap_angle(pose[0, 2] - cur[2]) == pytest.approx(0.0, abs=1e-9)


def test_backward_motion_is_not_noised_as_two_half_turns():
    # straight back by 1 m: rot1 = pi, but the variance uses min(|rot|, |pi - rot|) = 0 (AMCL)
    rot1, trans, rot2, r1n, r2n = odometry_deltas(np.zeros(3), np.array([-1.0, 0.0, 0.0]))
    assert abs(rot1) == pytest.approx(math.pi)
    assert trans == pytest.approx(1.0)
    assert r1n == pytest.approx(0.0, abs=1e-12) and r2n == pytest.approx(0.0, abs=1e-12)
    # a tiny step has no heading: rot1 = 0
    assert odometry_deltas(np.zeros(3), np.array([0.001, 0.004, 0.3]))[0] == 0.0


def test_distance_transform_is_exact():
    rng = np.random.default_rng(3)
    for _ in range(40):
        h, w = int(rng.integers(1, 18)), int(rng.integers(1, 18))
        sites = rng.random((h, w)) < rng.uniform(0.01, 0.4)
        sites[rng.integers(h), rng.integers(w)] = True
        np.testing.assert_array_equal(squared_distance_transform(sites.astype(np.uint8)), naive_edt_sq(sites))


@pytest.mark.parametrize("combine", [COMBINE_AMCL, COMBINE_PRODUCT])
def test_likelihood_field_matches_twin(combine):
    rng = np.random.default_rng(4 + combine)
    for _ in range(15):
        grid = random_grid(rng)
        sigma, max_d = float(rng.uniform(0.05, 0.4)), float(rng.uniform(0.3, 2.0))
        z_hit, z_rand = float(rng.uniform(0.5, 1.0)), float(rng.uniform(0.01, 0.3))
        field, far = build_likelihood_field(grid, sigma_hit_m=sigma, max_dist_m=max_d)
        n, k = int(rng.integers(1, 30)), int(rng.integers(1, 12))
        poses = random_poses(rng, grid, n)
        beams = np.column_stack([rng.normal(0, 0.2, k), rng.normal(0, 0.2, k), rng.uniform(-3, 3, k)])
        rmax = np.full(k, 2.0)
        ranges = rng.uniform(0.05, 2.5, k)
        ranges[rng.random(k) < 0.2] = np.inf
        out = np.empty(n)
        likelihood_field_loglik(
            poses,
            beams,
            ranges,
            rmax,
            field,
            far,
            grid.origin_x_m,
            grid.origin_y_m,
            grid.resolution_m,
            z_hit,
            z_rand,
            combine,
            out,
        )
        want = naive_lf_loglik(poses, beams, ranges, rmax, grid, sigma, max_d, z_hit, z_rand, combine)
        # the field is tabulated in float32 (relative rounding 6e-8 per lookup)
        np.testing.assert_allclose(out, want, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("combine", [COMBINE_AMCL, COMBINE_PRODUCT])
@pytest.mark.parametrize("rays", [1, 5])
def test_beam_model_matches_twin(combine, rays):
    rng = np.random.default_rng(10 * rays + combine)
    for _ in range(15):
        grid = random_grid(rng)
        obst = np.ascontiguousarray(grid.occupancy != 0, dtype=np.uint8)
        params = (0.8, 0.1, 0.05, 0.05, float(rng.uniform(0.05, 0.4)), 0.1)
        n, k = int(rng.integers(1, 20)), int(rng.integers(1, 10))
        poses = random_poses(rng, grid, n)
        beams = np.column_stack([rng.normal(0, 0.2, k), rng.normal(0, 0.2, k), rng.uniform(-3, 3, k)])
        rmax = np.full(k, 1.5)
        half = np.full(k, math.radians(15))
        ranges = rng.uniform(0.05, 1.6, k)
        ranges[rng.random(k) < 0.2] = np.inf
        out = np.empty(n)
        beam_model_loglik(
            poses,
            beams,
            ranges,
            rmax,
            half,
            rays,
            obst,
            grid.origin_x_m,
            grid.origin_y_m,
            grid.resolution_m,
            *params,
            combine,
            out,
        )
        want = naive_beam_loglik(poses, beams, ranges, rmax, half, rays, obst, grid, params, combine)
        np.testing.assert_allclose(out, want, rtol=1e-9, atol=1e-9)


def test_low_variance_matches_table_4_4():
    rng = np.random.default_rng(5)
    for _ in range(200):
        n = int(rng.integers(1, 60))
        w = rng.random(n) ** 3
        w /= w.sum()
        m = int(rng.integers(1, 120))
        r = float(rng.uniform(0, 1.0 / m))
        got = low_variance_indices(w, r, m)
        assert got.tolist() == naive_low_variance(w, r, m)
        # every particle is drawn floor(m w) or ceil(m w) times
        counts = np.bincount(got, minlength=n)
        assert np.all(counts >= np.floor(m * w - 1e-9)) and np.all(counts <= np.ceil(m * w + 1e-9))


def test_kld_resample_without_early_stop_is_the_low_variance_draw():
    rng = np.random.default_rng(6)
    bins = BinGrid.over(0.0, 0.0, 10.0, 10.0, size_m=0.5, size_deg=10.0)
    for _ in range(50):
        n = int(rng.integers(1, 80))
        poses = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 10, n), rng.uniform(-3, 3, n)])
        w = rng.random(n) ** 2
        w /= w.sum()
        m = int(rng.integers(1, 200))
        r = float(rng.random())
        order = van_der_corput_order(m)
        out = np.empty((m, 3))
        n_new, n_rand = kld_resample(
            poses, np.cumsum(w), r, order, np.ones(m), 0.0, np.zeros((m, 3)), m, 0.01, 0.99, *bins.args(), out
        )
        assert (n_new, n_rand) == (m, 0)
        want = poses[naive_low_variance(w, r / m, m)]
        key = np.lexsort(out.T)
        np.testing.assert_array_equal(out[key], want[np.lexsort(want.T)])
        assert np.all(bins.marks == -1)


def test_kld_resample_stops_at_the_fox_bound_and_injects_random_particles():
    rng = np.random.default_rng(7)
    bins = BinGrid.over(0.0, 0.0, 20.0, 20.0, size_m=0.5, size_deg=10.0)
    m = 5000
    order = van_der_corput_order(m)
    # a cloud over some 100 bins: the draw stops once n > bound(k), well before m
    poses = np.column_stack([rng.uniform(4, 6, m), rng.uniform(4, 6, m), rng.uniform(-0.5, 0.5, m)])
    w = np.full(m, 1.0 / m)
    out = np.empty((m, 3))
    n_new, _ = kld_resample(
        poses, np.cumsum(w), 0.3, order, np.ones(m), 0.0, out, 10, 0.05, 0.99, *bins.args(), out
    )
    assert n_new < m
    keys = {
        tuple(np.floor([p[0] / 0.5, p[1] / 0.5, (p[2] % (2 * math.pi)) / bins.size_rad])) for p in out[:n_new]
    }
    assert n_new - 1 <= naive_kld_bound(len(keys), 0.05, 0.99) < n_new
    # a concentrated cloud: one bin, the bound is 0, min_n decides
    tight = np.tile([[3.1, 3.1, 0.01]], (m, 1))
    n_new, _ = kld_resample(
        tight, np.cumsum(w), 0.3, order, np.ones(m), 0.0, out, 123, 0.01, 0.99, *bins.args(), out
    )
    assert n_new == 123
    # p_random = 1: every particle is the random one offered
    rand = np.column_stack([np.arange(m) * 1e-3, np.zeros(m), np.zeros(m)])
    n_new, n_rand = kld_resample(
        tight, np.cumsum(w), 0.3, order, np.zeros(m), 1.0, rand, 200, 0.01, 0.99, *bins.args(), out
    )
    assert n_rand == n_new
    np.testing.assert_array_equal(out[:n_new], rand[:n_new])


def test_kld_bound_is_the_closed_form_and_near_the_chi_square_quantile():
    scipy_stats = pytest.importorskip("scipy.stats")
    for k in range(0, 400):
        for err, z in ((0.01, 0.99), (0.05, 2.33), (0.2, 1.0)):
            assert kld_limit(k, err, z) == naive_kld_bound(k, err, z)
    # Wilson-Hilferty is close to the exact quantile chi^2_{k-1, 1-delta} / (2 eps), delta = 1 - Phi(z)
    for k in (10, 50, 200, 1000):
        exact = scipy_stats.chi2.ppf(scipy_stats.norm.cdf(2.33), k - 1) / (2 * 0.05)
        assert kld_limit(k, 0.05, 2.33) == pytest.approx(exact, rel=0.02)


def test_van_der_corput_order_is_a_permutation_with_even_prefixes():
    for m in (1, 2, 7, 64, 1000, 5000):
        order = van_der_corput_order(m)
        assert sorted(order.tolist()) == list(range(m))
    order = van_der_corput_order(1024)
    for prefix in (16, 128):  # each of the prefix's equal slices of [0, 1024) holds exactly one pointer
        counts = np.bincount(order[:prefix] * prefix // 1024, minlength=prefix)
        assert np.all(counts == 1)


def test_clusters_match_breadth_first_search():
    rng = np.random.default_rng(8)
    bins = BinGrid.over(-1.0, -2.0, 8.0, 6.0, size_m=0.5, size_deg=30.0)
    for _ in range(60):
        n = int(rng.integers(1, 150))
        centres = rng.uniform([-1, -2, -3], [7, 4, 3], (int(rng.integers(1, 5)), 3))
        pick = rng.integers(0, centres.shape[0], n)
        poses = centres[pick] + rng.normal(0, rng.uniform(0.05, 1.0), (n, 3))
        labels = np.empty(n, dtype=np.int64)
        n_cl = cluster_particles(poses, *bins.args(), labels)
        want, n_want = naive_clusters(poses, bins)
        assert n_cl == n_want
        assert labels.tolist() == want
        assert np.all(bins.marks == -1)


def naive_cluster_stats(poses, w, labels, n_cl):
    weight = np.zeros(n_cl)
    mean = np.zeros((n_cl, 3))
    for c in range(n_cl):
        sel = labels == c
        wc = w[sel]
        weight[c] = wc.sum()
        mean[c, 0] = np.dot(wc, poses[sel, 0]) / wc.sum()
        mean[c, 1] = np.dot(wc, poses[sel, 1]) / wc.sum()
        mean[c, 2] = math.atan2(np.dot(wc, np.sin(poses[sel, 2])), np.dot(wc, np.cos(poses[sel, 2])))
    mx, my = np.dot(w, poses[:, 0]), np.dot(w, poses[:, 1])
    yaw = math.atan2(np.dot(w, np.sin(poses[:, 2])), np.dot(w, np.cos(poses[:, 2])))
    d = np.column_stack([poses[:, 0] - mx, poses[:, 1] - my, [wrap_angle(a - yaw) for a in poses[:, 2]]])
    return weight, mean, (d * w[:, None]).T @ d


def test_cluster_stats_match_twin():
    rng = np.random.default_rng(9)
    bins = BinGrid.over(-1.0, -2.0, 8.0, 6.0, size_m=0.5, size_deg=30.0)
    for _ in range(60):
        n = int(rng.integers(1, 150))
        poses = rng.uniform([-1, -2, -3.1], [7, 4, 3.1], (int(rng.integers(1, 4)), 3))[rng.integers(0, 1, n)]
        poses = poses + rng.normal(0, 0.4, (n, 3))
        w = rng.random(n) + 1e-3
        w /= w.sum()
        labels = np.empty(n, dtype=np.int64)
        n_cl = cluster_particles(poses, *bins.args(), labels)
        got = cluster_stats(poses, w, labels, n_cl)
        for g, e in zip(got, naive_cluster_stats(poses, w, labels, n_cl), strict=True):
            np.testing.assert_allclose(g, e, rtol=1e-9, atol=1e-12)
