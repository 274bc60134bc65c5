"""Every numba kernel of the localizer against its plain-Python twin (tests/naive_loc.py), random inputs."""

from __future__ import annotations

import math

import naive_loc
import numpy as np
import pytest

from histloc_cli.localize import histograms, hybrid_map, hypotheses, imm, local_grid, ovt

N_CASES = 300


def test_accumulate_cones_matches_naive() -> None:
    gen = np.random.default_rng(1)
    for _ in range(N_CASES):
        n = int(gen.choice([8, 12, 20]))
        res = float(gen.choice([0.1, 0.2]))
        k = int(gen.integers(1, 5))
        sx = gen.uniform(-0.5, 0.5, k)
        sy = gen.uniform(-0.5, 0.5, k)
        yaw = gen.uniform(-math.pi, math.pi, k)
        rng = gen.uniform(-0.2, n * res, k)
        half = gen.uniform(0.002, 0.5, k)
        arc = gen.random(k) < 0.8
        out = np.zeros((n, n))
        local_grid._accumulate_cones(sx, sy, yaw, rng, half, arc, n, res, 0.05, 1.0, 0.4, out)
        want = naive_loc.accumulate_cones(sx, sy, yaw, rng, half, arc, n, res, 0.05, 1.0, 0.4)
        np.testing.assert_allclose(out, want, atol=1e-12)


def test_classify_matches_naive() -> None:
    gen = np.random.default_rng(2)
    for _ in range(N_CASES):
        lo = gen.normal(0, 1, (7, 9))
        states = np.empty(lo.shape, dtype=np.int8)
        local_grid._classify(lo, 0.5, 0.3, states)
        np.testing.assert_array_equal(states, naive_loc.classify(lo, 0.5, 0.3))


def _random_states(gen: np.random.Generator, h: int, w: int) -> np.ndarray:
    return gen.choice(np.array([100, 0, -1], dtype=np.int8), size=(h, w), p=[0.2, 0.5, 0.3])


def test_xy_histograms_match_naive() -> None:
    gen = np.random.default_rng(3)
    for _ in range(N_CASES):
        st = _random_states(gen, int(gen.integers(1, 30)), int(gen.integers(1, 30)))
        hx, hy = histograms.xy_histograms(st)
        nx, ny = naive_loc.xy_histograms(st)
        np.testing.assert_array_equal(hx, nx)
        np.testing.assert_array_equal(hy, ny)
        assert hx.sum() == st.size and hy.sum() == st.size


@pytest.mark.parametrize("parallel", [False, True])
def test_match_all_nodes_matches_naive(parallel: bool) -> None:
    gen = np.random.default_rng(4)
    for _ in range(N_CASES // 3):
        n = int(gen.integers(2, 12))
        pad = int(gen.integers(0, 5))
        max_shift = int(gen.integers(0, pad + 1))
        nodes = int(gen.integers(1, 9))
        node_h = gen.integers(0, n + 1, (n + 2 * pad, 3, nodes)).astype(np.int16)
        cur = gen.integers(0, n + 1, (n, 3)).astype(np.int32)
        got = histograms.match_all_nodes(node_h, cur, pad=pad, max_shift=max_shift, parallel=parallel)
        np.testing.assert_array_equal(got, naive_loc.match_all(node_h, cur, pad, max_shift))


def test_match_all_nodes_int16_and_int32_sums_match_naive() -> None:
    """Current histograms summing to either side of INT16_MAX: the int16 kernel (sum <= INT16_MAX) and
    the int32 one (above) both equal the naive eq. 1, exactly (integer sums)."""
    gen = np.random.default_rng(14)
    n_int16 = 0
    for _ in range(N_CASES // 3):
        n = int(gen.integers(20, 40))
        pad = int(gen.integers(0, 4))
        max_shift = int(gen.integers(0, pad + 1))
        nodes = int(gen.integers(1, 20))
        top = int(gen.integers(1, 1200))
        node_h = gen.integers(0, top + 1, (n + 2 * pad, 3, nodes)).astype(np.int16)
        cur = gen.integers(0, top + 1, (n, 3)).astype(np.int32)
        n_int16 += int(cur.sum()) <= histograms.INT16_MAX
        got = histograms.match_all_nodes(node_h, cur, pad=pad, max_shift=max_shift)
        np.testing.assert_array_equal(got, naive_loc.match_all(node_h, cur, pad, max_shift))
    assert 10 < n_int16 < N_CASES // 3 - 10  # both kernels ran on many cases


def test_match_window_matches_naive() -> None:
    gen = np.random.default_rng(5)
    for _ in range(N_CASES):
        n = int(gen.integers(2, 12))
        pad = int(gen.integers(1, 6))
        nodes = int(gen.integers(1, 5))
        node_h = gen.integers(0, n + 1, (n + 2 * pad, 3, nodes)).astype(np.int16)
        cur = gen.integers(0, n + 1, (n, 3)).astype(np.int32)
        lo = int(gen.integers(-pad, pad + 1))
        hi = int(gen.integers(lo, pad + 1))
        node = int(gen.integers(0, nodes))
        got = histograms.match_window(node_h, node, cur, pad=pad, s_lo=lo, s_hi=hi)
        want = [naive_loc.match_score(node_h, node, cur, pad, s) for s in range(lo, hi + 1)]
        np.testing.assert_array_equal(got, want)


def test_visible_window_matches_naive() -> None:
    """DDA traversal vs 1/64-cell ray marching: they may differ where a ray passes within 1/64 cell of a
    cell corner; tolerance: at most 0.5 % of all cells over all cases."""
    gen = np.random.default_rng(6)
    mismatched = 0
    total = 0
    for case in range(N_CASES // 3):
        h, w = int(gen.integers(5, 25)), int(gen.integers(5, 25))
        occ = gen.choice(np.array([100, 0, -1], dtype=np.int8), size=(h, w), p=[0.1, 0.85, 0.05])
        px = float(gen.uniform(0.1, w - 0.1))
        py = float(gen.uniform(0.1, h - 0.1))
        window = int(gen.integers(4, 20))
        through = case % 2 == 0
        st = np.empty((window, window), dtype=np.int8)
        hybrid_map._visible_window(occ, px, py, window, 64, 8.0, through, st)
        want = naive_loc.visible_window(occ, px, py, window, 64, 8.0, through)
        mismatched += int((st != want).sum())
        total += st.size
    assert mismatched <= 0.005 * total, (mismatched, total)


def test_visible_window_marks_what_lies_beyond_map_unknown_cells() -> None:
    """A corridor (free) with a room the map does not know behind a door: the rays that pass the door
    mark the room's cells -2 and stop at its (known) far wall; nothing beyond that wall is reached. A
    single unknown cell in the corridor is -2 and the rays go on past it."""
    occ = np.zeros((20, 20), dtype=np.int8)
    occ[:, 13] = 100  # wall at column 13, door at rows 9-10
    occ[9:11, 13] = 0
    occ[:, 14:18] = -1  # the room behind the door: unknown to the map
    occ[:, 18] = 100  # its far wall, known; column 19 free beyond it
    occ[3, 6] = -1  # a speckle of unknown in the corridor
    st = np.empty((20, 20), dtype=np.int8)
    # centred on (10, 10): window cell (r, c) is map cell (r, c)
    hybrid_map._visible_window(occ, 10.0, 10.0, 20, 720, 30.0, True, st)
    assert st[10, 5] == 0 and st[2, 13] == 100 and st[10, 13] == 0  # seen directly
    assert (st[9:11, 14:18] == -2).all()  # the room, straight through the door
    assert (st[9:11, 18] == 100).all()  # its far wall, known: seen through the unknown room
    assert (st[:, 19] == -1).all()  # nothing beyond that wall
    assert st[3, 6] == -2 and st[2, 5] == 0  # the speckle, and the free cell the rays reach past it
    assert (st[:, :14] == -2).sum() == 1
    hybrid_map._visible_window(occ, 10.0, 10.0, 20, 720, 30.0, False, st)  # the paper's: unknown stops
    assert not (st == -2).any() and (st[:, 14:] == -1).all() and st[10, 13] == 0


def test_window_histograms_match_naive() -> None:
    """``_window_histograms`` against a per-cell count, on random visibility windows of all four states
    and random credits (0, 1 and between)."""
    gen = np.random.default_rng(61)
    for case in range(N_CASES):
        n = int(gen.integers(1, 12))
        pad = int(gen.integers(0, 6))
        window = n + 2 * pad
        states = gen.choice(np.array([100, 0, -1, -2], dtype=np.int8), size=(window, window))
        credit_o = float([0.0, 1.0, gen.uniform(0.0, 1.0)][case % 3])
        credit_e = float([0.0, 1.0, gen.uniform(0.0, 1.0)][(case // 3) % 3])
        hx = np.zeros((window, 3, 2), dtype=np.int16)
        hy = np.zeros((window, 3, 2), dtype=np.int16)
        hybrid_map._window_histograms(states, n, pad, 1, credit_o, credit_e, hx, hy)
        want_x, want_y = naive_loc.window_histograms(states, n, pad, credit_o, credit_e)
        np.testing.assert_array_equal(hx[:, :, 1], want_x)
        np.testing.assert_array_equal(hy[:, :, 1], want_y)
        assert not hx[:, :, 0].any() and not hy[:, :, 0].any()  # only node 1's slice is written


@pytest.mark.parametrize("footprint", [False, True])
def test_ovt_polar_matches_naive(footprint: bool) -> None:
    gen = np.random.default_rng(7)
    for _ in range(N_CASES):
        n = int(gen.choice([4, 10, 20]))
        st = _random_states(gen, n, n)
        got, count = ovt.ovt_polar_histogram(st, resolution_m=0.1, sectors=360, footprint=footprint)
        if not footprint:
            np.testing.assert_allclose(got, naive_loc.ovt_polar(st, 0.1, 360), atol=1e-12)
        assert count == int((st == 100).sum())
        assert (got >= 0).all()


def test_chi2_matches_naive() -> None:
    gen = np.random.default_rng(8)
    for _ in range(N_CASES):
        s = int(gen.integers(8, 72))
        a = np.where(gen.random(s) < 0.5, 0.0, gen.uniform(0, 3, s))
        b = np.where(gen.random(s) < 0.5, 0.0, gen.uniform(0, 3, s))
        shifts = np.arange(-5, 6)
        got = ovt.chi2_shifts(a, b, shifts)
        want = [naive_loc.chi2(a, b, int(sh) % s) for sh in shifts]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_best_shift_matches_naive() -> None:
    gen = np.random.default_rng(11)
    for case in range(N_CASES):
        n_s = int(gen.integers(1, 12))
        n = int(gen.integers(1, 30))
        # small integer range: many ties, which must go to the first maximum like np.argmax
        scores = gen.integers(0, 6 if case % 2 else 1000, (n_s, n)).astype(np.int32)
        for subcell in (False, True):
            best, pos = histograms.best_shift(scores, subcell=subcell)
            want_b, want_p = naive_loc.best_shift(scores, subcell)
            np.testing.assert_array_equal(best, want_b)
            np.testing.assert_allclose(pos, want_p, atol=1e-12)


def test_select_candidates_matches_naive() -> None:
    gen = np.random.default_rng(12)
    for case in range(N_CASES):
        n = int(gen.integers(1, 200))
        xy = gen.uniform(0, 10, (n, 2))
        score = np.round(gen.normal(0, 1, n), 1 if case % 2 else 6)  # rounding makes ties
        score[gen.random(n) < 0.1] = -np.inf
        count = int(gen.integers(0, 25))
        sep = float(gen.uniform(0, 3))
        got = hypotheses.select_candidates(xy, score, count=count, separation_m=sep)
        want = naive_loc.select_candidates(xy, score, count, sep)
        assert got.tolist() == want
        # the rounds over the `top` best scores first, then (used up) over everything: same choices
        out = np.empty(count, dtype=np.int64)
        top = int(gen.integers(1, 12))
        k = hypotheses._select_candidates(xy, score, count, sep, out, top)
        assert out[:k].tolist() == want


def test_merge_matches_naive() -> None:
    gen = np.random.default_rng(13)
    for _ in range(N_CASES):
        h = int(gen.integers(1, 40))
        xy = gen.uniform(0, 3, (h, 2))
        log_p = gen.normal(-3, 2, h)
        dist = float(gen.uniform(0.05, 1.5))
        order = np.argsort(-log_p, kind="stable").astype(np.int64)
        out_lp = log_p.copy()
        kept = np.empty(h, dtype=np.int64)
        k = hypotheses._merge(xy, order, dist, out_lp, kept)
        want_kept, want_lp = naive_loc.merge(xy, log_p, dist)
        assert kept[:k].tolist() == want_kept
        np.testing.assert_allclose(out_lp[kept[:k]], np.asarray(want_lp)[want_kept], rtol=1e-12, atol=1e-12)


def _random_imm(gen: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    h = int(gen.integers(1, 30))
    m = int(gen.integers(1, 4))
    x = gen.uniform(-20, 20, (h, m, 2))
    a = gen.normal(0, 0.3, (h, m, 2, 2))
    P = a @ np.swapaxes(a, -1, -2) + 1e-3 * np.eye(2)  # symmetric positive definite
    mu = gen.dirichlet(np.ones(m), h)
    trans = imm.transition_matrix(m, float(gen.uniform(0.5, 0.99)))
    return x, P, mu, trans


def test_imm_mix_matches_naive() -> None:
    gen = np.random.default_rng(21)
    for _ in range(N_CASES):
        x, P, mu, trans = _random_imm(gen)
        mixed, c = imm.mix(imm.ImmState(x, P, mu), trans)
        wx, wP, wc = naive_loc.imm_mix(x, P, mu, trans)
        np.testing.assert_allclose(c, wc, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(mixed.x, wx, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(mixed.P, wP, rtol=1e-10, atol=1e-12)


def test_imm_update_matches_naive() -> None:
    gen = np.random.default_rng(22)
    for _ in range(N_CASES):
        x, P, mu, _trans = _random_imm(gen)
        h = x.shape[0]
        z = x[:, 0, :] + gen.normal(0, 0.5, (h, 2))
        b = gen.normal(0, 0.2, (h, 2, 2))
        R = b @ np.swapaxes(b, -1, -2) + 1e-3 * np.eye(2)
        valid = gen.random(h) < 0.8
        out = imm.update(imm.ImmState(x, P, mu), mu, z, R, valid)
        wx, wP, wmu = naive_loc.imm_update(x, P, mu, z, R, valid)
        np.testing.assert_allclose(out.x, wx, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(out.P, wP, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(out.mu, wmu, rtol=1e-8, atol=1e-12)


def test_imm_combine_matches_naive() -> None:
    gen = np.random.default_rng(23)
    for _ in range(N_CASES):
        x, P, mu, _trans = _random_imm(gen)
        xc, Pc = imm.combine(x, P, mu)
        wx, wP = naive_loc.imm_combine(x, P, mu)
        np.testing.assert_allclose(xc, wx, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(Pc, wP, rtol=1e-10, atol=1e-12)


def test_node_match_matches_naive() -> None:
    gen = np.random.default_rng(24)
    for case in range(N_CASES):
        n = int(gen.integers(4, 24))
        pad = int(gen.integers(1, 10))
        nodes = int(gen.integers(1, 5))
        hi_count = 4 if case % 2 else 40  # few distinct counts: many ties and flat peaks
        node_hx = gen.integers(0, hi_count, (n + 2 * pad, 3, nodes)).astype(np.int16)
        node_hy = gen.integers(0, hi_count, (n + 2 * pad, 3, nodes)).astype(np.int16)
        hx = gen.integers(0, hi_count, (n, 3)).astype(np.int32)
        hy = gen.integers(0, hi_count, (n, 3)).astype(np.int32)
        node = int(gen.integers(0, nodes))
        center = (int(gen.integers(-pad - 3, pad + 4)), int(gen.integers(-pad - 3, pad + 4)))
        half = (int(gen.integers(0, pad + 2)), int(gen.integers(0, pad + 2)))
        kappa = float(gen.uniform(0.5, 10))
        subcell = bool(case % 3)
        spread = (0.0, 0.4, 2.0)[(case // 2) % 3]  # imm.spread_sigma_max_m off, below and above sigma_max_m
        got = histograms.node_match(
            node_hx, node_hy, node, hx, hy, pad=pad, center_cells=center, half_cells=half,
            subcell=subcell, kappa=kappa, resolution_m=0.1, sigma_min_m=0.08, sigma_max_m=1.0,
            spread_max_m=spread,
        )  # fmt: skip
        want = naive_loc.node_match(
            node_hx, node_hy, node, hx, hy, pad, center, half, subcell, kappa, 0.1, 0.08, 1.0, spread
        )
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_mean_threshold_matches_naive() -> None:
    gen = np.random.default_rng(25)
    for case in range(N_CASES):
        s = int(gen.integers(1, 400))
        polar = np.where(gen.random(s) < 0.6, 0.0, gen.uniform(0.05, 4.0, s))
        if case % 5 == 0:
            polar[:] = np.round(polar, 1)  # equal lengths: values equal to the mean stay
        got = ovt.mean_threshold(polar)
        want = naive_loc.mean_threshold(polar)
        # means differ by summation order only (<= 1e-15 relative); a sector within that of the mean may flip
        m = polar[polar > 0].mean() if (polar > 0).any() else 0.0
        near = np.abs(polar - m) <= 1e-12 * max(m, 1.0)
        np.testing.assert_array_equal(got[~near], want[~near])
