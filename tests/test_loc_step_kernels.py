"""The per-update drivers (localize/step_kernels.py, imm.mix_predict, the OVT tables) against the
step-by-step calls they replace, on random inputs: the results must be bit-identical, because the
replay's estimates are (the step-by-step calls are themselves tested against naive twins in
test_loc_kernels.py)."""

from __future__ import annotations

import math

import naive_loc
import numpy as np
import pytest

from histloc_cli.localize import gating, histograms, imm, local_grid, ovt, step_kernels
from histloc_cli.localize.hybrid_map import (
    HybridMap,
    HybridMapParams,
    build_hybrid_map_from_params,
    nearest_node,
)
from histloc_cli.maps import GridMap

N_CASES = 200
GRID = dict(
    arc_thickness_m=0.1, logodds_occupied=0.9, logodds_free=0.4, occupied_threshold=0.5, free_threshold=0.3
)


def _grid_args(n: int, res: float) -> tuple[int, float, float, float, float, float, float]:
    g = GRID
    return (n, res, 0.5 * g["arc_thickness_m"], g["logodds_occupied"], g["logodds_free"],
            g["occupied_threshold"], g["free_threshold"])  # fmt: skip


def _random_window(gen: np.random.Generator, k: int, n: int, res: float) -> dict[str, np.ndarray]:
    laser = gen.random() < 0.3
    return {
        "sensor_odom": np.column_stack(
            [gen.uniform(-3, 3, k), gen.uniform(-3, 3, k), gen.uniform(-math.pi, math.pi, k)]
        ),
        "robot": np.array([gen.uniform(-3, 3), gen.uniform(-3, 3), gen.uniform(-4, 4)]),
        "range": np.where(gen.random(k) < 0.1, 0.0, gen.uniform(0.05, 0.6 * n * res, k)),
        "half": np.full(k, 0.002) if laser else gen.uniform(0.05, 0.3, k),
        "echo": gen.random(k) < 0.8,
        "range_max": np.full(k, float(gen.choice([3.0, 5.0]))),
    }


def _step_by_step_grid(w: dict[str, np.ndarray], heading: float, n: int, res: float) -> tuple:
    x, y, yaw = local_grid.place_readings(reading_sensor_odom=w["sensor_odom"], robot_odom=w["robot"],
                                          heading_rad=heading)  # fmt: skip
    states = local_grid.build_local_grid(
        sensor_x_m=x, sensor_y_m=y, sensor_yaw_rad=yaw, range_m=w["range"], half_angle_rad=w["half"],
        occupied_arc=w["echo"], size_cells=n, resolution_m=res, **GRID,
    )  # fmt: skip
    return (x, y, yaw), states


@pytest.mark.parametrize("threshold", [True, False])
def test_observe_equals_place_build_polar(threshold: bool) -> None:
    gen = np.random.default_rng(101)
    for _ in range(N_CASES):
        n = int(gen.choice([20, 40, 60]))
        res = float(gen.choice([0.05, 0.1]))
        sectors = int(gen.choice([36, 90, 360]))
        k = int(gen.integers(1, 30))
        w = _random_window(gen, k, n, res)
        heading = float(gen.uniform(-math.pi, math.pi))
        (x, y, yaw), want_states = _step_by_step_grid(w, heading, n, res)
        raw, want_count = ovt.ovt_polar_histogram(want_states, resolution_m=res, sectors=sectors)
        want_polar = ovt.mean_threshold(raw) if threshold else raw
        tables = ovt.OvtTables(n, res, sectors)
        placed = np.empty((3, k))
        states = np.empty((n, n), dtype=np.int8)
        polar = np.empty(sectors)
        count = step_kernels.observe(
            w["sensor_odom"], w["robot"], heading, w["range"], w["half"], w["echo"], _grid_args(n, res),
            (tables.d, tables.k0, tables.k1), threshold, True, placed, states, polar,
        )  # fmt: skip
        np.testing.assert_array_equal(placed, np.stack([x, y, yaw]))
        np.testing.assert_array_equal(states, want_states)
        np.testing.assert_array_equal(polar, want_polar)
        assert count == want_count


def test_ovt_tables_give_the_direct_polar() -> None:
    gen = np.random.default_rng(102)
    for footprint in (True, False):
        for _ in range(N_CASES // 2):
            n = int(gen.choice([10, 30, 60]))
            res = float(gen.choice([0.05, 0.1, 0.2]))
            sectors = int(gen.choice([36, 72, 360, 720]))
            states = gen.choice(np.array([100, 0, -1], dtype=np.int8), size=(n, n), p=[0.1, 0.6, 0.3])
            want, want_count = ovt.ovt_polar_histogram(states, resolution_m=res, sectors=sectors,
                                                       footprint=footprint)  # fmt: skip
            t = ovt.OvtTables(n, res, sectors, footprint)
            got = np.empty(sectors)
            count = ovt._ovt_polar_from_tables(states, t.d, t.k0, t.k1, sectors, got)
            np.testing.assert_array_equal(got, want)
            assert count == want_count


def _random_world(gen: np.random.Generator) -> GridMap:
    occ = np.zeros((int(gen.integers(60, 120)), int(gen.integers(60, 120))), dtype=np.int8)
    occ[0, :] = occ[-1, :] = 100
    occ[:, 0] = occ[:, -1] = 100
    for _ in range(int(gen.integers(2, 12))):
        r, c = int(gen.integers(0, occ.shape[0])), int(gen.integers(0, occ.shape[1]))
        occ[r : r + int(gen.integers(1, 15)), c : c + int(gen.integers(1, 15))] = 100
    return GridMap(occ, 0.1, float(gen.uniform(-3, 3)), float(gen.uniform(-3, 3)))


def _small_hybrid_map(gen: np.random.Generator, n: int = 20, pad: int = 6) -> HybridMap:
    params = HybridMapParams(resolution_m=0.1, size_cells=n, pad_cells=pad, node_spacing_m=0.4,
                             node_clearance_m=0.2, visibility_rays=90, range_max_m=3.0)  # fmt: skip
    return build_hybrid_map_from_params(_random_world(gen), params, use_cache=False)


def test_map_reference_polar_equals_expected_ranges_and_grid() -> None:
    gen = np.random.default_rng(103)
    for case in range(40):
        hmap = _small_hybrid_map(gen)
        n, res, sectors = 40, 0.1, 360
        tables = ovt.OvtTables(n, res, sectors)
        for _ in range(5):
            k = int(gen.integers(1, 25))
            w = _random_window(gen, k, n, res)
            heading = float(gen.uniform(-math.pi, math.pi))
            (x, y, yaw), _ = _step_by_step_grid(w, heading, n, res)
            node = int(gen.integers(0, hmap.n_nodes))
            est = hmap.node_xy_m[node] + gen.uniform(-0.3, 0.3, 2)
            n_sub = int(gen.integers(1, 7))
            exp_r = hybrid_expected(hmap, x + est[0], y + est[1], yaw, w["half"], n_sub, w["range_max"])
            exp_echo = np.isfinite(exp_r) & (exp_r < w["range_max"] * 0.999)
            exp_states = local_grid.build_local_grid(
                sensor_x_m=x, sensor_y_m=y, sensor_yaw_rad=yaw, range_m=np.where(exp_echo, exp_r, 0.0),
                half_angle_rad=w["half"], occupied_arc=exp_echo, size_cells=n, resolution_m=res, **GRID,
            )  # fmt: skip
            want = ovt.mean_threshold(
                ovt.ovt_polar_histogram(exp_states, resolution_m=res, sectors=sectors)[0]
            )
            got = np.empty(sectors)
            nz = step_kernels.map_reference_polar(
                hmap.occupancy, hmap.origin_x_m, hmap.origin_y_m, hmap.params.resolution_m,
                np.stack([x, y, yaw]), float(est[0]), float(est[1]), w["half"], w["range_max"], n_sub,
                _grid_args(n, res), (tables.d, tables.k0, tables.k1), True, got,
            )  # fmt: skip
            np.testing.assert_array_equal(got, want)
            assert nz == np.count_nonzero(want)
        assert case >= 0


def hybrid_expected(hmap: HybridMap, x, y, yaw, half, n_sub, range_max):  # type: ignore[no-untyped-def]
    from histloc_cli.localize.hybrid_map import expected_ranges

    return expected_ranges(hmap, x_m=x, y_m=y, yaw_rad=yaw, half_angle_rad=half, n_sub=n_sub,
                           range_max_m=float(range_max.max()))  # fmt: skip


def test_matching_orientation_equals_ovt() -> None:
    gen = np.random.default_rng(104)
    for case in range(N_CASES * 2):
        sectors = int(gen.choice([36, 72, 360]))
        cur = np.where(gen.random(sectors) < 0.5, 0.0, gen.uniform(0.1, 3.0, sectors))
        ref = np.roll(cur, int(gen.integers(-5, 6))) if case % 2 else gen.uniform(0, 3, sectors)
        if case % 7 == 0:
            cur = np.round(cur)  # equal values: ties between shifts
            ref = np.round(ref)
        max_deg = float(gen.uniform(1, 30))
        used, pred = float(gen.uniform(-4, 4)), float(gen.uniform(-4, 4))
        tie = float(gen.choice([0.0, 1e-9, 0.05]))
        want, _ = ovt.matching_orientation(cur, ref, theta_used_rad=used, theta_pred_rad=pred,
                                           max_shift_deg=max_deg, tie_tolerance=tie)  # fmt: skip
        m = int(math.floor(math.radians(max_deg) / (2 * math.pi / sectors)))
        got = step_kernels.matching_orientation(cur, ref, used, pred, m, tie)
        assert got == want


def test_weighted_histograms_equal_xy_histograms_times_weights() -> None:
    gen = np.random.default_rng(105)
    for _ in range(N_CASES):
        n = int(gen.integers(1, 40))
        st = gen.choice(np.array([100, 0, -1], dtype=np.int8), size=(n, n))
        w = gen.integers(0, 4, 3).astype(np.int32)
        hx, hy = np.empty((n, 3), dtype=np.int32), np.empty((n, 3), dtype=np.int32)
        step_kernels.weighted_histograms(st, w, hx, hy)
        wx, wy = histograms.xy_histograms(st)
        np.testing.assert_array_equal(hx, wx * w[None, :])
        np.testing.assert_array_equal(hy, wy * w[None, :])


def test_nearest_node_matches_naive() -> None:
    gen = np.random.default_rng(106)
    for _ in range(10):
        hmap = _small_hybrid_map(gen)
        lo = np.array([hmap.origin_x_m, hmap.origin_y_m]) - 1.0
        hi = lo + np.array(hmap.occupancy.shape[::-1]) * hmap.params.resolution_m + 2.0
        ox, oy = hmap.lattice_origin_m
        sp = hmap.params.node_spacing_m
        for x, y in gen.uniform(lo, hi, (300, 2)):
            got = nearest_node(hmap.lattice_index, hmap.node_xy_m, ox, oy, sp, x, y)
            assert got == naive_loc.nearest_node(hmap.lattice_index, hmap.node_xy_m, ox, oy, sp, x, y)
            assert got == hmap.nearest_node(float(x), float(y))


def test_window_match_equals_gate_node_match_and_ellipse() -> None:
    gen = np.random.default_rng(107)
    n, pad, res = 20, 6, 0.1
    for _ in range(10):
        hmap = _small_hybrid_map(gen, n, pad)
        w = np.array([1, 1, 0], dtype=np.int32)
        node_hx = (hmap.hx * w[None, :, None]).astype(np.int16)
        node_hy = (hmap.hy * w[None, :, None]).astype(np.int16)
        length, n_nodes = node_hx.shape[0], node_hx.shape[2]
        major = (np.empty((n_nodes, length, 3), np.int16), np.empty((n_nodes, length, 3), np.int16),
                 np.zeros(n_nodes, np.bool_))  # fmt: skip
        for case in range(40):
            hx = (gen.integers(0, 20, (n, 3)) * w).astype(np.int32)
            hy = (gen.integers(0, 20, (n, 3)) * w).astype(np.int32)
            xp = hmap.node_xy_m[int(gen.integers(0, hmap.n_nodes))] + gen.uniform(-0.5, 0.5, 2)
            a = gen.normal(0, 0.15, (2, 2))
            S = a @ a.T + 0.01 * np.eye(2)
            widen = int(gen.integers(1, 4))
            gate, kappa, subcell = float(gen.uniform(2, 12)), float(gen.uniform(1, 10)), bool(case % 2)
            spread = (0.0, 0.5)[(case // 2) % 2]
            out = np.empty(6)
            inside = step_kernels.window_match(
                (node_hx, node_hy, *major, hmap.lattice_index, hmap.node_xy_m, *hmap.lattice_origin_m,
                 hmap.params.node_spacing_m), hx, hy, xp, S, widen,
                (pad, res, gate, 1, pad, subcell, kappa, 0.05, 1.0, spread), 1e-4, out,
            )  # fmt: skip
            node = hmap.nearest_node(float(xp[0]), float(xp[1]))
            if node < 0:
                assert math.isnan(out[0]) and not inside
                continue
            gx, gy = gating.gate_half_cells(S, gate_chi2=gate, resolution_m=res, min_cells=1, max_cells=pad)
            gx, gy = min(gx * widen, pad), min(gy * widen, pad)
            off = (xp - hmap.node_xy_m[node]) / res
            r = histograms.node_match(
                node_hx, node_hy, node, hx, hy, pad=pad, center_cells=(round(off[0]), round(off[1])),
                half_cells=(gx, gy), subcell=subcell, kappa=kappa, resolution_m=res, sigma_min_m=0.05,
                sigma_max_m=1.0, spread_max_m=spread,
            )  # fmt: skip
            z = hmap.node_xy_m[node] + r[:, 0] * res
            np.testing.assert_array_equal(out[:2], z)
            assert out[2] == r[0, 1] * r[1, 1] * 1e-4 and out[3] == r[0, 2] * r[1, 2] * 1e-4
            np.testing.assert_array_equal(out[4:], r[:, 3])
            assert inside == gating.inside_gate(z, xp, S, gate_chi2=gate * widen * widen)


def test_global_match_equals_match_all_nodes_and_best_shift() -> None:
    gen = np.random.default_rng(108)
    for case in range(60):
        n, pad = int(gen.integers(4, 30)), int(gen.integers(1, 12))
        nodes = int(gen.integers(1, 200))
        gs = int(gen.integers(0, pad + 1))
        big = case % 4 == 0  # sums past int16: the int32 kernel
        hi = 3000 if big else 40
        node_hx = gen.integers(0, min(hi, 32767), (n + 2 * pad, 3, nodes)).astype(np.int16)
        node_hy = gen.integers(0, min(hi, 32767), (n + 2 * pad, 3, nodes)).astype(np.int16)
        hx = gen.integers(0, hi, (n, 3)).astype(np.int32)
        hy = gen.integers(0, hi, (n, 3)).astype(np.int32)
        node_xy = gen.uniform(-10, 10, (nodes, 2))
        subcell, res, scale2 = bool(case % 3), 0.1, float(gen.uniform(1e-9, 1e-6))
        xy, score = np.empty((nodes, 2)), np.empty(nodes)
        step_kernels.global_match(node_hx, node_hy, hx, hy, pad, gs, subcell, node_xy, res, scale2, xy, score)
        bx, ix = histograms.best_shift(
            histograms.match_all_nodes(node_hx, hx, pad=pad, max_shift=gs), subcell=subcell
        )
        by, iy = histograms.best_shift(
            histograms.match_all_nodes(node_hy, hy, pad=pad, max_shift=gs), subcell=subcell
        )
        np.testing.assert_array_equal(xy, node_xy + np.stack([ix - gs, iy - gs], axis=1) * res)
        np.testing.assert_array_equal(score, np.maximum(bx * by * scale2, 1e-12))


def test_mix_predict_equals_mix_then_predict() -> None:
    gen = np.random.default_rng(109)
    for _ in range(N_CASES):
        h, m = int(gen.integers(1, 30)), int(gen.integers(1, 4))
        x = gen.uniform(-20, 20, (h, m, 2))
        a = gen.normal(0, 0.3, (h, m, 2, 2))
        P = a @ np.swapaxes(a, -1, -2) + 1e-3 * np.eye(2)
        mu = gen.dirichlet(np.ones(m), h)
        trans = imm.transition_matrix(m, float(gen.uniform(0.5, 0.99)))
        u, q = gen.normal(0, 0.3, 2), gen.uniform(0.001, 0.2, m)
        state = imm.ImmState(x, P, mu)
        mixed, want_c = imm.mix(state, trans)
        want = imm.predict(mixed, u, q)
        got, c = imm.mix_predict(state, trans, u, q)
        np.testing.assert_array_equal(c, want_c)
        np.testing.assert_array_equal(got.x, want.x)
        np.testing.assert_array_equal(got.P, want.P)
        np.testing.assert_array_equal(got.mu, want.mu)
        for g, w in zip(got.combined(), imm.combine(want.x, want.P, want.mu), strict=True):
            np.testing.assert_array_equal(g, w)


def test_matching_orientation_takes_the_first_of_equally_near_ties() -> None:
    # flat histograms: every shift ties; a prediction half a sector off is equally near two of them
    for sectors in (36, 72, 360):
        alpha = 2 * math.pi / sectors
        flat = np.ones(sectors)
        for used in (0.0, 0.25, -1.0):
            pred = used + 0.5 * alpha
            want, _ = ovt.matching_orientation(flat, flat, theta_used_rad=used, theta_pred_rad=pred,
                                               max_shift_deg=10.0, tie_tolerance=0.0)  # fmt: skip
            m = int(math.floor(math.radians(10.0) / alpha))
            assert step_kernels.matching_orientation(flat, flat, used, pred, m, 0.0) == want


def test_best_far_node_equals_hypot_mask_and_argmax() -> None:
    gen = np.random.default_rng(110)
    for case in range(N_CASES):
        n = int(gen.integers(1, 300))
        xy = gen.uniform(-10, 10, (n, 2))
        log_l = np.round(gen.normal(0, 2, n), 0 if case % 3 == 0 else 6)  # ties: first of equals
        x, y = (float(v) for v in gen.uniform(-10, 10, 2))
        dist = float(gen.uniform(0.1, 12))
        if case % 4 == 0:  # nodes exactly at the distance
            a = gen.uniform(0, 2 * math.pi, n)
            xy[: n // 2] = np.column_stack([x + dist * np.cos(a), y + dist * np.sin(a)])[: n // 2]
        far = np.hypot(xy[:, 0] - x, xy[:, 1] - y) > dist
        want = int(np.flatnonzero(far)[np.argmax(log_l[far])]) if far.any() else -1
        assert step_kernels.best_far_node(xy, log_l, x, y, dist) == want


def test_search_step_equals_the_step_by_step_hypothesis_loop() -> None:
    gen = np.random.default_rng(111)
    n, pad, res, sigma, sigma_max, kappa, scale2 = 20, 6, 0.1, 0.05, 1.0, 8.0, 1e-4
    for _ in range(8):
        hmap = _small_hybrid_map(gen, n, pad)
        w = np.array([1, 1, 0], dtype=np.int32)
        node_hx = (hmap.hx * w[None, :, None]).astype(np.int16)
        node_hy = (hmap.hy * w[None, :, None]).astype(np.int16)
        length, n_nodes = node_hx.shape[0], node_hx.shape[2]
        major = (np.empty((n_nodes, length, 3), np.int16), np.empty((n_nodes, length, 3), np.int16),
                 np.zeros(n_nodes, np.bool_))  # fmt: skip
        for case in range(25):
            h, m = int(gen.integers(1, 12)), int(gen.integers(1, 3))
            centres = hmap.node_xy_m[gen.integers(0, hmap.n_nodes, h)]
            x = centres[:, None, :] + gen.normal(0, 0.2, (h, m, 2))
            x[0] += 50.0 if case % 5 == 0 else 0.0  # far off the map: no node near
            a = gen.normal(0, 0.1, (h, m, 2, 2))
            P = a @ np.swapaxes(a, -1, -2) + 1e-3 * np.eye(2)
            mu = gen.dirichlet(np.ones(m), h)
            trans = imm.transition_matrix(m, 0.9)
            u, q = gen.normal(0, 0.05, 2), gen.uniform(0.01, 0.1, m)
            R0 = np.eye(2) * sigma**2
            hx = (gen.integers(0, 20, (n, 3)) * w).astype(np.int32)
            hy = (gen.integers(0, 20, (n, 3)) * w).astype(np.int32)
            laplace = bool(case % 2)
            # the step-by-step loop (pipeline's general path while searching globally)
            pred, c = imm.mix_predict(imm.ImmState(x, P, mu), trans, u, q)
            xp, Pp = pred.combined()
            z, valid, R, want_l = np.zeros((h, 2)), np.zeros(h, bool), np.repeat(R0[None], h, 0), np.zeros(h)
            for i in range(h):
                S = Pp[i] + R0
                node = hmap.nearest_node(float(xp[i, 0]), float(xp[i, 1]))
                if node < 0:
                    want_l[i] = kappa * math.log(1e-6)
                    continue
                gx, gy = gating.gate_half_cells(
                    S, gate_chi2=9.0, resolution_m=res, min_cells=1, max_cells=pad
                )
                off = (xp[i] - hmap.node_xy_m[node]) / res
                r = histograms.node_match(
                    node_hx, node_hy, node, hx, hy, pad=pad, center_cells=(round(off[0]), round(off[1])),
                    half_cells=(gx, gy), subcell=True, kappa=kappa, resolution_m=res, sigma_min_m=sigma,
                    sigma_max_m=sigma_max,
                )  # fmt: skip
                zi = hmap.node_xy_m[node] + r[:, 0] * res
                if gating.inside_gate(zi, xp[i], S, gate_chi2=9.0):
                    s_m = r[:, 3] if laplace else np.full(2, sigma)
                    R[i] = R[i] * ((s_m / sigma) ** 2)[None, :]
                    z[i], valid[i] = zi, True
                    want_l[i] = kappa * math.log(max(r[0, 1] * r[1, 1] * scale2, 1e-12))
                else:
                    want_l[i] = kappa * math.log(max(r[0, 2] * r[1, 2] * scale2, 1e-12))
            want = imm.update(pred, c, z, R, valid)
            got = [
                np.empty_like(x),
                np.empty_like(P),
                np.empty_like(mu),
                np.empty((h, 2)),
                np.empty((h, 2, 2)),
            ]
            log_l = np.empty(h)
            ox, oy = hmap.lattice_origin_m
            step_kernels.search_step(
                x, P, mu, trans, u, q, R0,
                (node_hx, node_hy, *major, hmap.lattice_index, hmap.node_xy_m, ox, oy,
                 hmap.params.node_spacing_m), hx, hy,
                (pad, res, 9.0, 1, pad, True, kappa, sigma, sigma_max, 0.0), laplace, scale2, *got, log_l,
            )  # fmt: skip
            np.testing.assert_array_equal(log_l, want_l)
            for g, wv in zip(got, [want.x, want.P, want.mu, *want.combined()], strict=True):
                np.testing.assert_array_equal(g, wv)


def test_belief_kernels_equal_the_numpy_formulation() -> None:
    gen = np.random.default_rng(112)
    for case in range(N_CASES):
        lh, lw = int(gen.integers(1, 40)), int(gen.integers(1, 40))
        img = np.where(gen.random((lh, lw)) < 0.5, 0.0, gen.random((lh, lw)))
        h = int(gen.integers(0, 8))
        ox, oy, sp = float(gen.uniform(-5, 5)), float(gen.uniform(-5, 5)), float(gen.choice([0.25, 0.5]))
        # positions inside, outside (clamped) and exactly half-way between lattice points
        xy = np.column_stack([ox + gen.uniform(-2, lw * sp + 2, h), oy + gen.uniform(-2, lh * sp + 2, h)])
        if case % 4 == 0 and h:
            xy[0] = (ox + 1.5 * sp, oy + 0.5 * sp)
        mass = gen.dirichlet(np.ones(h)) if h else np.zeros(0)
        want = img.copy()
        ci = np.clip(np.round((xy[:, 0] - ox) / sp).astype(np.int64), 0, lw - 1)
        ri = np.clip(np.round((xy[:, 1] - oy) / sp).astype(np.int64), 0, lh - 1)
        np.add.at(want, (ri, ci), mass)
        got = img.copy()
        step_kernels.belief_add_hypotheses(got, xy, mass, ox, oy, sp)
        np.testing.assert_array_equal(got, want)
        tot = float(want.sum()) if case % 7 else 0.0
        q = np.empty((lh, lw), dtype=np.int8)
        step_kernels.belief_quantize(want, tot, q)
        scaled = want / tot if tot > 0 else want
        np.testing.assert_array_equal(q, np.clip(np.round(scaled * 100.0), 0, 100).astype(np.int8))
