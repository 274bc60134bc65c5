"""Navigation function, distance transform, carrot and collision kernels against their plain-Python twins."""

from __future__ import annotations

import math

import naive_sim as naive
import numpy as np
import pytest
from test_sim_worlds import SMALL_WORLD

from histloc_cli.distance import distance_to_obstacle_m, squared_distance_transform
from histloc_cli.maps import GridMap, parse_world
from histloc_cli.simulate.navigation import (
    STATUS_LOST,
    _carrot,
    _label_components,
    _line_of_sight,
    _navigation_function,
    build_navigation_grid,
    navigation_function,
    reachable_cells,
)
from histloc_cli.simulate.world import _body_overlaps, body_overlaps, build_world


def nav_kernel(
    cost: np.ndarray,
    goal: tuple[int, int],
    stop: tuple[int, int] | None = None,
    margin: float = 0.0,
    buffers: tuple[np.ndarray, np.ndarray, np.ndarray, list[int]] | None = None,
) -> tuple[np.ndarray, int]:
    """Run ``_navigation_function`` (fresh buffers unless given); returns (nav (H, W), settled cells)."""
    h, w = cost.shape
    if buffers is None:
        buffers = (
            np.full(h * w, np.inf),
            np.zeros(h * w, dtype=np.uint8),
            np.empty(h * w, dtype=np.int64),
            [0],
        )
    nav, state, touched, count = buffers
    max_move = math.sqrt(2.0) * float(np.max(cost[np.isfinite(cost)], initial=1.0))
    stop_cell = stop[0] * w + stop[1] if stop is not None else -1
    n, count[0] = _navigation_function(
        cost.reshape(-1), w, goal[0] * w + goal[1], stop_cell, margin, max_move, nav, state, touched, count[0]
    )
    return nav.reshape(h, w).copy(), n


def random_cost(rng: np.random.Generator) -> np.ndarray:
    h, w = (int(v) for v in rng.integers(1, 25, 2))
    cost = 1.0 + rng.uniform(0.0, 4.0, (h, w)) * (rng.random((h, w)) < 0.5)
    cost[rng.random((h, w)) < rng.uniform(0.0, 0.4)] = np.inf
    return cost


def test_distance_transform_equals_brute_force() -> None:
    """200 random grids: the two-pass parabola envelope is exact (squared distances are integers)."""
    rng = np.random.default_rng(21)
    for _ in range(200):
        h, w = (int(v) for v in rng.integers(1, 30, 2))
        occ = (rng.random((h, w)) < rng.uniform(0.0, 0.3)).astype(np.uint8)
        np.testing.assert_array_equal(
            squared_distance_transform(occ), naive.squared_distance_transform_brute(occ)
        )


def test_navigation_function_equals_heap_dijkstra() -> None:
    """300 random cost grids and goals: Dial's buckets give the heap Dijkstra's values (within 1e-12)."""
    rng = np.random.default_rng(22)
    for _ in range(300):
        cost = random_cost(rng)
        h, w = cost.shape
        goal = (int(rng.integers(0, h)), int(rng.integers(0, w)))
        nav, n = nav_kernel(cost, goal)
        twin = naive.navigation_function_dijkstra(cost, goal)
        np.testing.assert_allclose(nav, twin, rtol=1e-12, atol=0.0)
        assert n == int(np.isfinite(twin).sum())


def test_navigation_function_early_stop_settles_the_same_cells() -> None:
    """With a stop cell the search ends at the bucket holding N(stop) + margin: the twin with the same rule
    settles exactly the same cells, with the same values, and every cell downhill of the stop is settled."""
    rng = np.random.default_rng(23)
    for _ in range(300):
        cost = random_cost(rng)
        h, w = cost.shape
        goal = (int(rng.integers(0, h)), int(rng.integers(0, w)))
        stop = (int(rng.integers(0, h)), int(rng.integers(0, w)))
        margin = float(rng.uniform(0.0, 10.0))
        nav, _ = nav_kernel(cost, goal, stop, margin)
        twin = naive.navigation_function_dijkstra(cost, goal, stop=stop, margin=margin)
        np.testing.assert_allclose(nav, twin, rtol=1e-12, atol=0.0)
        full = naive.navigation_function_dijkstra(cost, goal)
        if math.isfinite(full[stop]):
            assert np.isfinite(nav[full <= full[stop] + margin]).all()


def test_navigation_function_reused_buffers_equal_fresh_ones() -> None:
    """The drive keeps one set of buffers and replans many times: every call equals a fresh computation."""
    rng = np.random.default_rng(27)
    cost = random_cost(rng)
    while cost.size < 200:
        cost = random_cost(rng)
    h, w = cost.shape
    buffers = (np.full(h * w, np.inf), np.zeros(h * w, dtype=np.uint8), np.empty(h * w, dtype=np.int64), [0])
    for _ in range(100):
        goal = (int(rng.integers(0, h)), int(rng.integers(0, w)))
        stop = (int(rng.integers(0, h)), int(rng.integers(0, w))) if rng.random() < 0.7 else None
        margin = float(rng.uniform(0.0, 5.0))
        np.testing.assert_array_equal(
            nav_kernel(cost, goal, stop, margin, buffers)[0], nav_kernel(cost, goal, stop, margin)[0]
        )
        assert (buffers[1] != 0).sum() <= buffers[3][0]


def test_components_equal_bfs() -> None:
    """300 random grids: two cells share a label iff a BFS from one reaches the other (and the BFS agrees
    with the navigation function being finite); labels count up in row-major order; forbidden cells are 0."""
    rng = np.random.default_rng(24)
    for _ in range(300):
        cost = random_cost(rng)
        h, w = cost.shape
        labels = _label_components(cost)
        np.testing.assert_array_equal(labels == 0, ~np.isfinite(cost))
        first = [int(v) for v in dict.fromkeys(labels.reshape(-1).tolist()) if v != 0]
        assert first == list(range(1, len(first) + 1))
        start = (int(rng.integers(0, h)), int(rng.integers(0, w)))
        twin = naive.flood_fill_bfs(cost, start)
        if labels[start] == 0:
            assert not twin.any()
        else:
            np.testing.assert_array_equal(labels == labels[start], twin)
        nav = naive.navigation_function_dijkstra(cost, start)
        np.testing.assert_array_equal(twin, np.isfinite(nav))


def test_line_of_sight_and_carrot_equal_twins() -> None:
    """300 random grids, navigation functions and robot positions: same carrot point and status."""
    rng = np.random.default_rng(25)
    n_lost = n_ok = 0
    for _ in range(300):
        cost = random_cost(rng)
        h, w = cost.shape
        res = float(rng.uniform(0.05, 0.5))
        ox, oy = (float(v) for v in rng.uniform(-3, 3, 2))
        goal = (int(rng.integers(0, h)), int(rng.integers(0, w)))
        nav = naive.navigation_function_dijkstra(cost, goal)
        gx, gy = ox + (goal[1] + rng.random()) * res, oy + (goal[0] + rng.random()) * res
        for _ in range(4):
            x = ox + float(rng.uniform(-0.1, 1.1)) * w * res
            y = oy + float(rng.uniform(-0.1, 1.1)) * h * res
            look = int(rng.integers(1, 8))
            got = _carrot(nav.reshape(-1), cost.reshape(-1), w, res, ox, oy, x, y, gx, gy, look)
            want = naive.carrot_same(nav, cost, res, ox, oy, x, y, gx, gy, look)
            assert got == want
            n_lost += got[2] == STATUS_LOST
            n_ok += got[2] != STATUS_LOST
            x1 = ox + float(rng.uniform(0, 1)) * w * res
            y1 = oy + float(rng.uniform(0, 1)) * h * res
            assert _line_of_sight(cost.reshape(-1), w, res, ox, oy, x, y, x1, y1) == naive.line_of_sight_same(
                cost, res, ox, oy, x, y, x1, y1
            )
    assert n_lost > 20 and n_ok > 500


def test_carrot_descends_toward_the_goal() -> None:
    """On an open grid the carrot lies ``lookahead`` cells downhill, straight toward the goal."""
    cost = np.ones((30, 30))
    nav = naive.navigation_function_dijkstra(cost, (15, 25))
    cx, cy, status = _carrot(nav.reshape(-1), cost.reshape(-1), 30, 0.1, 0.0, 0.0, 0.55, 1.55, 2.55, 1.55, 5)
    assert status != STATUS_LOST
    assert (cx, cy) == pytest.approx((1.05, 1.55))
    cx, cy, _ = _carrot(nav.reshape(-1), cost.reshape(-1), 30, 0.1, 0.0, 0.0, 2.45, 1.55, 2.57, 1.53, 5)
    assert (cx, cy) == pytest.approx((2.57, 1.53))  # the goal cell is within reach: aim at the goal itself


def test_navigation_grid_costs_follow_konolige() -> None:
    """Forbidden within radius + clearance of walls and of the map edge; intrinsic cost w (1 - d / d0)."""
    grid = parse_world(SMALL_WORLD)
    ng = build_navigation_grid(
        grid,
        resolution_m=0.1,
        robot_radius_m=0.25,
        clearance_m=0.1,
        obstacle_cost_distance_m=0.8,
        obstacle_cost_weight=4.0,
    )
    assert ng.shape == (80, 100)
    finite = np.isfinite(ng.cost)
    assert not finite[:, :3].any() and not finite[:3, :].any()  # the border wall plus clearance
    d = ng.clearance_m[finite]
    assert (d >= 0.35).all()
    expected = 1.0 + 4.0 * np.clip(1.0 - d / 0.8, 0.0, 1.0)
    np.testing.assert_allclose(ng.cost[finite], expected)
    # the map's walls lie inside the forbidden band
    assert not ng.allowed(5.0, 1.0) and not ng.allowed(5.3, 1.0) and ng.allowed(5.0, 4.0)
    # distance_to_obstacle_m matches the brute-force transform
    occ = grid.occupancy == 100
    np.testing.assert_allclose(
        distance_to_obstacle_m(occ, 0.05) ** 2 / 0.05**2, squared_distance_transform(occ.astype(np.uint8))
    )


def test_navigation_function_wrapper_and_reachability() -> None:
    grid = parse_world(SMALL_WORLD)
    ng = build_navigation_grid(
        grid,
        resolution_m=0.1,
        robot_radius_m=0.25,
        clearance_m=0.1,
        obstacle_cost_distance_m=0.8,
        obstacle_cost_weight=4.0,
    )
    nav = navigation_function(ng, (7.5, 6.0))
    reach = reachable_cells(ng, (7.5, 6.0))
    np.testing.assert_array_equal(np.isfinite(nav), reach)
    r, c = ng.cell_of(2.0, 4.0)
    # the path from the west room leads through the door: longer than the straight line
    assert nav[r, c] > math.hypot(5.5, 2.0) / 0.1
    partial = navigation_function(ng, (7.5, 6.0), stop_xy_m=(6.0, 4.0), margin=5.0)
    assert np.isfinite(partial).sum() < np.isfinite(nav).sum()
    assert partial[ng.cell_of(6.0, 4.0)] == nav[ng.cell_of(6.0, 4.0)]


def test_body_overlap_equals_brute_force() -> None:
    """500 random positions and radii on random maps, and near-wall positions on the small world."""
    rng = np.random.default_rng(26)
    for _ in range(100):
        h, w = (int(v) for v in rng.integers(2, 30, 2))
        occ = np.where(rng.random((h, w)) < rng.uniform(0.0, 0.2), 100, 0).astype(np.int8)
        grid = GridMap(
            occ, float(rng.uniform(0.02, 0.2)), float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2))
        )
        world = build_world(grid)
        u = (grid.occupancy == 100).astype(np.uint8)
        for _ in range(5):
            x = grid.origin_x_m + float(rng.uniform(-0.1, 1.1)) * grid.size_m[0]
            y = grid.origin_y_m + float(rng.uniform(-0.1, 1.1)) * grid.size_m[1]
            radius = float(rng.uniform(0.0, 0.5))
            want = naive.body_overlaps_brute(
                u, grid.resolution_m, grid.origin_x_m, grid.origin_y_m, x, y, radius
            )
            assert body_overlaps(world, x, y, radius) == want
    world = build_world(parse_world(SMALL_WORLD))
    u = world.occupied
    hits = 0
    for x in np.linspace(4.5, 5.5, 41):
        for y in (1.0, 3.5, 4.0):
            want = naive.body_overlaps_brute(u, 0.05, 0.0, 0.0, float(x), y, 0.25)
            got = _body_overlaps(u, world.clearance_m, 0.05, 0.0, 0.0, float(x), y, 0.25)
            assert got == want
            hits += want
    assert 0 < hits < 123
