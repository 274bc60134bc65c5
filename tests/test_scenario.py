"""Scenarios: every shipped one validates and makes sense; every kind of broken one gives one clear line."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import DATA_DIR, REPO_ROOT, SCENARIO_DIR

from histloc_cli.cli.main import cli
from histloc_cli.cli.validate import check_scenario_file
from histloc_cli.errors import ScenarioError
from histloc_cli.maps import FREE, GridMap, load_map
from histloc_cli.scenario import KidnapEvent, LoadedScenario, load_scenario, scenario_json_schema

SHIPPED = sorted(SCENARIO_DIR.glob("*.yaml"))
NAMES = [p.stem for p in SHIPPED]


def _map_missing(path: Path) -> Path | None:
    """The map a shipped scenario names, if that file is absent (every map ships in data/)."""
    import yaml

    ref = Path(str(yaml.safe_load(path.read_text())["map"]["file"]))
    target = ref if ref.is_absolute() else path.parent / ref
    return None if target.is_file() else target


def _skip_without_map(path: Path) -> None:
    missing = _map_missing(path)
    if missing is not None:
        pytest.fail(f"{missing} not found: every scenario's map must ship in the repository")

#: Goals, start and kidnap targets keep at least this distance from anything not free [m].
MIN_CLEARANCE_M = 0.4


def test_the_expected_scenarios_ship() -> None:
    assert {"paper_office", "magnetic_disturbance", "kidnapping", "symmetric_corridor", "intel_lab",
            "smoke"} <= set(NAMES)


@pytest.fixture(scope="module")
def loaded() -> dict[str, tuple[LoadedScenario, GridMap]]:
    out = {}
    for path in SHIPPED:
        _skip_without_map(path)
        sc = load_scenario(path)
        out[path.stem] = (sc, load_map(sc.map_path()))
    return out


@pytest.mark.parametrize("path", SHIPPED, ids=NAMES)
def test_shipped_scenario_validates(path: Path) -> None:
    _skip_without_map(path)
    check_scenario_file(path)  # schema, map, poses in free space, expect: block
    sc = load_scenario(path).scenario
    assert sc.name == path.stem
    assert sc.expect, "every shipped scenario states what the localizer must achieve"
    assert sc.description


def test_validate_command_accepts_all_shipped(runner: CliRunner) -> None:
    result = runner.invoke(cli, ["validate", *(str(p) for p in SHIPPED if _map_missing(p) is None)])
    assert result.exit_code == 0, result.output
    assert result.output == ""  # prints nothing but errors


def _clearance_ok(grid: GridMap, x_m: float, y_m: float, radius_m: float) -> bool:
    """True when every cell whose centre lies within ``radius_m`` of (x, y) is free (not unknown)."""
    res = grid.resolution_m
    r0, c0 = grid.world_to_cell(x_m - radius_m, y_m - radius_m)
    r1, c1 = grid.world_to_cell(x_m + radius_m, y_m + radius_m)
    if r0 < 0 or c0 < 0 or r1 >= grid.height or c1 >= grid.width:
        return False
    rows = np.arange(r0, r1 + 1)
    cols = np.arange(c0, c1 + 1)
    cx = grid.origin_x_m + (cols + 0.5) * res
    cy = grid.origin_y_m + (rows + 0.5) * res
    near = (cx[None, :] - x_m) ** 2 + (cy[:, None] - y_m) ** 2 <= radius_m**2
    return bool((grid.occupancy[r0:r1 + 1, c0:c1 + 1][near] == FREE).all())


@pytest.mark.parametrize("name", NAMES)
def test_poses_have_clearance(loaded: dict[str, tuple[LoadedScenario, GridMap]], name: str) -> None:
    sc, grid = loaded[name]
    s = sc.scenario
    points = [("start", s.start.x_m, s.start.y_m)]
    points += [(f"goals[{i}]", g.x_m, g.y_m) for i, g in enumerate(s.goals)]
    points += [(f"events[{i}].to", e.to.x_m, e.to.y_m)
               for i, e in enumerate(s.events) if isinstance(e, KidnapEvent)]
    bad = [p for p in points if not _clearance_ok(grid, p[1], p[2], MIN_CLEARANCE_M)]
    assert not bad, f"closer than {MIN_CLEARANCE_M} m to a wall or unknown cell: {bad}"


def test_clearance_helper_detects_walls() -> None:
    grid = load_map(DATA_DIR / "smoke.world")
    assert _clearance_ok(grid, 1.5, 3.8, 0.4)
    assert not _clearance_ok(grid, 1.5, 2.85, 0.4)  # 0.35 m from the wall at y = 2.5 (+0.05 thickness)
    assert not _clearance_ok(grid, 0.3, 3.8, 0.4)  # at the border


def _route_m(sc: LoadedScenario) -> float:
    s = sc.scenario
    pts = [(s.start.x_m, s.start.y_m)] + [(g.x_m, g.y_m) for g in s.goals]
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))


def _turns(sc: LoadedScenario, min_turn_deg: float = 45.0) -> int:
    s = sc.scenario
    pts = np.array([(s.start.x_m, s.start.y_m)] + [(g.x_m, g.y_m) for g in s.goals])
    d = np.diff(pts, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
    return int((np.degrees(turn) >= min_turn_deg).sum())


def test_paper_office_is_the_papers_setting(loaded: dict[str, tuple[LoadedScenario, GridMap]]) -> None:
    sc, grid = loaded["paper_office"]
    assert grid.size_m == (18.0, 55.0)  # sec. 5: an 18 x 55 m^2 environment
    assert 240.0 <= sc.scenario.duration_s <= 300.0  # several minutes
    # at about 0.5 m/s the straight-line route alone (the planned path is longer) fills most of the run
    assert _route_m(sc) >= 0.35 * sc.scenario.duration_s
    assert _turns(sc) >= 6  # "several orientation changes due to used gradient navigation method"
    assert sc.scenario.expect.get("histloc.converged") is True


def test_variants_share_the_paper_route(loaded: dict[str, tuple[LoadedScenario, GridMap]]) -> None:
    base = loaded["paper_office"][0].scenario
    for name in ("magnetic_disturbance", "kidnapping"):
        s = loaded[name][0].scenario
        assert s.map.file == base.map.file and s.goals == base.goals and s.start == base.start


def test_magnetic_disturbances_sit_on_the_route(loaded: dict[str, tuple[LoadedScenario, GridMap]]) -> None:
    sc, _grid = loaded["magnetic_disturbance"]
    s = sc.scenario
    pts = np.array([(s.start.x_m, s.start.y_m)] + [(g.x_m, g.y_m) for g in s.goals])
    dist = s.noise.compass.disturbances
    assert len(dist) >= 4
    for d in dist:
        assert abs(d.deflection_deg) >= 30.0, "strong deflections"
        # distance from the disturbance to the nearest route segment
        a, b = pts[:-1], pts[1:]
        ab = b - a
        t = np.clip(((d.x_m - a[:, 0]) * ab[:, 0] + (d.y_m - a[:, 1]) * ab[:, 1]) / (ab**2).sum(axis=1), 0, 1)
        near = np.hypot(a[:, 0] + t * ab[:, 0] - d.x_m, a[:, 1] + t * ab[:, 1] - d.y_m).min()
        # within two 1-sigma radii: the deflection there is still >= exp(-2) = 14 % of its peak
        assert near <= 2.0 * d.radius_m, f"{d.name} is {near:.1f} m from the route"


def test_kidnapping_happens_mid_run(loaded: dict[str, tuple[LoadedScenario, GridMap]]) -> None:
    sc, grid = loaded["kidnapping"]
    kidnaps = [e for e in sc.scenario.events if isinstance(e, KidnapEvent)]
    assert len(kidnaps) == 1
    assert 0.2 <= kidnaps[0].time_s / sc.scenario.duration_s <= 0.6
    assert sc.scenario.expect.get("histloc.recovered") is True


def test_intel_lab_uses_the_shipped_map(loaded: dict[str, tuple[LoadedScenario, GridMap]]) -> None:
    sc, grid = loaded["intel_lab"]
    assert sc.scenario.map.file == "../data/maps/intel_lab_gfs.yaml"
    assert (grid.width, grid.height) == (865, 789)


def test_smoke_is_short(loaded: dict[str, tuple[LoadedScenario, GridMap]]) -> None:
    sc, grid = loaded["smoke"]
    assert 30.0 <= sc.scenario.duration_s <= 60.0
    assert sc.map_path().resolve() == (DATA_DIR / "smoke.world").resolve()
    assert grid.size_m[0] * grid.size_m[1] <= 100.0


def test_symmetric_corridor_is_ambiguous(loaded: dict[str, tuple[LoadedScenario, GridMap]]) -> None:
    _sc, grid = loaded["symmetric_corridor"]
    np.testing.assert_array_equal(grid.occupancy, grid.occupancy[::-1, ::-1])  # half-turn symmetric


# ----------------------------------------------------------------------------------- broken scenarios

SMOKE_TEXT = (SCENARIO_DIR / "smoke.yaml").read_text()


def _edit(old: str, new: str) -> str:
    assert old in SMOKE_TEXT, old
    return SMOKE_TEXT.replace(old, new, 1)


def _line_col(text: str, needle: str, offset: int = 0) -> tuple[int, int]:
    idx = text.index(needle) + offset
    line = text.count("\n", 0, idx) + 1
    col = idx - (text.rfind("\n", 0, idx) + 1) + 1
    return line, col


def _broken_cases() -> list[tuple[str, str, str, tuple[int, int], str]]:
    """(id, text, field, (line, col), message part) of one broken copy of smoke.yaml per kind of error."""
    cases = []
    text = _edit("duration_s: 45\n", "duration_s: 45\ndurration_s: 45\n")
    cases.append(("unknown_key", text, "durration_s", _line_col(text, "durration_s"), "unknown key"))
    text = _edit("duration_s: 45\n", "duration_s: forty-five\n")
    cases.append(("wrong_type", text, "duration_s", _line_col(text, "forty-five"), "valid number"))
    text = _edit("start: {x_m: 1.5, y_m: 3.8, yaw_deg: 0}", "start: {x_m: 1.5, y_m: true, yaw_deg: 0}")
    cases.append(("wrong_type_nested", text, "start.y_m", _line_col(text, "true"), "valid number"))
    text = _edit("duration_s: 45\n", "duration_s: -3\n")
    cases.append(("out_of_range", text, "duration_s", _line_col(text, "-3"), "must be > 0"))
    text = _edit("seed: 1\n", "seed: 1\nrobot:\n  sonar:\n    beam_width_deg: -3\n")
    cases.append(("out_of_range_nested", text, "robot.sonar.beam_width_deg", _line_col(text, "-3"),
                  "must be > 0"))
    text = _edit("goals:\n", "goals: [\n")
    cases.append(("bad_yaml", text, "", _line_col(text, "  - {x_m: 8.5", 2), "invalid YAML"))
    text = _edit("file: ../data/smoke.world", "file: ../data/no_such.world")
    cases.append(("missing_map", text, "map.file", _line_col(text, "../data/no_such.world"), "not found"))
    text = _edit("schema_version: 1", "schema_version: 2")
    cases.append(("wrong_schema_version", text, "schema_version", _line_col(text, "2\n"), "1"))
    text = _edit("  - {x_m: 8.0, y_m: 1.5}", "  - {x_m: 4.0, y_m: 1.5}")
    cases.append(("goal_in_wall", text, "goals[1]", _line_col(text, "{x_m: 4.0"), "inside a wall"))
    return cases


BROKEN = _broken_cases()
LINE_RE = re.compile(r"^error: (?P<file>[^:]+):(?P<line>\d+):(?P<col>\d+): (?P<rest>.*)$")


@pytest.fixture()
def broken_dir(tmp_path: Path) -> Path:
    """A scenarios/ folder beside a data/ folder, as in the project, so ../data/smoke.world resolves."""
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "smoke.world").write_text((DATA_DIR / "smoke.world").read_text())
    (tmp_path / "scenarios").mkdir()
    return tmp_path / "scenarios"


def _check_line(stderr: str, path: Path, field: str, pos: tuple[int, int], part: str) -> None:
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    m = LINE_RE.match(lines[0])
    assert m, lines[0]
    assert m["file"] == str(path)
    assert (int(m["line"]), int(m["col"])) == pos, lines[0]
    if field:
        assert m["rest"].startswith(f"{field}: "), lines[0]
    assert part in m["rest"]
    assert "Traceback" not in stderr


@pytest.mark.parametrize(("kind", "text", "field", "pos", "part"), BROKEN, ids=[c[0] for c in BROKEN])
def test_broken_scenario_cli_runner(broken_dir: Path, kind: str, text: str, field: str, pos: tuple[int, int],
                                    part: str) -> None:
    path = broken_dir / f"{kind}.yaml"
    path.write_text(text)
    result = CliRunner().invoke(cli, ["validate", str(path)])
    assert result.exit_code == 2
    assert result.stdout == ""
    _check_line(result.stderr, path, field, pos, part)


@pytest.mark.parametrize(("kind", "text", "field", "pos", "part"), BROKEN, ids=[c[0] for c in BROKEN])
def test_broken_scenario_library_error(broken_dir: Path, kind: str, text: str, field: str,
                                       pos: tuple[int, int], part: str) -> None:
    path = broken_dir / f"{kind}.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        check_scenario_file(path)
    err = info.value
    assert (err.line, err.column) == pos
    assert (err.field or "") == field


def test_broken_scenarios_subprocess(broken_dir: Path) -> None:
    """The real entry point (``python -m histloc_cli``): one line per broken file, exit code 2."""
    paths = []
    for kind, text, *_rest in BROKEN:
        path = broken_dir / f"{kind}.yaml"
        path.write_text(text)
        paths.append(path)
    good = broken_dir / "good.yaml"
    good.write_text(SMOKE_TEXT)
    env = {**os.environ, "CI": "true"}
    proc = subprocess.run([sys.executable, "-m", "histloc_cli", "validate", str(good), *map(str, paths)],
                          capture_output=True, text=True, env=env, cwd=REPO_ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == len(BROKEN)
    for line, path, (_kind, _text, field, pos, part) in zip(lines, paths, BROKEN, strict=True):
        _check_line(line, path, field, pos, part)
    ok = subprocess.run([sys.executable, "-m", "histloc_cli", "validate", str(good)], capture_output=True,
                        text=True, env=env, cwd=REPO_ROOT, timeout=120)
    assert (ok.returncode, ok.stdout, ok.stderr) == (0, "", "")


def test_missing_scenario_file(runner: CliRunner, tmp_path: Path) -> None:
    result = runner.invoke(cli, ["validate", str(tmp_path / "nope.yaml")])
    assert result.exit_code == 2
    assert result.stderr == f"error: {tmp_path / 'nope.yaml'}: scenario not found\n"


def test_unknown_expect_metric(broken_dir: Path, runner: CliRunner) -> None:
    path = broken_dir / "expect.yaml"
    path.write_text(_edit("histloc.converged: true", "histloc.convergd: true"))
    result = runner.invoke(cli, ["validate", str(path)])
    assert result.exit_code == 2
    line = _line_col(path.read_text(), "histloc.convergd")[0]
    assert result.stderr.startswith(f"error: {path}:{line}: expect.histloc.convergd: unknown metric")
    assert "did you mean 'histloc.converged'" in result.stderr


def test_broken_world_file_is_reported(broken_dir: Path, runner: CliRunner) -> None:
    world = broken_dir.parent / "data" / "smoke.world"
    world.write_text(world.read_text().replace("pillar 6.5 4.3 0.2", "pillar 6.5 4.3"))
    path = broken_dir / "ok.yaml"
    path.write_text(SMOKE_TEXT)
    result = runner.invoke(cli, ["validate", str(path)])
    assert result.exit_code == 2
    assert re.fullmatch(r"error: .*smoke\.world:\d+: pillar takes 3 numbers, got 2\n", result.stderr)


# ---------------------------------------------------------------------------------------- docs in sync


def test_json_schema_file_is_current() -> None:
    committed = json.loads((REPO_ROOT / "docs" / "scenario.schema.json").read_text())
    assert committed == scenario_json_schema(), "run `make schema`"


def test_scenario_reference_is_current() -> None:
    from histloc_cli.cli.schema import schema_markdown

    assert (REPO_ROOT / "docs" / "scenarios.md").read_text() == schema_markdown(), "run `make schema`"


def test_scenario_reference_covers_every_field() -> None:
    from histloc_cli.cli.scenario_doc import iter_rows
    from histloc_cli.scenario import Scenario

    rows = list(iter_rows(Scenario))
    doc = (REPO_ROOT / "docs" / "scenarios.md").read_text()
    for row in rows:
        assert f"| `{row.path}` |" in doc
        assert row.description, f"{row.path} has no description"
        if row.path.rsplit(".", 1)[-1].endswith(("_m", "_deg", "_s", "_hz", "_mps", "_dps")):
            assert row.unit, row.path
    paths = {r.path for r in rows}
    assert {"robot.sonar.beam_width_deg", "noise.compass.disturbances[].deflection_deg", "events[].to.x_m",
            "noise.odometry.actual.ed"} <= paths
    # nested defaults are the real ones, not the class defaults
    ed = next(r for r in rows if r.path == "noise.odometry.actual.ed")
    assert ed.default == "`1.004`"
