"""Recorded cases for ``histloc regress``: an imported recording, cut into one window per seed.

A recorded scenario (``recorded:`` block, :class:`histloc_cli.scenario.RecordedSource`) names a raw CARMEN
log with its corrected twin, or an already imported MCAP. :func:`imported_log` imports the CARMEN log
once and caches the MCAP under ``CACHE/recorded/KEY.mcap``, ``KEY`` the sha256 of the inputs' sha256, the
import options, the importer and histloc versions (:func:`import_key`), so the seeds of a batch, and later
batches, do not import again. :func:`window_bounds` turns a seed into the replayed window: it starts
``start_offsets_s[seed % len]`` after the first ground-truth pose, or, without offsets, at an offset drawn
uniformly from the seed (``numpy.random.default_rng(seed)``) over the truth's span that leaves a whole
window; the window lasts ``duration_s`` (the whole truth span if shorter). :func:`write_window` writes the
messages inside it, with the scenario's map as ``/map``: the localizer sees a log that starts there and
knows nothing else of the start.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from histloc_cli import __version__
from histloc_cli.errors import InputError
from histloc_cli.maps import GridMap
from histloc_cli.recorded import IMPORTER_VERSION
from histloc_cli.recorded.importer import file_sha256, import_carmen
from histloc_cli.recorded.writer import RecordedLog, load_recorded, window, write_recorded

CACHE_SUBDIR = "recorded"


def import_key(*, carmen: Path, truth: Path | None, sonar_from_laser: bool) -> str:
    """Cache key of one import: sha256 over the inputs' sha256, the options and the versions."""
    doc = {
        "importer_version": IMPORTER_VERSION,
        "histloc_version": __version__,
        "carmen_sha256": file_sha256(carmen),
        "truth_sha256": file_sha256(truth) if truth is not None else None,
        "sonar_from_laser": bool(sonar_from_laser),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def imported_log(
    *,
    carmen: Path,
    truth: Path | None,
    sonar_from_laser: bool,
    cache_dir: Path | None,
    scratch_dir: Path,
) -> Path:
    """The imported MCAP of ``carmen`` (+ ``truth``): from the cache when there, else imported (and cached
    when ``cache_dir`` is given, else written into ``scratch_dir``)."""
    key = import_key(carmen=carmen, truth=truth, sonar_from_laser=sonar_from_laser)
    if cache_dir is not None:
        target = cache_dir / CACHE_SUBDIR / f"{key}.mcap"
        if target.is_file():
            return target
        target.parent.mkdir(parents=True, exist_ok=True)
    else:
        target = scratch_dir / f"import-{key[:16]}.mcap"
    log, _summary = import_carmen(carmen, truth_path=truth, sonar_from_laser=sonar_from_laser)
    write_recorded(log, target)  # atomic: concurrent workers importing the same log write the same bytes
    return target


def window_bounds(
    log: RecordedLog, *, seed: int, duration_s: float, start_offsets_s: list[float] | None
) -> tuple[int, int, float]:
    """``(start_ns, end_ns, offset_s)`` of the window seed ``seed`` replays (module docstring)."""
    if log.gt_t_ns.size < 2:
        raise InputError("the recorded log has no ground truth (/ground_truth/pose) to evaluate against")
    g0, g1 = int(log.gt_t_ns.min()), int(log.gt_t_ns.max())
    span_s = (g1 - g0) / 1e9
    room_s = max(span_s - duration_s, 0.0)
    if start_offsets_s:
        offset_s = float(start_offsets_s[seed % len(start_offsets_s)])
        if offset_s > room_s + 1e-9:
            raise InputError(
                f"start offset {offset_s:g} s leaves less than duration_s = {duration_s:g} s of the "
                f"{span_s:.1f} s of ground truth",
                field="recorded.start_offsets_s",
            )
    else:
        offset_s = float(np.random.default_rng(seed).uniform(0.0, room_s)) if room_s > 0 else 0.0
    start = g0 + int(round(offset_s * 1e9))
    end = min(start + int(round(duration_s * 1e9)), g1)
    return start, end, offset_s


def write_window(
    log: RecordedLog,
    path: Path,
    *,
    start_ns: int,
    end_ns: int,
    grid: GridMap | None,
    metadata: dict[str, str],
) -> RecordedLog:
    """Write the part of ``log`` inside ``[start_ns, end_ns]`` (with ``grid`` as ``/map``) to ``path``."""
    part = window(log, start_ns, end_ns, metadata=metadata)
    if grid is not None:
        part.grid = grid
    write_recorded(part, path)
    return part


def replay_window(
    *,
    carmen: Path | None,
    truth: Path | None,
    log_path: Path | None,
    sonar_from_laser: bool,
    seed: int,
    duration_s: float,
    start_offsets_s: list[float] | None,
    grid: GridMap,
    out_path: Path,
    cache_dir: Path | None,
) -> dict[str, float | str]:
    """Import (or reuse) the recording, cut seed ``seed``'s window into ``out_path``; returns what was
    replayed (``source``, ``start_offset_s``, ``window_s``) for the case's metrics."""
    if log_path is None:
        if carmen is None:
            raise InputError("a recorded case needs carmen: or log:", field="recorded")
        log_path = imported_log(
            carmen=carmen,
            truth=truth,
            sonar_from_laser=sonar_from_laser,
            cache_dir=cache_dir,
            scratch_dir=out_path.parent,
        )
        source = carmen.name
    else:
        source = log_path.name
    log = load_recorded(log_path)
    start, end, offset_s = window_bounds(
        log, seed=seed, duration_s=duration_s, start_offsets_s=start_offsets_s
    )
    window_s = (end - start) / 1e9
    if not math.isfinite(window_s) or window_s <= 0:
        raise InputError("the replayed window is empty", field="duration_s")
    write_window(
        log,
        out_path,
        start_ns=start,
        end_ns=end,
        grid=grid,
        metadata={"window_start_offset_s": repr(offset_s), "window_s": repr(window_s), "seed": str(seed)},
    )
    return {"source": source, "start_offset_s": offset_s, "window_s": window_s}
