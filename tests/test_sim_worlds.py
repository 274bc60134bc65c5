"""Test worlds and scenarios for the simulator tests, and the end-to-end navigation tests on them.

The worlds follow the shipped style (``histloc-world 1`` text): an 18 x 55 m office like the paper's test
environment (rooms off a central corridor, 0.9 m doors, furniture, pillars), a small two-room world for
the quick tests, and the real Intel lab map shipped in ``data/maps``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from histloc_cli.errors import ScenarioError
from histloc_cli.maps import OCCUPIED, GridMap, load_map, parse_world
from histloc_cli.scenario import LoadedScenario, load_scenario
from histloc_cli.simulate import simulate

OFFICE_WORLD = """\
histloc-world 1
size 18 55
resolution 0.05
border 0.1
wall 7 0 7 55            # the corridor x in [7, 10]
wall 10 0 10 55
wall 0 11 7 11
wall 0 22 7 22
wall 0 33 7 33
wall 0 44 7 44
wall 10 11 18 11
wall 10 22 18 22
wall 10 33 18 33
wall 10 44 18 44
door 7 4.5 7 5.5
door 7 16 7 17
door 7 27 7 28
door 7 38 7 39
door 7 49 7 50
door 10 6 10 7
door 10 17 10 18
door 10 28 10 29
door 10 39 10 40
door 10 50 10 51
box 1 1 3 2.5
box 4 8 6.5 9
box 12 2 15 3
box 16 14 17.5 20
box 1 25 2 31
box 12 36 14 37
box 2 46 5 48
pillar 8.5 12 0.25
pillar 8.5 30 0.25
pillar 8.5 45 0.25
"""

OFFICE_GOALS = [(3.5, 8.0), (8.5, 25.0), (14.0, 30.0), (3.5, 40.0), (14.0, 52.0), (8.5, 35.0), (14.0, 8.0)]

SMALL_WORLD = """\
histloc-world 1
size 10 8
resolution 0.05
border 0.1
wall 5 0 5 8
door 5 3.5 5 4.5
box 1 6 2.5 7
pillar 7.5 2.5 0.3
"""

SMALL_GOALS = [(7.5, 6.0), (2.0, 2.0), (8.5, 1.2)]

INTEL_MAP = Path(__file__).resolve().parents[1] / "data" / "maps" / "intel_lab_gfs.yaml"
INTEL_GOALS = [(2.0, -19.0), (12.8, -12.0), (8.0, 0.0), (-6.0, -12.0)]


def write_scenario(
    tmp_path: Path,
    world: str | Path,
    *,
    name: str = "test",
    duration_s: float = 60.0,
    start: tuple[float, float, float] = (1.0, 1.0, 0.0),
    goals: list[tuple[float, float]] | None = None,
    **fields: Any,
) -> LoadedScenario:
    """Write ``world`` (text, or the path of a map file used in place) and a scenario next to it; load it."""
    if isinstance(world, Path):
        map_file = str(world)
    else:
        (tmp_path / "world.world").write_text(world)
        map_file = "world.world"
    doc: dict[str, Any] = {
        "schema_version": 1,
        "name": name,
        "map": {"file": map_file},
        "duration_s": duration_s,
        "start": {"x_m": start[0], "y_m": start[1], "yaw_deg": start[2]},
        "goals": [{"x_m": x, "y_m": y} for x, y in (goals or [(2.0, 2.0)])],
    }
    doc.update(fields)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return load_scenario(path)


def body_clearance_m(grid: GridMap, pose: np.ndarray, radius_m: float) -> np.ndarray:
    """float64 (N,): distance from each pose's centre to the nearest occupied square within ``radius_m``
    plus one cell (``inf`` if none), vectorised over the poses (independent of the simulator's code)."""
    res = grid.resolution_m
    span = int(math.ceil(radius_m / res)) + 1
    offs = np.arange(-span, span + 1)
    cols = (
        np.floor((pose[:, 0] - grid.origin_x_m) / res).astype(np.int64)[:, None, None] + offs[None, None, :]
    )
    rows = (
        np.floor((pose[:, 1] - grid.origin_y_m) / res).astype(np.int64)[:, None, None] + offs[None, :, None]
    )
    rows, cols = np.broadcast_arrays(rows, cols)
    inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
    occ = np.zeros(rows.shape, dtype=bool)
    occ[inside] = grid.occupancy[rows[inside], cols[inside]] == OCCUPIED
    x_lo = grid.origin_x_m + cols * res
    y_lo = grid.origin_y_m + rows * res
    px = pose[:, 0][:, None, None]
    py = pose[:, 1][:, None, None]
    dx = np.maximum(np.maximum(x_lo - px, 0.0), px - (x_lo + res))
    dy = np.maximum(np.maximum(y_lo - py, 0.0), py - (y_lo + res))
    d = np.where(occ, np.hypot(dx, dy), np.inf)
    return np.asarray(d.reshape(pose.shape[0], -1).min(axis=1))


def _drive_to_all_goals(loaded: LoadedScenario, goals: list[tuple[float, float]]) -> None:
    """Run ``loaded`` (goals visited once, ground truth at the physics rate) and check every goal is reached
    and the body never touches a wall at any physics step."""
    record = simulate(loaded)
    sc = loaded.scenario
    assert record.metadata["sim_goals_reached"] == str(len(goals))
    assert record.metadata["sim_stall_steps"] == "0"
    assert record.metadata["sim_lost_steps"] == "0"
    final = record.gt_pose[-1]
    assert math.hypot(final[0] - goals[-1][0], final[1] - goals[-1][1]) <= sc.navigation.goal_tolerance_m
    assert np.median(np.diff(record.gt_t_ns)) == 10_000_000  # every 10 ms physics step is checked
    clearance = body_clearance_m(record.grid, record.gt_pose, sc.robot.radius_m)
    assert clearance.min() >= sc.robot.radius_m, f"body overlaps a wall: clearance {clearance.min():.3f} m"
    # the visits happen in order: the trajectory passes within the tolerance of each goal
    t = 0
    for gx, gy in goals:
        near = np.nonzero(
            np.hypot(record.gt_pose[t:, 0] - gx, record.gt_pose[t:, 1] - gy)
            <= sc.navigation.goal_tolerance_m + 1e-9
        )[0]
        assert near.size, f"goal ({gx}, {gy}) never reached in order"
        t += int(near[0])


def test_office_world_parses_as_the_paper_environment() -> None:
    grid = parse_world(OFFICE_WORLD)
    assert grid.size_m == pytest.approx((18.0, 55.0))
    assert 0.02 < (grid.occupancy == OCCUPIED).mean() < 0.2


def test_office_every_goal_reached_without_touching_a_wall(tmp_path: Path) -> None:
    loaded = write_scenario(
        tmp_path,
        OFFICE_WORLD,
        duration_s=400.0,
        start=(8.5, 2.0, 90.0),
        goals=OFFICE_GOALS,
        rates={"ground_truth_hz": 100.0, "physics_hz": 100.0},
    )
    _drive_to_all_goals(loaded, OFFICE_GOALS)


def test_small_world_every_goal_reached_from_every_heading(tmp_path: Path) -> None:
    for yaw in (0.0, 90.0, 180.0, -90.0):
        loaded = write_scenario(
            tmp_path,
            SMALL_WORLD,
            duration_s=90.0,
            start=(2.0, 4.0, yaw),
            goals=SMALL_GOALS,
            rates={"ground_truth_hz": 100.0, "physics_hz": 100.0},
        )
        _drive_to_all_goals(loaded, SMALL_GOALS)


def test_intel_lab_every_goal_reached_without_touching_a_wall(tmp_path: Path) -> None:
    loaded = write_scenario(
        tmp_path,
        INTEL_MAP,
        duration_s=400.0,
        start=(-6.0, -15.0, 90.0),
        goals=INTEL_GOALS,
        rates={"ground_truth_hz": 100.0, "physics_hz": 100.0},
    )
    _drive_to_all_goals(loaded, INTEL_GOALS)


def test_unreachable_goal_names_the_goal(tmp_path: Path) -> None:
    closed = SMALL_WORLD.replace("door 5 3.5 5 4.5\n", "")
    loaded = write_scenario(tmp_path, closed, start=(2.0, 4.0, 0.0), goals=[(2.0, 2.0), (7.5, 6.0)])
    with pytest.raises(ScenarioError) as err:
        simulate(loaded)
    assert err.value.field == "goals[1]"
    assert "cannot be reached from the start (2, 4)" in str(err.value)
    assert str(err.value).startswith(str(loaded.path))
    assert err.value.line is not None


def test_start_inside_a_wall_names_the_start(tmp_path: Path) -> None:
    loaded = write_scenario(tmp_path, SMALL_WORLD, start=(5.0, 1.0, 0.0), goals=[(2.0, 2.0)])
    with pytest.raises(ScenarioError) as err:
        simulate(loaded)
    assert err.value.field == "start"
    assert "inside a wall" in str(err.value)


def test_start_too_close_to_a_wall_and_goal_off_the_map(tmp_path: Path) -> None:
    loaded = write_scenario(tmp_path, SMALL_WORLD, start=(5.35, 1.0, 0.0), goals=[(2.0, 2.0)])
    with pytest.raises(ScenarioError, match="closer than robot.radius_m"):
        simulate(loaded)
    loaded = write_scenario(tmp_path, SMALL_WORLD, start=(2.0, 2.0, 0.0), goals=[(3.0, 3.0), (12.0, 3.0)])
    with pytest.raises(ScenarioError) as err:
        simulate(loaded)
    assert err.value.field == "goals[1]" and "outside the map" in str(err.value)


def test_kidnap_into_a_wall_names_the_event(tmp_path: Path) -> None:
    loaded = write_scenario(
        tmp_path,
        SMALL_WORLD,
        start=(2.0, 4.0, 0.0),
        goals=[(2.0, 2.0)],
        events=[{"type": "kidnap", "time_s": 5.0, "to": {"x_m": 7.5, "y_m": 2.5}}],
    )
    with pytest.raises(ScenarioError) as err:
        simulate(loaded)
    assert err.value.field == "events[0].to"


def test_event_after_the_end_and_unknown_transducer(tmp_path: Path) -> None:
    loaded = write_scenario(
        tmp_path,
        SMALL_WORLD,
        start=(2.0, 4.0, 0.0),
        goals=[(2.0, 2.0)],
        duration_s=10.0,
        events=[{"type": "sensor_failure", "time_s": 12.0, "duration_s": 1.0, "sensor": "compass"}],
    )
    with pytest.raises(ScenarioError) as err:
        simulate(loaded)
    assert err.value.field == "events[0].time_s"
    loaded = write_scenario(
        tmp_path,
        SMALL_WORLD,
        start=(2.0, 4.0, 0.0),
        goals=[(2.0, 2.0)],
        duration_s=10.0,
        events=[{"type": "sensor_failure", "time_s": 1.0, "duration_s": 1.0, "sensor": "sonar_16"}],
    )
    with pytest.raises(ScenarioError, match="no sonar_16"):
        simulate(loaded)


def test_intel_map_loads_in_place() -> None:
    grid = load_map(INTEL_MAP)
    assert grid.resolution_m == pytest.approx(0.05)


def test_missing_map_is_a_map_error(tmp_path: Path) -> None:
    from histloc_cli.errors import MapError

    loaded = write_scenario(tmp_path, SMALL_WORLD, start=(2.0, 4.0, 0.0))
    (tmp_path / "world.world").unlink()
    with pytest.raises(MapError, match="not found"):
        simulate(loaded)
