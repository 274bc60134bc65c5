"""Truth from a corrected log (histloc_cli.recorded.truth) and the pseudo-sonar ring
(histloc_cli.recorded.sonar_from_laser)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from histloc_cli.recorded import sonar_from_laser as sfl
from histloc_cli.recorded import truth as T


def _scans(n: int, beams: int = 30, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.round(rng.uniform(0.5, 8.0, size=(n, beams)), 2).astype(np.float32)


def test_pair_by_content_despite_coarse_shifted_stamps() -> None:
    raw = _scans(200)
    raw_t = 976_052_857_000_000_000 + np.arange(200, dtype=np.int64) * 200_000_000
    keep = np.arange(3, 200, 7)
    # corrected: a subset, ranges printed with fewer digits ("1" for "1.00"), stamps relative and coarse
    cor = np.round(raw[keep].astype(np.float64), 2)
    cor_t = ((raw_t[keep] - raw_t[0]) // 10_000_000) * 10_000_000  # 10 ms resolution, counted from start
    p = T.pair_scans(raw, raw_t, cor, cor_t)
    assert p.raw_index.tolist() == keep.tolist()
    assert p.by_content == keep.size and p.by_time == 0
    assert abs(p.clock_offset_ns - int(raw_t[0])) < 10_000_000


def test_equal_scans_take_the_nearest_stamp_and_unmatched_fall_back_to_time() -> None:
    raw = _scans(50, seed=1)
    raw[20] = raw[10]  # the robot stood still: two raw scans with the same ranges
    raw_t = np.arange(50, dtype=np.int64) * 100_000_000
    cor = raw[[5, 20, 30]].copy()
    cor[2, 0] += 0.5  # range values differ (e.g. a filtered beam): only the stamp can pair it
    cor_t = raw_t[[5, 20, 30]] + 3_000_000
    p = T.pair_scans(raw, raw_t, cor, cor_t, tolerance_s=0.01)
    assert p.raw_index.tolist() == [5, 20, 30]
    assert p.by_time == 1
    # a shift of all corrected stamps is the clocks' offset (measured on the content pairs) ...
    p2 = T.pair_scans(raw, raw_t, cor, cor_t + 50_000_000, tolerance_s=0.01)
    assert p2.raw_index.tolist() == [5, 20, 30]
    # ... but one stamp off by more than the tolerance: no pair
    late = cor_t.copy()
    late[2] += 50_000_000
    assert T.pair_scans(raw, raw_t, cor, late, tolerance_s=0.01).raw_index[2] == -1


def test_carry_truth_is_exact_with_rigid_odometry() -> None:
    """Odometry that is the truth moved rigidly: the carried truth equals the truth everywhere."""
    n = 120
    t = np.arange(n, dtype=np.int64) * 100_000_000
    s = np.linspace(0, 1, n)
    gt = np.column_stack([3 * np.cos(4 * s), 2 * np.sin(4 * s), T.wrap(4 * s + 1.0)])
    offset = np.array([10.0, -5.0, 0.7])
    odo = T.compose(np.broadcast_to(offset, gt.shape), gt)
    paired = np.arange(0, n, 15)
    ts, pose = T.carry_truth(t, odo, paired, gt[paired])
    assert ts[0] == t[paired[0]] and ts[-1] == t[paired[-1]]
    k = np.searchsorted(t, ts)
    np.testing.assert_allclose(pose[:, :2], gt[k, :2], atol=1e-9)
    np.testing.assert_allclose(T.wrap(pose[:, 2] - gt[k, 2]), 0, atol=1e-9)


def test_carry_truth_blends_drift_and_hits_paired_poses() -> None:
    n = 41
    t = np.arange(n, dtype=np.int64) * 100_000_000
    odo = np.column_stack([np.linspace(0, 4, n), np.zeros(n), np.zeros(n)])  # straight 4 m
    paired = np.array([0, 40])
    truth = np.array([[0.0, 0.0, 0.0], [4.4, 0.0, 0.0]])  # the wheels under-count by 10 %
    _ts, pose = T.carry_truth(t, odo, paired, truth)
    np.testing.assert_allclose(pose[[0, -1]], truth, atol=1e-12)
    # halfway: forward estimate 2.0, backward 2.4, blended 2.2
    assert pose[20, 0] == pytest.approx(2.2)


def test_corrected_pose_is_read_as_the_laser_pose() -> None:
    mount = (-0.04, 0.0, 0.0)
    lp = np.array([[1.0, 2.0, math.pi / 2]])
    base = T.corrected_base_poses(lp, lp, mount)
    # laser 4 cm behind the robot centre, robot facing +y: the centre is 4 cm further along +y
    np.testing.assert_allclose(base, [[1.0, 2.04, math.pi / 2]], atol=1e-12)
    # a log that writes a different robot pose: that one is used
    rp = np.array([[5.0, 5.0, 0.0]])
    np.testing.assert_allclose(T.corrected_base_poses(lp, rp, mount), rp)


# ------------------------------------------------------------------------------------------- sonar


def test_pioneer_ring_matches_design() -> None:
    m = sfl.pioneer_mounts()
    assert m.shape == (16, 3)
    np.testing.assert_allclose(m[0], [0.069, 0.136, math.radians(90)])
    np.testing.assert_allclose(m[7], [0.069, -0.136, math.radians(-90)])
    np.testing.assert_allclose(m[11], [-0.255, -0.027, math.radians(-170)])


def test_coverage_180_and_360_degree_lasers() -> None:
    m = sfl.pioneer_mounts()
    front = sfl.covered_sonars(
        m, laser_mount=(0, 0, 0), angle_min_rad=-math.pi / 2, angle_max_rad=math.radians(89)
    )
    assert front.tolist() == list(range(8))
    full = sfl.covered_sonars(
        m, laser_mount=(0, 0, 0), angle_min_rad=-math.pi, angle_max_rad=math.pi - math.radians(1)
    )
    assert full.tolist() == list(range(16))


def test_pseudo_sonar_reads_the_nearest_return_in_its_cone() -> None:
    """A wall across the front at x = 2 m, seen by a 1 deg laser at the robot centre."""
    beams = np.radians(np.arange(-90, 90, 1.0))
    with np.errstate(divide="ignore"):
        r = np.where(np.cos(beams) > 1e-6, 2.0 / np.cos(beams), 80.0)
    r = np.minimum(r, 80.0)
    m = sfl.pioneer_mounts()[:8]
    out = sfl.pseudo_sonar_ranges(
        r[None, :],
        angle_min_rad=-math.pi / 2,
        angle_increment_rad=math.radians(1.0),
        laser_max_m=80.0,
        laser_mount=(0.0, 0.0, 0.0),
        sonar_mounts=m,
    )[0]
    # sonar 3 (x 0.166, bearing 10 deg): nearest wall point within +-7.5 deg of 10 deg -> 2.5 deg off axis
    expect3 = (2.0 - 0.166) / math.cos(math.radians(2.5))
    assert out[3] == pytest.approx(expect3, abs=0.01)
    assert out[4] == pytest.approx(expect3, abs=0.01)  # mirrored
    assert math.isinf(out[0]) and math.isinf(out[7])  # side sonars: the wall is beyond 5 m in their cones
    # the range is the minimum over the cone, so never above the on-axis distance
    for k in range(1, 7):
        on_axis = (2.0 - m[k, 0]) / math.cos(m[k, 2])
        assert out[k] <= on_axis + 1e-3


def test_pseudo_sonar_no_return_and_min_range() -> None:
    r = np.full((2, 180), 80.0)
    r[1, 95:105] = 0.05  # something touching the laser
    out = sfl.pseudo_sonar_ranges(
        r,
        angle_min_rad=-math.pi / 2,
        angle_increment_rad=math.radians(1.0),
        laser_max_m=80.0,
        laser_mount=(0.0, 0.0, 0.0),
        sonar_mounts=sfl.pioneer_mounts()[:8],
    )
    assert np.isinf(out[0]).all()
    assert out[1, 3] == pytest.approx(sfl.RANGE_MIN_M) or np.isinf(out[1, 3])
    assert np.nanmin(out[1]) >= sfl.RANGE_MIN_M
