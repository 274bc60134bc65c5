"""The hybrid map's node histograms built in chunks (for a progress line) equal one kernel call."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from histloc_cli.localize import hybrid_map as hm
from histloc_cli.maps import load_world

ROOT = Path(__file__).resolve().parent.parent


def _params() -> hm.HybridMapParams:
    return hm.HybridMapParams(resolution_m=0.1, size_cells=30, pad_cells=6, node_spacing_m=0.5,
                              node_clearance_m=0.3, visibility_rays=90, range_max_m=3.0)


def test_chunked_build_equals_one_kernel_call(monkeypatch: pytest.MonkeyPatch) -> None:
    grid = load_world(ROOT / "data" / "smoke.world")
    params = _params()
    monkeypatch.setattr(hm, "BUILD_CHUNK_NODES", 37)  # many chunks, the last one short
    chunked = hm.build_hybrid_map_from_params(grid, params, use_cache=False)
    n = chunked.node_cell.shape[0]
    assert n > 3 * 37
    length = params.size_cells + 2 * params.pad_cells
    hx = np.zeros((length, 3, n), dtype=np.int16)
    hy = np.zeros((length, 3, n), dtype=np.int16)
    hm._node_histograms(np.ascontiguousarray(chunked.occupancy), chunked.node_cell, params.size_cells,
                        params.pad_cells, params.visibility_rays, params.range_max_m / params.resolution_m,
                        params.through_unknown, params.unknown_credit_occupied, params.unknown_credit_free,
                        hx, hy)
    assert np.array_equal(chunked.hx, hx) and np.array_equal(chunked.hy, hy)
    assert chunked.hx.any()  # the windows saw walls: the comparison is not between two zero arrays


def test_build_progress_is_silent_off_a_terminal(capsys: pytest.CaptureFixture[str],
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HISTLOC_COMPILE_NOTICE", "1")
    report = hm._BuildProgress(10)  # pytest's stderr is not a terminal
    report(5)
    report.done()
    assert capsys.readouterr().err == ""


def test_unknown_credit_adds_the_same_count_to_o_and_e_near_the_unknown_stairwell_only() -> None:
    """paper_office's stairwell is unknown to the map (``unknown 7.2 18.2 10.8 23.8``) behind a door at
    (7, 19). With both unknown credits 1 the node in the
    corridor in front of that door expects O and E counts larger by the same amount (the room's cells it
    can reach through the door); its U counts, and every count of a node far from any unknown cell, stay
    as with credit 0."""
    grid = load_world(ROOT / "data" / "paper_office.world")
    stop = hm.HybridMapParams(resolution_m=0.1, size_cells=40, pad_cells=6, node_spacing_m=1.0,
                              node_clearance_m=0.3, visibility_rays=180, range_max_m=5.0)
    through = hm.HybridMapParams(**{**stop.__dict__, "through_unknown": True})
    plain = hm.build_hybrid_map_from_params(grid, through, use_cache=False)
    credited = hm.build_hybrid_map_from_params(grid, hm.HybridMapParams(
        **{**through.__dict__, "unknown_credit_occupied": 1.0, "unknown_credit_free": 1.0}), use_cache=False)
    stopped = hm.build_hybrid_map_from_params(grid, stop, use_cache=False)
    assert np.array_equal(plain.node_xy_m, credited.node_xy_m)
    for a, b in ((plain.hx, credited.hx), (plain.hy, credited.hy)):
        extra = b.astype(np.int32) - a.astype(np.int32)
        assert (extra[:, 2] == 0).all()  # U unchanged
        assert (extra[:, 0] == extra[:, 1]).all() and (extra[:, 0] >= 0).all()
    door = plain.nearest_node(6.0, 19.0)
    hall = plain.nearest_node(2.5, 6.0)
    assert (credited.hx[:, 1, door] - plain.hx[:, 1, door]).sum() > 50  # cells of the stairwell
    for h in (credited, stopped):
        assert np.array_equal(h.hx[:, :, hall], plain.hx[:, :, hall])
        assert np.array_equal(h.hy[:, :, hall], plain.hy[:, :, hall])
