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
