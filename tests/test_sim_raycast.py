"""Ray caster: the numba DDA against its plain-Python twins, on hundreds of random maps and rays."""

from __future__ import annotations

import math
from pathlib import Path

import naive_sim as naive
import numpy as np
import pytest
from reference_raycast import _cast_rays_reference_serial

from histloc_cli.maps import GridMap, load_map
from histloc_cli.simulate.raycast import (
    FACE_NONE,
    FACE_X,
    FACE_Y,
    _cast_rays_serial,
    cast_rays,
    padded_occupancy,
)


def random_map(rng: np.random.Generator) -> GridMap:
    h, w = (int(v) for v in rng.integers(2, 40, 2))
    occ = np.where(rng.random((h, w)) < rng.uniform(0.0, 0.35), 100, 0).astype(np.int8)
    occ[rng.random((h, w)) < 0.05] = -1  # unknown cells are free for the sonar
    return GridMap(occ, float(rng.uniform(0.02, 0.5)), float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)))


def random_rays(rng: np.random.Generator, grid: GridMap, n: int, *, outside: float) -> tuple[np.ndarray, ...]:
    w_m, h_m = grid.size_m
    x = grid.origin_x_m + rng.uniform(-outside, 1 + outside, n) * w_m
    y = grid.origin_y_m + rng.uniform(-outside, 1 + outside, n) * h_m
    a = rng.uniform(-math.pi, math.pi, n)
    # a few axis-aligned and diagonal rays: the degenerate directions
    a[: n // 8] = rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2, math.pi / 4, -3 * math.pi / 4], n // 8)
    return x, y, a


def test_kernel_equals_plain_python_twin_exactly() -> None:
    """300 maps x 16 rays, origins inside and outside the grid: identical range and face, bit for bit."""
    rng = np.random.default_rng(11)
    for _ in range(300):
        grid = random_map(rng)
        x, y, a = random_rays(rng, grid, 16, outside=0.3)
        max_range = float(rng.uniform(0.05, 1.6)) * max(grid.size_m)
        r, axis = cast_rays(grid, x, y, a, max_range_m=max_range, parallel=False)
        padded = padded_occupancy(grid)
        for k in range(x.size):
            rt, at = naive.cast_ray_same(
                padded, grid.resolution_m, grid.origin_x_m, grid.origin_y_m, x[k], y[k], a[k], max_range
            )
            assert (rt == r[k] or (math.isinf(rt) and math.isinf(r[k]))) and at == axis[k], (k, rt, r[k])


def test_kernel_agrees_with_amanatides_woo_traversal() -> None:
    """The textbook float traversal (independent code) finds the same hit: range within 1e-9 cells, same face
    (random rays never pass exactly through a cell corner)."""
    rng = np.random.default_rng(12)
    n_hits = 0
    for _ in range(300):
        grid = random_map(rng)
        x, y, a = random_rays(rng, grid, 16, outside=0.0)
        x = np.clip(x, grid.origin_x_m, grid.origin_x_m + grid.size_m[0] - 1e-9)
        y = np.clip(y, grid.origin_y_m, grid.origin_y_m + grid.size_m[1] - 1e-9)
        a[:2] = rng.uniform(-math.pi, math.pi, 2)
        max_range = float(rng.uniform(0.05, 1.6)) * max(grid.size_m)
        r, axis = cast_rays(grid, x, y, a, max_range_m=max_range, parallel=False)
        occ = (grid.occupancy == 100).astype(np.uint8)
        for k in range(x.size):
            rt, at = naive.cast_ray_amanatides_woo(
                occ, grid.resolution_m, grid.origin_x_m, grid.origin_y_m, x[k], y[k], a[k], max_range
            )
            if math.isinf(rt):
                assert math.isinf(r[k])
                continue
            n_hits += 1
            assert r[k] == pytest.approx(rt, abs=1e-9 * grid.resolution_m)
            assert axis[k] == at
    assert n_hits > 1000


def test_kernel_agrees_with_fine_ray_march_within_one_cell() -> None:
    """An independent march (samples every 1e-3 cell) finds the first hit within one cell of the DDA. Where
    they disagree by more, the ray clips a cell corner by less than the step: a 1e-5 march must then agree."""
    rng = np.random.default_rng(13)
    rechecked = 0
    for _ in range(200):
        grid = random_map(rng)
        x, y, a = random_rays(rng, grid, 12, outside=0.2)
        max_range = float(rng.uniform(0.05, 1.2)) * max(grid.size_m)
        r, _ = cast_rays(grid, x, y, a, max_range_m=max_range, parallel=False)
        occ = (grid.occupancy == 100).astype(np.uint8)
        for k in range(x.size):
            args = (occ, grid.resolution_m, grid.origin_x_m, grid.origin_y_m, x[k], y[k], a[k], max_range)
            rm = naive.cast_ray_march(*args)
            if math.isinf(rm) and math.isinf(r[k]):
                continue
            if math.isinf(rm) or math.isinf(r[k]) or abs(rm - r[k]) > grid.resolution_m:
                rechecked += 1
                rm = naive.cast_ray_march(*args, step_cells=1e-5)
            assert math.isinf(rm) == math.isinf(r[k])
            if not math.isinf(rm):
                assert abs(rm - r[k]) <= grid.resolution_m
    assert rechecked < 10


def test_parallel_driver_equals_serial() -> None:
    rng = np.random.default_rng(14)
    grid = random_map(rng)
    x, y, a = random_rays(rng, grid, 5000, outside=0.1)
    r1, a1 = cast_rays(grid, x, y, a, max_range_m=3.0, parallel=False)
    r2, a2 = cast_rays(grid, x, y, a, max_range_m=3.0, parallel=True)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(a1, a2)


def test_known_geometry() -> None:
    """A wall at x in [2.0, 2.1) m: rays from (0.55, 0.55) hit its face x = 2.0 with the right face axis."""
    occ = np.zeros((20, 30), dtype=np.int8)
    occ[:, 20] = 100  # column 20: x in [2.0, 2.1)
    occ[15, :] = 100  # row 15: y in [1.5, 1.6)
    occ[2, 5] = -1  # unknown: free
    grid = GridMap(occ, 0.1, 0.0, 0.0)
    x = np.full(4, 0.55)
    y = np.full(4, 0.25)
    a = np.array([0.0, math.pi / 2, math.atan2(1.0, 1.0), math.pi])
    r, axis = cast_rays(grid, x, y, a, max_range_m=5.0)
    assert r[0] == pytest.approx(1.45) and axis[0] == FACE_X
    assert r[1] == pytest.approx(1.25) and axis[1] == FACE_Y
    assert r[2] == pytest.approx(1.25 * math.sqrt(2.0)) and axis[2] == FACE_Y  # reaches y = 1.5 first
    assert math.isinf(r[3]) and axis[3] == FACE_NONE  # leaves the grid: free space
    r, _ = cast_rays(grid, x[:1], y[:1], a[:1], max_range_m=1.4)
    assert math.isinf(r[0])  # beyond the maximum range
    r, axis = cast_rays(grid, np.array([2.05]), np.array([0.55]), np.array([0.3]), max_range_m=1.0)
    assert r[0] == 0.0 and axis[0] == FACE_NONE  # origin inside a wall
    r, axis = cast_rays(grid, np.array([-1.0]), np.array([0.55]), np.array([0.0]), max_range_m=5.0)
    assert r[0] == pytest.approx(3.0) and axis[0] == FACE_X  # origin west of the map


def test_wrapper_rejects_bad_input() -> None:
    grid = GridMap(np.zeros((3, 3), dtype=np.int8), 0.1, 0.0, 0.0)
    with pytest.raises(ValueError, match="one length"):
        cast_rays(grid, np.zeros(2), np.zeros(3), np.zeros(2), max_range_m=1.0)
    with pytest.raises(ValueError, match="finite"):
        cast_rays(grid, np.array([np.nan]), np.zeros(1), np.zeros(1), max_range_m=1.0)
    with pytest.raises(ValueError, match="max_range_m"):
        cast_rays(grid, np.zeros(1), np.zeros(1), np.zeros(1), max_range_m=0.0)
    with pytest.raises(ValueError, match="padded"):
        cast_rays(
            grid, np.zeros(1), np.zeros(1), np.zeros(1), max_range_m=1.0, padded=np.zeros((3, 3), np.uint8)
        )


def _same_as_reference(grid: GridMap, x: np.ndarray, y: np.ndarray, a: np.ndarray, max_range: float) -> None:
    """The kernel against the one it replaced (``_cast_rays_reference_serial``): identical bits."""
    flat = padded_occupancy(grid).reshape(-1)
    geo = (grid.width, grid.height, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
    n = x.size
    r1, a1 = np.empty(n), np.empty(n, np.int8)
    r2, a2 = np.empty(n), np.empty(n, np.int8)
    _cast_rays_reference_serial(flat, *geo, x, y, a, max_range, r1, a1)
    _cast_rays_serial(flat, *geo, x, y, a, max_range, r2, a2)
    np.testing.assert_array_equal(r2, r1)
    np.testing.assert_array_equal(a2, a1)
    r3, a3 = cast_rays(grid, x, y, a, max_range_m=max_range, parallel=True)
    np.testing.assert_array_equal(r3, r1)
    np.testing.assert_array_equal(a3, a1)


def test_kernel_identical_to_reference_on_random_maps() -> None:
    """400 random maps (dense and sparse) x 200 rays, origins inside and outside: identical ranges, faces."""
    rng = np.random.default_rng(16)
    for _ in range(400):
        grid = random_map(rng)
        if rng.random() < 0.5:  # sparse maps: long free runs
            occ = grid.occupancy.copy()
            occ[rng.random(occ.shape) < 0.9] = 0
            grid = GridMap(occ, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
        x, y, a = random_rays(rng, grid, 200, outside=0.3)
        _same_as_reference(grid, x, y, a, float(rng.uniform(0.05, 1.6)) * max(grid.size_m))


def test_kernel_identical_to_reference_on_intel_map() -> None:
    """1 M rays from random free cells of the Intel lab map at 5 m, 250 k at 20 m: identical ranges, faces."""
    path = Path(__file__).resolve().parents[1] / "data" / "maps" / "intel_lab_gfs.yaml"
    if not path.exists():
        pytest.skip(f"{path} is not available")
    grid = load_map(path)
    rng = np.random.default_rng(17)
    free = np.argwhere(grid.occupancy == 0)
    n = 1_000_000
    pick = free[rng.integers(0, free.shape[0], n)]
    x = grid.origin_x_m + (pick[:, 1] + rng.random(n)) * grid.resolution_m
    y = grid.origin_y_m + (pick[:, 0] + rng.random(n)) * grid.resolution_m
    a = rng.uniform(-math.pi, math.pi, n)
    _same_as_reference(grid, x, y, a, 5.0)
    _same_as_reference(grid, x[: n // 4], y[: n // 4], a[: n // 4], 20.0)
