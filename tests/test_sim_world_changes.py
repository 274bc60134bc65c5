"""Things the map does not have: moved furniture (``world_changes``) in the simulated world only, and the
checks of the new scenario fields (boxes, people, a missing compass) with file:line errors."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_sim_engine import QUIET
from test_sim_worlds import SMALL_WORLD, body_clearance_m, write_scenario

from histloc_cli.errors import ScenarioError
from histloc_cli.maps import OCCUPIED, GridMap, parse_world
from histloc_cli.scenario import BoxChange
from histloc_cli.simulate import simulate
from histloc_cli.simulate.changes import apply_world_changes, rectangle_mask
from histloc_cli.simulate.engine import prepare
from histloc_cli.simulate.sonar import SonarModel, fire_sonars


def test_rectangle_mask_equals_point_in_rectangle_twin() -> None:
    """300 random rotated rectangles on random grids: the mask is exactly the cells whose centres pass a
    direct point-in-polygon test (cross products against the four corners), away from the edges."""
    rng = np.random.default_rng(71)
    for _ in range(300):
        h, w = (int(v) for v in rng.integers(5, 60, 2))
        grid = GridMap(np.zeros((h, w), np.int8), float(rng.uniform(0.05, 0.3)), *rng.uniform(-3, 3, 2))
        cx = grid.origin_x_m + float(rng.uniform(-0.2, 1.2)) * grid.size_m[0]
        cy = grid.origin_y_m + float(rng.uniform(-0.2, 1.2)) * grid.size_m[1]
        sx, sy = (float(v) for v in rng.uniform(0.05, 4.0, 2))
        yaw = float(rng.uniform(-math.pi, math.pi))
        got = rectangle_mask(grid, cx, cy, sx, sy, yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        corners = [(cx + c * a - s * b, cy + s * a + c * b) for a, b in
                   ((-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2), (-sx / 2, sy / 2))]
        px = grid.origin_x_m + (np.arange(w) + 0.5) * grid.resolution_m
        py = grid.origin_y_m + (np.arange(h) + 0.5) * grid.resolution_m
        X, Y = np.meshgrid(px, py)
        cross = []
        for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1], strict=True):
            edge = math.hypot(bx - ax, by - ay)
            cross.append(((bx - ax) * (Y - ay) - (by - ay) * (X - ax)) / edge)  # signed distance, left > 0
        dist = np.min(np.stack(cross), axis=0)
        want = dist >= 0
        clear = np.abs(dist) > 1e-9  # cell centres on an edge may go either way
        np.testing.assert_array_equal(got[clear], want[clear])


def _office_like() -> GridMap:
    return parse_world(SMALL_WORLD)


def test_apply_world_changes_box_then_clear_in_order() -> None:
    grid = _office_like()
    changes = [
        BoxChange(type="box", x_m=3.0, y_m=2.0, size_x_m=1.0, size_y_m=0.5),
        BoxChange.model_validate({"type": "box", "x_m": 7.0, "y_m": 6.0, "size_x_m": 0.6, "size_y_m": 0.6,
                                  "yaw_deg": 45.0}),
    ]
    from histloc_cli.scenario import ClearChange

    clear = ClearChange(type="clear", x_m=3.0, y_m=2.0, size_x_m=0.4, size_y_m=0.4)
    world = apply_world_changes(grid, [*changes, clear])
    assert grid.occupancy[40, 60] != OCCUPIED  # the original is untouched
    assert world.occupancy[40, 51] == OCCUPIED and world.occupancy[40, 60] != OCCUPIED  # (2.55, 2.0), (3, 2)
    added = (world.occupancy == OCCUPIED) & (grid.occupancy != OCCUPIED)
    assert added.sum() == 200 - 64 + int(rectangle_mask(grid, 7.0, 6.0, 0.6, 0.6, math.pi / 4).sum())
    assert apply_world_changes(grid, []) is grid


BOX = {"type": "box", "x_m": 3.5, "y_m": 4.0, "size_x_m": 0.8, "size_y_m": 0.8, "yaw_deg": 30.0}


def test_box_is_in_the_simulated_world_not_in_the_map(tmp_path: Path) -> None:
    """A box on the robot's straight way: /map (record.grid) is byte-identical to the map without it; the
    noise-free sonar readings are casts on the changed world; the robot drives round the box."""
    args: dict[str, Any] = {
        "duration_s": 20.0,
        "start": (1.5, 4.0, 0.0),
        "goals": [(8.5, 4.0)],
        "noise": QUIET,
        "rates": {"ground_truth_hz": 25.0},
    }
    loaded = write_scenario(tmp_path, SMALL_WORLD, world_changes=[BOX], **args)
    rec = simulate(loaded)
    plain = simulate(write_scenario(tmp_path, SMALL_WORLD, name="plain", **args))
    assert rec.grid.occupancy.tobytes() == plain.grid.occupancy.tobytes()
    assert rec.metadata["sim_goals_reached"] == "1"
    changed = apply_world_changes(rec.grid, loaded.scenario.world_changes)
    world, _ = prepare(changed, loaded.scenario)
    # never inside the box (nor any wall) of the changed world
    assert body_clearance_m(changed, rec.gt_pose, 0.25).min() >= 0.25
    assert np.abs(rec.gt_pose[:, 1] - 4.0).max() > 0.5  # it went round
    model = SonarModel.from_config(loaded.scenario.robot.sonar, loaded.scenario.noise.sonar)
    pose = rec.gt_pose[np.searchsorted(rec.gt_t_ns, rec.sonar_t_ns)]
    k = pose.shape[0]
    own = fire_sonars(
        model,
        world.padded,
        resolution_m=changed.resolution_m,
        origin_x_m=0.0,
        origin_y_m=0.0,
        pose=pose,
        transducer=rec.sonar_id.astype(np.int64),
        z_range=np.zeros(k),
        u=np.ones((k, 4)),
    )
    np.testing.assert_array_equal(rec.sonar_range_m, own.astype(np.float32))
    on_map, _ = prepare(rec.grid, loaded.scenario)
    from_map = fire_sonars(
        model,
        on_map.padded,
        resolution_m=changed.resolution_m,
        origin_x_m=0.0,
        origin_y_m=0.0,
        pose=pose,
        transducer=rec.sonar_id.astype(np.int64),
        z_range=np.zeros(k),
        u=np.ones((k, 4)),
    )
    assert (~np.isclose(own, from_map, rtol=0.0, atol=0.1)).sum() > 20  # the box is seen; the map lacks it


def walker(*xy: tuple[float, float]) -> dict[str, Any]:
    """Scenario fields with one person walking the waypoints ``xy``."""
    return {"people": [{"path": [{"x_m": x, "y_m": y} for x, y in xy]}]}


def error_of(tmp_path: Path, **fields: Any) -> ScenarioError:
    args: dict[str, Any] = {"duration_s": 20.0, "start": (1.5, 4.0, 0.0), "goals": [(8.5, 4.0)]}
    args.update(fields)
    loaded = write_scenario(tmp_path, SMALL_WORLD, **args)
    with pytest.raises(ScenarioError) as info:
        simulate(loaded)
    return info.value


@pytest.mark.parametrize(
    ("fields", "field", "words"),
    [
        ({"world_changes": [{**BOX, "x_m": 1.6}]}, "world_changes[0]", "covers the start"),
        ({"world_changes": [{**BOX, "x_m": 8.4}]}, "world_changes[0]", "covers the goal (8.5, 4)"),
        ({"world_changes": [{**BOX, "x_m": 40.0}]}, "world_changes[0]", "covers no cell"),
        (
            {"world_changes": [{"type": "box", "x_m": 5.0, "y_m": 4.0, "size_x_m": 0.3, "size_y_m": 1.2}]},
            "goals[0]",
            "cannot be reached",
        ),
        (walker((1.6, 4.2)), "people[0].path[0]", "on the robot at the start"),
        (walker((3.0, 2.0), (12.0, 2.0)), "people[0].path[1]", "outside the map"),
        (walker((3.0, 2.0), (7.0, 2.0)), "people[0].path[1]", "crosses a wall at (4.9"),
        # the closing leg of the loop, (7, 4) -> (3, 2)
        (walker((3.0, 2.0), (3.0, 4.0), (7.0, 4.0)), "people[0].path[0]", "crosses a wall"),
        (walker((7.5, 2.5)), "people[0].path[0]", "inside a wall"),
        (
            {
                "robot": {"compass": None},
                "events": [{"type": "sensor_failure", "time_s": 1.0, "duration_s": 1.0, "sensor": "compass"}],
            },
            "events[0].sensor",
            "no compass",
        ),
    ],
)
def test_bad_changes_and_people_are_one_line_errors(
    tmp_path: Path, fields: dict[str, Any], field: str, words: str
) -> None:
    err = error_of(tmp_path, **fields)
    text = str(err)
    assert f": {field}: " in text and words in text, text
    assert "\n" not in text
    assert f"{tmp_path / 'test.yaml'}:" in text and text.split(":")[1].isdigit()  # file:line


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        ({"world_changes": [{**BOX, "size_x_m": -1.0}]}, "size_x_m: must be > 0"),
        ({"world_changes": [{**BOX, "type": "sofa"}]}, "world_changes[0]"),
        ({"people": [{"path": []}]}, "people[0].path"),
        ({"people": [{"path": [{"x_m": 1.0, "y_m": 1.0}], "speed_mps": 9.0}]}, "people[0].speed_mps"),
        ({"people": [{"path": [{"x_m": 1.0, "y_m": 1.0}], "radius_m": 0.0}]}, "people[0].radius_m"),
        ({"robot": {"odometry": {"frame_offset": "somewhere"}}}, "robot.odometry.frame_offset"),
    ],
)
def test_bad_new_fields_are_schema_errors(tmp_path: Path, fields: dict[str, Any], field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        write_scenario(tmp_path, SMALL_WORLD, **fields)
    text = str(info.value)
    assert field in text and "\n" not in text, text
    assert f"{tmp_path / 'test.yaml'}:" in text and text.split(":")[1].isdigit()  # file:line


def test_non_finite_person_is_refused(tmp_path: Path) -> None:
    (tmp_path / "world.world").write_text(SMALL_WORLD)
    (tmp_path / "s.yaml").write_text(
        "schema_version: 1\nname: s\nmap: {file: world.world}\nduration_s: 5\n"
        "start: {x_m: 1.5, y_m: 4.0}\ngoals: [{x_m: 8.5, y_m: 4.0}]\n"
        "people:\n  - path: [{x_m: .nan, y_m: 2.0}]\n"
    )
    from histloc_cli.scenario import load_scenario

    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "s.yaml")
    assert "people[0].path[0].x_m" in str(info.value) and ":8:" in str(info.value)


def test_validate_checks_against_the_changed_world(tmp_path: Path) -> None:
    """``histloc validate`` (check_scenario_file) sees the boxes too: a box over the start is refused before
    anything runs, with the box's line."""
    from histloc_cli.cli.validate import check_scenario_file

    write_scenario(tmp_path, SMALL_WORLD, start=(1.5, 4.0, 0.0), goals=[(8.5, 4.0)],
                   world_changes=[{**BOX, "x_m": 1.6}])
    with pytest.raises(ScenarioError) as info:
        check_scenario_file(tmp_path / "test.yaml")
    assert "world_changes[0]: the box" in str(info.value) and "covers the start" in str(info.value)
    for name in ("paper_office_nocompass", "intel_lab_nocompass", "paper_office_changes"):
        check_scenario_file(Path(__file__).resolve().parents[1] / "scenarios" / f"{name}.yaml")
