"""Issue 11, bad input where it enters: scenarios, localizer configs, maps and worlds, caches.

Every case the issue lists for these files, each asserting one clear ``error:`` line (exit 2) or the
correct result; no case may crash the compiled kernels or be accepted silently.
"""

from __future__ import annotations

import io
import json
import math
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
import zstandard
from click.testing import CliRunner
from conftest import DATA_DIR, SCENARIO_DIR

from histloc_cli.batch import cache as c
from histloc_cli.cli.main import cli
from histloc_cli.errors import ConfigError, MapError, ScenarioError
from histloc_cli.localize.config import parse_localizer_config
from histloc_cli.maps import MAX_MAP_CELLS, GridMap, load_map, parse_world, save_map_server
from histloc_cli.scenario import load_scenario, parse_scenario, simulation_memory_bytes
from histloc_cli.yamlio import yaml_loader

SMOKE_TEXT = (SCENARIO_DIR / "smoke.yaml").read_text().replace(
    "../data/smoke.world", str(DATA_DIR / "smoke.world")
)


def _with(extra: str, text: str = SMOKE_TEXT) -> str:
    """The smoke scenario with ``extra`` YAML lines appended at the top level."""
    return text + "\n" + extra + "\n"


def _validate(runner: CliRunner, tmp_path: Path, text: str) -> tuple[int, str]:
    path = tmp_path / "s.yaml"
    path.write_text(text)
    result = runner.invoke(cli, ["validate", str(path)])
    return result.exit_code, result.stderr


def _one_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


# ------------------------------------------------------------------------------------------ scenarios

NON_FINITE_SCENARIOS = [
    ("start.yaw_deg", SMOKE_TEXT.replace("yaw_deg: 0}", "yaw_deg: .nan}")),
    ("start.yaw_deg", SMOKE_TEXT.replace("yaw_deg: 0}", "yaw_deg: .inf}")),
    ("start.yaw_deg", SMOKE_TEXT.replace("yaw_deg: 0}", "yaw_deg: -.inf}")),
    ("noise.compass.bias_deg", _with("noise: {compass: {bias_deg: .nan}}")),
    ("robot.sonar.transducers[0].yaw_deg",
     _with("robot: {sonar: {transducers: [{x_m: 0.1, y_m: 0.0, yaw_deg: .nan}]}}")),
    ("events[0].to.yaw_deg",
     _with("events: [{type: kidnap, time_s: 10, to: {x_m: 8.5, y_m: 3.8, yaw_deg: .nan}}]")),
    ("goals[1].x_m", SMOKE_TEXT.replace("{x_m: 8.0, y_m: 1.5}", "{x_m: .nan, y_m: 1.5}")),
    ("robot.radius_m", _with("robot: {radius_m: .inf}")),
]


@pytest.mark.parametrize(("field", "text"), NON_FINITE_SCENARIOS)
def test_non_finite_scenario_numbers_are_refused(runner: CliRunner, tmp_path: Path, field: str,
                                                 text: str) -> None:
    """NaN / inf in any float (a NaN yaw crashed the simulator's compiled kernel with SIGSEGV)."""
    code, stderr = _validate(runner, tmp_path, text)
    line = _one_error(stderr)
    assert code == 2
    assert f": {field}: must be a finite number, got" in line, line


def test_yaml_12_floats_are_numbers() -> None:
    """``1e9`` without a dot (YAML 1.1 reads a string) is the number users mean."""
    sc = parse_scenario(SMOKE_TEXT.replace("duration_s: 45", "duration_s: 4.5e1"))
    assert sc.duration_s == 45.0
    sc = parse_scenario(SMOKE_TEXT.replace("{x_m: 1.5, y_m: 3.8,", "{x_m: 15e-1, y_m: 3.8,"))
    assert sc.start.x_m == 1.5
    with pytest.raises(ScenarioError, match=r"duration_s: must be <= 86400.0, got 1000000000.0"):
        parse_scenario(SMOKE_TEXT.replace("duration_s: 45", "duration_s: 1e9"))
    # a version-like string stays a string
    assert yaml.load("v: 1.2.3", Loader=yaml_loader())["v"] == "1.2.3"  # noqa: S506
    assert yaml.load("v: 1e3", Loader=yaml_loader())["v"] == 1000.0  # noqa: S506


def test_duplicate_key_is_refused_with_its_line(runner: CliRunner, tmp_path: Path) -> None:
    text = SMOKE_TEXT.replace("duration_s: 45", "duration_s: 45\nduration_s: 30")
    code, stderr = _validate(runner, tmp_path, text)
    line = _one_error(stderr)
    lineno = text.splitlines().index("duration_s: 30") + 1
    assert code == 2 and f"s.yaml:{lineno}:1: duplicate key 'duration_s'" in line
    nested = _with("robot: {radius_m: 0.2, radius_m: 0.3}")
    code, stderr = _validate(runner, tmp_path, nested)
    assert code == 2 and "duplicate key 'radius_m'" in _one_error(stderr)


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("robot: {sonar: {firing_period_s: 1.0e-9}}", "robot.sonar.firing_period_s"),
        ("robot: {compass: {rate_hz: 1.0e+9}}", "robot.compass.rate_hz"),
        ("rates: {physics_hz: 1e8}", "rates.physics_hz"),
    ],
)
def test_memory_caps_before_allocating(runner: CliRunner, tmp_path: Path, extra: str, field: str) -> None:
    code, stderr = _validate(runner, tmp_path, _with(extra))
    line = _one_error(stderr)
    assert code == 2
    assert f": {field}: with duration_s = 45 s" in line
    assert "GiB of memory, more than the cap of 4 GiB" in line


def test_memory_estimate_of_the_shipped_scenarios_is_small() -> None:
    for path in sorted(SCENARIO_DIR.glob("*.yaml")):
        total, _ = simulation_memory_bytes(load_scenario(path).scenario)
        assert total < 2**30, path


# ---------------------------------------------------------------------------------- localizer config


@pytest.mark.parametrize(
    ("text", "field", "message"),
    [
        ("update_period_s: 1e-9", "update_period_s", "must be >= 0.001"),
        ("update_period_s: .nan", "update_period_s", "must be a finite number"),
        ("imm: {p_stay: .inf}", "imm.p_stay", "must be a finite number"),
        ("local_grid: {resolution_m: .nan}", "local_grid.resolution_m", "must be a finite number"),
    ],
)
def test_localizer_config_numbers(text: str, field: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_localizer_config(text, file="loc.yaml")
    assert "loc.yaml:1:" in str(info.value) and f"{field}: {message}" in str(info.value)


def test_localizer_config_typo_points_to_the_localizer_docs() -> None:
    with pytest.raises(ConfigError) as info:
        parse_localizer_config("update_perod_s: 0.3", file="loc.yaml")
    assert "docs/localizer.md" in str(info.value) and "scenario" not in str(info.value)
    with pytest.raises(ScenarioError) as sinfo:
        parse_scenario(_with("robott: {}"))
    assert "docs/scenarios.md" in str(sinfo.value)


# ---------------------------------------------------------------------------------------------- maps


def _map_yaml(folder: Path, image: str, **fields: object) -> Path:
    meta = {"image": image, "resolution": 0.05, "origin": [0.0, 0.0, 0.0], **fields}
    path = folder / "m.yaml"
    path.write_text(yaml.safe_dump(meta))
    return path


def _png_header(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr


@pytest.mark.parametrize(
    ("image", "data", "message"),
    [
        ("a.pgm", b"P5\n-1 5\n255\n" + bytes(4800 * 5), "width and height must be > 0 cells, got -1 x 5"),
        ("a.pgm", b"P5\n-200 -120\n255\n" + bytes(100), "got -200 x -120"),
        ("a.pgm", b"P2\n2 2\n255\n1 2 x 4\n", "P2 PGM pixel 'x' is not a number"),
        ("a.pgm", b"P2\n2 2\n255\n1 2 3 999\n", "P2 PGM pixel values must lie in 0..255"),
        ("a.pgm", b"P5\n20000 20000\n255\n" + bytes(16), f"larger than the cap of {MAX_MAP_CELLS:,} cells"),
        ("a.pgm", b"P5\n4 4\n255\n" + bytes(7), "PGM has 7 pixels, expected 16"),
        ("a.pgm", b"P5\n4 4\n0\n" + bytes(16), "PGM maxval 0 out of range"),
        ("a.png", _png_header(10, 10) + b"\0\0\0\0" + b"junk" * 20, "cannot decode PNG"),
        ("a.png", _png_header(30000, 30000), "larger than the cap"),
        ("a.png", b"\x89PNG\r\n\x1a\n", "truncated PNG header"),
    ],
)
def test_bad_images(tmp_path: Path, image: str, data: bytes, message: str) -> None:
    (tmp_path / image).write_bytes(data)
    with pytest.raises(MapError) as info:
        load_map(_map_yaml(tmp_path, image))
    assert message in str(info.value)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"resolution": 1e300}, "resolution: must be a finite number in [0.001, 1000] m/cell, got 1e+300"),
        ({"resolution": float("inf")}, "got inf"),
        ({"resolution": float("nan")}, "got nan"),
        ({"resolution": "abc"}, "resolution: must be a number"),
        ({"origin": [0.0, float("nan"), 0.0]}, "origin: must be finite"),
        ({"origin": "here"}, "origin: expected [x, y, yaw]"),
        ({"occupied_thresh": 0.1, "free_thresh": 0.9}, "0 <= free_thresh < occupied_thresh <= 1"),
        ({"occupied_thresh": float("nan")}, "occupied_thresh nan"),
        ({"free_thresh": -0.5}, "free_thresh -0.5"),
    ],
)
def test_bad_map_yaml_values(tmp_path: Path, fields: dict[str, object], message: str) -> None:
    (tmp_path / "a.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes([254] * 16))
    with pytest.raises(MapError) as info:
        load_map(_map_yaml(tmp_path, "a.pgm", **fields))
    assert message in str(info.value)


def test_map_yaml_duplicate_key_and_yaml12_floats(tmp_path: Path) -> None:
    (tmp_path / "a.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes([254] * 16))
    path = tmp_path / "m.yaml"
    path.write_text("image: a.pgm\nresolution: 5e-2\norigin: [0, 0, 0]\n")
    assert load_map(path).resolution_m == 0.05
    path.write_text("image: a.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nresolution: 0.1\n")
    with pytest.raises(MapError, match="m.yaml:4: duplicate key 'resolution'"):
        load_map(path)


def test_the_checks_keep_good_maps_identical(tmp_path: Path) -> None:
    grid = load_map(DATA_DIR / "smoke.world")
    save_map_server(grid, tmp_path / "smoke.yaml")
    again = load_map(tmp_path / "smoke.yaml")
    assert np.array_equal(again.occupancy, grid.occupancy) and again.resolution_m == grid.resolution_m


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("histloc-world 1\nsize inf 6\n", "2: size: arguments must be finite numbers"),
        ("histloc-world 1\nsize 10 6\npillar 5 3 1e300\n", "3: pillar: arguments must be finite numbers"),
        ("histloc-world 1\nsize 10 6\nwall 0 0 nan 1\n", "3: wall: arguments must be finite numbers"),
        ("histloc-world 1\nsize 10 6\nresolution 1e-300\n", "3: resolution: must be a finite number"),
        ("histloc-world 1\nsize 1e6 1e6\n", "larger than the cap"),
        ("histloc-world 1\nsize 0.01 6\nresolution 0.05\n", "less than one cell"),
    ],
)
def test_bad_worlds(text: str, message: str) -> None:
    with pytest.raises(MapError) as info:
        parse_world(text, file="w.world")
    assert message in str(info.value)


def test_binary_world(tmp_path: Path) -> None:
    path = tmp_path / "b.world"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(MapError, match="not a text world file"):
        load_map(path)
    path.write_bytes(b"histloc-world 1\nsize 10 6\n\0\0\0")
    with pytest.raises(MapError, match="NUL bytes"):
        load_map(path)


# --------------------------------------------------------------------------------------------- caches


def test_result_cache_entry_edited_is_a_miss(tmp_path: Path) -> None:
    """An edited entry (RMSE 1e-6, converged false) was the result: now its checksum fails."""
    cache = c.ResultCache(tmp_path / "cache")
    inputs = c.CaseKeyInputs("a" * 64, "b" * 64, 3, "c" * 64, "0.1", "d" * 64, "m:f")
    key = inputs.key()
    path = cache.put(key, inputs=inputs, metrics={"histloc": {"position_rmse_m": 0.12, "converged": True}},
                     elapsed_s=1.0)
    assert cache.get(key) is not None
    entry = json.loads(path.read_text())
    entry["metrics"]["histloc"]["position_rmse_m"] = 1e-6
    entry["metrics"]["histloc"]["converged"] = False
    path.write_text(json.dumps(entry, indent=1))
    assert cache.get(key) is None
    del entry["checksum"]  # an entry of the old format (no checksum) is recomputed as well
    path.write_text(json.dumps(entry))
    assert cache.get(key) is None


def _small_grid() -> GridMap:
    return parse_world("histloc-world 1\nsize 6 4\nresolution 0.05\nborder 0.1\nbox 2 1 2.5 1.5\n",
                       name="tiny")


def _rewrite_zip(path: Path, edit: dict[str, np.ndarray], *, fix_checksum: bool) -> None:
    from histloc_cli.localize import hybrid_map as hm

    zd, zc = zstandard.ZstdDecompressor(), zstandard.ZstdCompressor(level=3)
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read("meta.json"))
        arrays = {n: np.load(io.BytesIO(zd.decompress(zf.read(f"{n}.npy.zst")))) for n in hm._ARRAYS}
    arrays.update(edit)
    if fix_checksum:
        meta["checksum"] = hm._content_checksum(arrays, meta)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for n in hm._ARRAYS:
            b = io.BytesIO()
            np.save(b, arrays[n])
            zf.writestr(f"{n}.npy.zst", zc.compress(b.getvalue()))
        zf.writestr("meta.json", json.dumps(meta))
    path.write_bytes(buf.getvalue())


@pytest.mark.parametrize("fix_checksum", [False, True])
def test_hybrid_map_cache_damage_is_rebuilt(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            fix_checksum: bool) -> None:
    """Zeroed histograms (an 8 m error) and an out-of-range lattice_index (a segfault) in the cache: the
    checksum catches an edit, the range checks catch a file written wrong with a valid checksum."""
    from histloc_cli.localize import LocalizerConfig, build_hybrid_map
    from histloc_cli.localize.hybrid_map import cache_path

    monkeypatch.setenv("HISTLOC_CACHE", str(tmp_path / "cache"))
    grid = _small_grid()
    cfg = LocalizerConfig()
    fresh = build_hybrid_map(grid, cfg, range_max_m=5.0, use_cache=True)
    path = cache_path(fresh.key)
    assert path.is_file()
    assert np.array_equal(build_hybrid_map(grid, cfg, range_max_m=5.0, use_cache=True).hx, fresh.hx)
    bad_lattice = fresh.lattice_index.copy()
    bad_lattice.flat[0] = 10**6
    for edit in ({"hx": np.zeros_like(fresh.hx)}, {"lattice_index": bad_lattice}):
        _rewrite_zip(path, edit, fix_checksum=fix_checksum)
        if "hx" in edit and fix_checksum:
            continue  # a validly checksummed file of zero histograms is indistinguishable from a real one
        again = build_hybrid_map(grid, cfg, range_max_m=5.0, use_cache=True)
        assert np.array_equal(again.hx, fresh.hx) and np.array_equal(again.lattice_index, fresh.lattice_index)
        assert int(again.lattice_index.max()) < again.n_nodes
        # and the rebuilt entry replaced the damaged one
        assert np.array_equal(build_hybrid_map(grid, cfg, range_max_m=5.0, use_cache=True).hx, fresh.hx)


def test_finite_sizes_of_a_tiny_map_are_consistent() -> None:
    grid = _small_grid()
    assert grid.occupancy.shape == (80, 120) and math.isclose(grid.resolution_m, 0.05)


@pytest.mark.parametrize(
    ("extra", "field", "message"),
    [
        ("navigation: {lookahead_m: 1.0e+300}", "navigation.lookahead_m", "must be <= 100"),
        ("navigation: {resolution_m: 1.0e-9}", "navigation.resolution_m", "must be >= 0.01"),
        ("rates: {odom_hz: 1.0e-300}", "rates.odom_hz", "must be >= 0.001"),
        ("robot: {sonar: {firing_period_s: 1.0e+300}}", "robot.sonar.firing_period_s", "must be <= 1000"),
        ("robot: {radius_m: 1.0e+12}", "robot.radius_m", "must be within +-1e+09"),
    ],
)
def test_ranges_found_by_the_fuzz_suite(runner: CliRunner, tmp_path: Path, extra: str, field: str,
                                        message: str) -> None:
    """Each was a traceback (an integer overflow, an array larger than memory, a NaN sample period)."""
    code, stderr = _validate(runner, tmp_path, _with(extra))
    assert code == 2 and f": {field}: {message}" in _one_error(stderr), stderr


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("update_period_s: 1.0e+300", "update_period_s: must be <= 3600"),
        ("imm: {models: [{name: a, sigma_floor_m: 1.0e+300, sigma_per_m: 0.1}, "
         "{name: b, sigma_floor_m: 0.1, sigma_per_m: 0.1}]}", "must be <= 1000000"),
        ("imm: {measurement_sigma_m: 1.0e-300}", "imm.measurement_sigma_m: must be >= 1e-06"),
        ("orientation: {sectors: 720}", "orientation.sectors: must be <= 360"),
    ],
)
def test_config_ranges_found_by_the_fuzz_suite(text: str, message: str) -> None:
    """Each gave a traceback or NaN estimates (a singular covariance) before."""
    with pytest.raises(ConfigError) as info:
        parse_localizer_config(text, file="loc.yaml")
    assert message in str(info.value)


def test_unwritable_hybrid_map_cache_only_costs_time(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from histloc_cli.errors import OutputError
    from histloc_cli.localize import LocalizerConfig, build_hybrid_map

    def full(path: object, _data: bytes) -> None:
        raise OutputError("could not write: No space left on device", file=str(path))

    monkeypatch.setenv("HISTLOC_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr("histloc_cli.localize.hybrid_map.atomic_write_bytes", full)
    hmap = build_hybrid_map(_small_grid(), LocalizerConfig(), range_max_m=5.0, use_cache=True)
    assert hmap.n_nodes > 0
