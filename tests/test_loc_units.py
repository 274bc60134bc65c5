"""Unit behaviour of the localizer's parts: OVT orientation, IMM, hypotheses, gating, local grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from histloc_cli.localize import imm
from histloc_cli.localize.gating import FeasibilityMonitor, FitReference, gate_half_cells, inside_gate
from histloc_cli.localize.histograms import best_shift, match_window, xy_histograms
from histloc_cli.localize.hybrid_map import resample_occupancy
from histloc_cli.localize.hypotheses import HypothesisSet, merge_same_headings, select_candidates
from histloc_cli.localize.local_grid import build_local_grid, place_readings
from histloc_cli.localize.ovt import (
    matching_orientation,
    mean_threshold,
    orientation_update,
    ovt_polar_histogram,
)
from histloc_cli.maps import GridMap


def _room_states(n: int, rot_rad: float) -> np.ndarray:
    """A robot-centred grid of an L-shaped set of walls, rotated by rot_rad about the robot."""
    st = np.full((n, n), -1, dtype=np.int8)
    half = n // 2
    for r in range(n):
        for c in range(n):
            x = (c - half + 0.5) * 0.1
            y = (r - half + 0.5) * 0.1
            ca, sa = math.cos(-rot_rad), math.sin(-rot_rad)
            xr, yr = ca * x - sa * y, sa * x + ca * y
            if abs(xr - 1.6) < 0.06 and -1.0 < yr < 2.5 or abs(yr + 1.1) < 0.06 and -2.0 < xr < 1.6:
                st[r, c] = 100
            elif abs(xr - 2.5) < 0.06 and yr > -0.5:
                st[r, c] = 100
    return st


def test_orientation_recovers_a_known_rotation() -> None:
    ref, _ = ovt_polar_histogram(_room_states(60, 0.0), resolution_m=0.1, sectors=360)
    for err_deg in (-6.0, -3.0, 2.0, 5.0):
        cur, _ = ovt_polar_histogram(_room_states(60, math.radians(err_deg)), resolution_m=0.1, sectors=360)
        used = 1.0 + math.radians(err_deg)  # the grid was built with a heading too large by err
        theta_m, _ = matching_orientation(
            cur, ref, theta_used_rad=used, theta_pred_rad=used, max_shift_deg=10, tie_tolerance=1e-9
        )
        assert abs(math.degrees(theta_m - 1.0)) <= 1.5


def test_ties_go_to_the_predicted_heading() -> None:
    flat = np.ones(360)
    theta_m, chi = matching_orientation(
        flat,
        flat,
        theta_used_rad=0.3,
        theta_pred_rad=0.3 + math.radians(4),
        max_shift_deg=10,
        tie_tolerance=1e-9,
    )
    assert chi == 0.0 and abs(math.degrees(theta_m - 0.3) - 4.0) < 1e-6


def test_eq8_blends_on_the_circle() -> None:
    assert abs(orientation_update(0.0, 1.0, 0.25) - 0.25) < 1e-12
    out = orientation_update(math.pi - 0.1, -math.pi + 0.1, 0.5)  # across the +-pi seam
    assert abs(abs(out) - math.pi) < 1e-9


def test_mean_threshold_removes_short_vectors() -> None:
    p = np.array([0.0, 1.0, 2.0, 3.0, 0.0])
    np.testing.assert_array_equal(mean_threshold(p), [0.0, 0.0, 2.0, 3.0, 0.0])


def test_local_grid_cone_states() -> None:
    st = build_local_grid(
        sensor_x_m=np.array([0.0]),
        sensor_y_m=np.array([0.0]),
        sensor_yaw_rad=np.array([0.0]),
        range_m=np.array([2.0]),
        half_angle_rad=np.array([math.radians(15)]),
        occupied_arc=np.array([True]),
        size_cells=60,
        resolution_m=0.1,
        arc_thickness_m=0.1,
        logodds_occupied=1.0,
        logodds_free=0.4,
        occupied_threshold=0.5,
        free_threshold=0.3,
    )
    assert st[30, 30 + 10] == 0  # 1 m ahead: empty
    assert st[30, 30 + 19] == 100  # on the arc (cell centre 1.95 m)
    assert st[30, 30 + 25] == -1  # behind the echo: unknown
    assert st[30, 29 - 5] == -1  # behind the sensor
    assert st[30 + 4, 30 + 19] == 100  # the arc spans the cone (15 deg at 2 m ~ 0.5 m)


def test_place_readings_uses_the_odometry_delta() -> None:
    # a reading taken 1 m behind the current pose, pointing along odom x; heading in map = 90 deg
    x, y, yaw = place_readings(
        reading_sensor_odom=np.array([[0.0, 0.0, 0.0]]),
        robot_odom=np.array([1.0, 0.0, 0.0]),
        heading_rad=math.pi / 2,
    )
    assert abs(x[0]) < 1e-12 and abs(y[0] + 1.0) < 1e-12 and abs(yaw[0] - math.pi / 2) < 1e-12


def test_best_shift_subcell_and_window() -> None:
    scores = np.array([1.0, 3.0, 5.0, 4.0, 0.0])
    best, pos = best_shift(scores, subcell=True)
    assert best[0] == 5.0 and 2.0 < pos[0] < 2.5
    st = np.zeros((4, 4), dtype=np.int8)
    hx, _ = xy_histograms(st)
    node = np.zeros((8, 3, 1), dtype=np.int16)
    node[:, 1, 0] = 4
    assert list(match_window(node, 0, hx, pad=2, s_lo=-2, s_hi=2)) == [16] * 5


def test_imm_mode_probabilities_follow_the_data() -> None:
    trans = imm.transition_matrix(2, 0.95)
    st = imm.ImmState.new(np.zeros((1, 2)), sigma_m=0.05, n_models=2)
    q = np.array([0.01, 0.3])
    for _ in range(5):  # measurements agree with odometry: the low-noise model wins
        mixed, c = imm.mix(st, trans)
        pred = imm.predict(mixed, np.array([0.1, 0.0]), q)
        z = pred.combined()[0]
        st = imm.update(pred, c, z, np.repeat(np.eye(2)[None] * 0.01**2, 1, 0), np.array([True]))
    assert st.mu[0, 0] > 0.6
    mixed, c = imm.mix(st, trans)
    pred = imm.predict(mixed, np.array([0.1, 0.0]), q)
    z = pred.combined()[0] + np.array([0.4, 0.0])  # a slip: the high-noise model takes over
    st = imm.update(pred, c, z, np.eye(2)[None] * 0.01**2, np.array([True]))
    assert st.mu[0, 1] > 0.9
    x, P = st.combined()
    assert x[0, 0] > pred.combined()[0][0, 0] + 0.2 and np.all(np.linalg.eigvalsh(P[0]) > 0)


def test_hypotheses_prune_merge_and_candidates() -> None:
    hs = HypothesisSet(2)
    hs.add(
        np.array([[0.0, 0.0], [0.1, 0.0], [5.0, 0.0], [9.0, 9.0]]),
        np.log([0.5, 0.2, 0.29, 0.01]),
        sigma_m=0.1,
    )
    hs.normalize()
    hs.merge(0.4)
    assert len(hs) == 3 and abs(hs.p.max() - 0.7) < 1e-9
    hs.prune(gamma_factor=0.1, max_count=10)  # gamma = 0.1 / 3: the 0.01 one goes
    assert len(hs) == 2 and abs(hs.p.sum() - 1.0) < 1e-12
    xy = np.array([[0.0, 0.0], [0.2, 0.0], [3.0, 0.0], [3.1, 0.0]])
    sel = select_candidates(xy, np.array([1.0, 0.9, 0.8, 0.95]), count=3, separation_m=1.0)
    assert list(sel) == [0, 3]


def test_gating() -> None:
    S = np.diag([0.04, 0.01])
    assert gate_half_cells(S, gate_chi2=9.0, resolution_m=0.1, min_cells=1, max_cells=50) == (6, 3)
    assert inside_gate(np.array([0.5, 0.0]), np.zeros(2), S, gate_chi2=9.0)
    assert not inside_gate(np.array([0.0, 0.5]), np.zeros(2), S, gate_chi2=9.0)
    mon = FeasibilityMonitor(ratio=0.8, length=10, fail_updates=2)
    for _ in range(5):
        mon.record(0.5, True)
    assert mon.feasible(0.45) and not mon.feasible(0.3)
    assert not mon.record(0.3, False) and mon.record(0.3, False)


def test_misses_count_only_beyond_the_travel_after_a_feasible_update() -> None:
    """gating.fail_travel_m: a miss within that much odometry travel of the last feasible update does not
    count toward fail_updates (standing, turning on the spot, creeping); a feasible update starts the
    travel again; with 0 every miss counts."""
    mon = FeasibilityMonitor(ratio=0.8, length=10, fail_updates=3, fail_travel_m=0.5)
    for _ in range(5):
        mon.moved(0.2)
        assert not mon.record(0.5, True) and mon.travel_m == 0.0
    for _ in range(20):  # standing: the misses do not count
        mon.moved(0.0)
        assert not mon.record(0.1, False)
    assert mon.fails == 0 and mon.still
    mon.moved(0.3)
    assert not mon.record(0.1, False) and mon.fails == 0  # 0.3 m: still within the travel
    for i in range(3):  # beyond 0.5 m every miss counts: three in a row fail the track
        mon.moved(0.3)
        assert mon.record(0.1, False) == (i == 2)
    assert mon.fails == 3 and not mon.still
    mon.moved(0.3)
    assert not mon.record(0.5, True) and mon.fails == 0 and mon.travel_m == 0.0
    plain = FeasibilityMonitor(ratio=0.8, length=10, fail_updates=3)
    plain.record(0.5, True)
    assert [plain.record(0.1, False) for _ in range(3)] == [False, False, True]  # moved or not


def test_fit_reference_is_the_median_of_the_last_scores() -> None:
    ref = FitReference(length=5)
    assert ref.count == 0 and math.isnan(ref.median())
    for s in (0.9, 0.1, 0.5):
        ref.add(s)
    assert ref.count == 3 and ref.median() == 0.5
    for s in (0.2, 0.3, 0.25, 0.4, 0.35):  # the first three fall out of the window of 5
        ref.add(s)
    assert ref.count == 5 and ref.median() == pytest.approx(0.3)
    # the running sorted window against numpy's median of the last scores, ties and all
    rng = np.random.default_rng(7)
    for length in (1, 2, 7, 50):
        ref, seen = FitReference(length=length), []
        for x in np.round(rng.random(400), 2):  # rounded: many ties
            ref.add(float(x))
            seen.append(float(x))
            assert ref.median() == float(np.median(seen[-length:]))


def test_heading_hypotheses_at_the_same_heading_are_merged() -> None:
    """Two heading hypotheses that came to the same heading split its probability; merged, the more
    probable one stays with both weights; the others are untouched and keep their order."""
    deg = np.radians
    h = deg(np.array([1.7, 91.7, 2.2, -179.6, 179.9]))
    w = np.log(np.array([0.2, 0.1, 0.3, 0.15, 0.25]))
    idx, lw = merge_same_headings(h, w, deg(1.0))
    np.testing.assert_array_equal(idx, [1, 2, 4])  # 2.2 absorbs 1.7; 179.9 absorbs -179.6 across +-180
    np.testing.assert_allclose(np.exp(lw), [0.1, 0.5, 0.4])
    idx, lw = merge_same_headings(h, w, deg(0.1))  # nothing that close: all kept as they were
    np.testing.assert_array_equal(idx, np.arange(5))
    np.testing.assert_array_equal(lw, w)
    # against a plain greedy twin on random sets: the total probability is kept, the kept ones are apart
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 9))
        h = rng.uniform(-math.pi, math.pi, n)
        h[rng.random(n) < 0.4] = h[0] + rng.normal(0, deg(0.5))
        w = rng.normal(0, 2, n)
        idx, lw = merge_same_headings(h, w, deg(1.0))
        assert np.exp(lw).sum() == pytest.approx(np.exp(w).sum())
        assert np.all(np.diff(idx) > 0) and idx.size >= 1
        assert int(np.argmax(w)) in idx  # the most probable always stays
        for a in range(idx.size):
            for b in range(a + 1, idx.size):
                assert abs(math.remainder(h[idx[a]] - h[idx[b]], 2 * math.pi)) > deg(1.0)


def test_resample_pools_occupied_first() -> None:
    occ = np.zeros((4, 4), dtype=np.int8)
    occ[0, 0] = 100
    occ[3, 3] = -1
    out, _, _ = resample_occupancy(GridMap(occ, 0.05, 0.0, 0.0), 0.1)
    np.testing.assert_array_equal(out, [[100, 0], [0, -1]])
