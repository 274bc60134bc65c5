"""``histloc map from-log`` (histloc_cli.recorded.mapping): the traversal kernel against its naive twin,
a synthetic room mapped, the command end to end."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from naive_recorded import flaser_line, naive_count_beams, odom_line

from histloc_cli.cli.main import cli
from histloc_cli.maps import FREE, OCCUPIED, load_map
from histloc_cli.recorded.mapping import classify, count_beams, map_from_carmen, occupied_agreement


@pytest.mark.parametrize("seed", range(6))
def test_traversal_kernel_matches_naive_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 300
    x0, y0 = rng.uniform(-1.0, 4.0, n), rng.uniform(-1.0, 3.0, n)
    length = rng.exponential(1.0, n) * (1 if seed % 2 else 3)
    ang = rng.uniform(-math.pi, math.pi, n)
    x1, y1 = x0 + length * np.cos(ang), y0 + length * np.sin(ang)
    kw = {"origin_x_m": -0.37, "origin_y_m": -0.21, "resolution_m": 0.1 + 0.05 * seed, "shape": (31, 43)}
    free, occ = count_beams(x0, y0, x1, y1, **kw)  # type: ignore[arg-type]
    nfree, nocc = naive_count_beams(x0, y0, x1, y1, **kw)  # type: ignore[arg-type]
    assert np.array_equal(occ, nocc)
    assert np.array_equal(free, nfree)
    assert free.sum() > 0


def test_axis_aligned_and_degenerate_beams() -> None:
    kw = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 1.0, "shape": (3, 5)}
    x0 = np.array([0.5, 0.5, 2.5])
    y0 = np.array([0.5, 0.5, 2.5])
    x1 = np.array([4.5, 0.5, 2.7])  # along +x; along +y; inside one cell
    y1 = np.array([0.5, 2.5, 2.6])
    free, occ = count_beams(x0, y0, x1, y1, **kw)  # type: ignore[arg-type]
    assert free[0].tolist() == [2, 1, 1, 1, 0]  # start cell crossed by two beams
    assert free[:, 0].tolist() == [2, 1, 0]
    assert occ[0, 4] == 1 and occ[2, 0] == 1 and occ[2, 2] == 1 and free[2, 2] == 0


def test_classify_thresholds() -> None:
    free = np.array([[10, 0, 3, 0]], dtype=np.int32)
    occ = np.array([[0, 5, 1, 0]], dtype=np.int32)
    g = classify(free, occ, occupied_thresh=0.25, free_thresh=0.1)
    assert g.tolist() == [[FREE, OCCUPIED, -1, -1]]  # p = 0, 1, 0.25 (neither), never seen


def _room_log(tmp: Path, *, with_offset: bool = False) -> Path:
    """A 6 x 4 m room (walls at x = 0, 6 and y = 0, 4) scanned by a 180-beam laser from poses in it."""
    lines = ["PARAM robot_frontlaser_offset 0.0 nohost 0"]
    poses = [(1.5, 1.0, 0.3), (3.0, 2.0, 1.2), (4.5, 3.0, -2.5), (2.0, 3.0, -1.0), (5.0, 1.0, 2.8)]
    beams = np.radians(np.arange(-90, 90, 1.0))
    for k, (x, y, th) in enumerate(poses):
        ang = th + beams
        c, s = np.cos(ang), np.sin(ang)
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(c > 0, (6.0 - x) / c, np.where(c < 0, -x / c, np.inf))
            ty = np.where(s > 0, (4.0 - y) / s, np.where(s < 0, -y / s, np.inf))
        r = np.minimum(tx, ty)
        stamp = f"{100 + k}.123456"
        lines.append(odom_line(x, y, th, stamp))
        lines.append(flaser_line(r, (x, y, th), (x, y, th), stamp))
    p = tmp / "room-corrected.log"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_synthetic_room_has_walls_where_expected(tmp_path: Path) -> None:
    grid = map_from_carmen(_room_log(tmp_path), resolution_m=0.1, margin_m=0.5)
    occ = grid.occupancy == OCCUPIED
    ys, xs = np.nonzero(occ)
    wx = grid.origin_x_m + (xs + 0.5) * grid.resolution_m
    wy = grid.origin_y_m + (ys + 0.5) * grid.resolution_m
    # every occupied cell touches a wall (within one cell)
    d = np.minimum.reduce([np.abs(wx), np.abs(wx - 6.0), np.abs(wy), np.abs(wy - 4.0)])
    assert occ.sum() > 150 and np.all(d <= grid.resolution_m + 1e-9)
    # the inside is free
    r, c = grid.world_to_cell(3.0, 2.0)
    assert grid.occupancy[r, c] == FREE
    r, c = grid.world_to_cell(5.5, 3.5)
    assert grid.occupancy[r, c] == FREE


def test_map_from_log_cli_writes_map_server_pair(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    log = _room_log(tmp_path)
    out = tmp_path / "maps" / "room.yaml"
    res = runner.invoke(cli, ["map", "from-log", str(log), "-o", str(out), "--resolution", "0.1"])
    assert res.exit_code == 0, res.output
    assert out.is_file() and out.with_suffix(".pgm").is_file()
    back = load_map(out)
    direct = map_from_carmen(log, resolution_m=0.1, name="room")
    assert np.array_equal(back.occupancy, direct.occupancy)
    assert occupied_agreement(back, direct, tolerance_cells=0) == (1.0, 1.0)
    bad = runner.invoke(
        cli, ["map", "from-log", str(log), "-o", str(tmp_path / "r.yaml"), "--resolution", "-1"]
    )
    assert bad.exit_code == 2 and bad.output.startswith("error: ")


def test_occupied_agreement_tolerance() -> None:
    from histloc_cli.maps import GridMap

    a = np.full((10, 10), FREE, dtype=np.int8)
    a[5, 3] = OCCUPIED
    b = np.full((10, 10), FREE, dtype=np.int8)
    b[5, 4] = OCCUPIED
    ga, gb = GridMap(a, 0.1, 0.0, 0.0), GridMap(b, 0.1, 0.0, 0.0)
    assert occupied_agreement(ga, gb, tolerance_cells=0) == (0.0, 0.0)
    assert occupied_agreement(ga, gb, tolerance_cells=1) == (1.0, 1.0)
