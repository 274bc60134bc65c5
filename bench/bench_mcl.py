"""MCL update cost: 5 000 particles and 60 laser beams on a real map, and how it grows with the particles.

One update is what :mod:`histloc_cli.localize.mcl.filter` does per filter step: motion sample (Table 5.6),
likelihood field of the beams, weight normalization and w_slow / w_fast, KLD resampling (here on every
update, the worst case; the filter resamples only when the effective sample size falls), and the estimate
(clusters, covariance). Particles: a cloud of std 0.5 m / 15 deg around free cells of the Intel lab map;
beams: 60 over 360 deg, ranges ray cast from the true pose (the map's own obstacles). Medians over
``REPEATS`` updates after a warm-up, CPU time of the one thread doing the work (``time.thread_time``, as
``/diagnostics`` reports it; on this shared machine wall time also counts other people's processes),
numba cache warm.

Run: ``NUMBA_CACHE_DIR=... .venv/bin/python bench/bench_mcl.py`` (prints one line per measurement).
Target (the issue): the update with 5 000 particles and 60 laser beams <= 2 ms on one core.
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np

from histloc_cli.localize.hybrid_map import _ray_distance
from histloc_cli.localize.mcl.config import MclConfig, RangeModelConfig, SensorModel
from histloc_cli.localize.mcl.filter import _estimate, _FreeSpace, _Model, _resample
from histloc_cli.localize.mcl.motion import sample_motion_odometry
from histloc_cli.localize.mcl.resample import BinGrid, van_der_corput_order
from histloc_cli.maps import load_map

ROOT = Path(__file__).resolve().parent.parent
MAP = ROOT / "data" / "maps" / "intel_lab_gfs.yaml"
REPEATS = 200
N_BEAMS = 60
RANGE_MAX_M = 10.0


def _scene(grid, rng: np.random.Generator):
    """A true pose in free space and 60 beams ray cast from it (laser at the robot centre)."""
    free = _FreeSpace(grid)
    obst = np.ascontiguousarray(grid.occupancy != 0, dtype=np.uint8)
    while True:
        truth = free.draw(rng, 1)[0]
        angles = np.linspace(-math.pi, math.pi, N_BEAMS, endpoint=False)
        px = (truth[0] - grid.origin_x_m) / grid.resolution_m
        py = (truth[1] - grid.origin_y_m) / grid.resolution_m
        ranges = np.array(
            [
                _ray_distance(
                    obst,
                    px,
                    py,
                    math.cos(truth[2] + a),
                    math.sin(truth[2] + a),
                    RANGE_MAX_M / grid.resolution_m,
                )
                * grid.resolution_m
                for a in angles
            ]
        )
        if np.isfinite(ranges).sum() > N_BEAMS // 2:
            beams = np.column_stack([np.zeros(N_BEAMS), np.zeros(N_BEAMS), angles])
            return free, truth, beams, np.where(np.isfinite(ranges), ranges, np.inf)


def _median_ms(fn, repeats: int = REPEATS) -> float:
    for _ in range(5):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return 1e3 * statistics.median(times)


def _measure(n: int, grid, free, truth, beams, ranges, rng, lf: _Model, beam: _Model | None) -> None:
    rmax = np.full(N_BEAMS, RANGE_MAX_M)
    half = np.full(N_BEAMS, math.radians(0.5))
    w, h = grid.size_m
    cfg = MclConfig.model_validate({"filter": {"min_particles": n, "max_particles": n}})
    fc = cfg.filter
    bins = BinGrid.over(
        grid.origin_x_m, grid.origin_y_m, w, h, size_m=fc.bin_size_m, size_deg=fc.bin_size_deg
    )
    order = van_der_corput_order(n)
    labels = np.zeros(n, dtype=np.int64)
    base = truth + rng.normal(0.0, 1.0, (n, 3)) * np.array([0.5, 0.5, math.radians(15)])
    parts = base.copy()
    out = np.empty(n)
    noise = rng.standard_normal((n, 3))

    def motion() -> None:
        sample_motion_odometry(parts, 0.05, 0.2, -0.03, 0.05, 0.03, 0.2, 0.2, 0.2, 0.2, noise)

    def sensor(model: _Model = lf) -> None:
        model.loglik(base, beams, ranges, rmax, half, out)

    def update(resample: bool = True) -> None:
        p = base.copy()
        sample_motion_odometry(p, 0.05, 0.2, -0.03, 0.05, 0.03, 0.2, 0.2, 0.2, 0.2, noise)
        lf.loglik(p, beams, ranges, rmax, half, out)
        lik = np.exp(out - out.max())
        wts = lik / lik.sum()
        if resample:
            p, _nr, _reset = _resample(p, wts, 1.0, 1.0, fc, rng, free, order, bins)
            wts = np.full(p.shape[0], 1.0 / p.shape[0])
        _estimate(p, wts, bins, labels, cfg.output)

    print(
        f"particles {n:6d}: motion {_median_ms(motion):.3f} ms, "
        f"likelihood field {_median_ms(sensor):.3f} ms, "
        f"update without resampling {_median_ms(lambda: update(False)):.3f} ms, "
        f"with resampling {_median_ms(update):.3f} ms"
    )
    if beam is not None:
        cast_ms = _median_ms(lambda: sensor(beam), 20)
        print(f"particles {n:6d}: beam model (one ray cast per beam) {cast_ms:.3f} ms")


def main() -> None:
    grid = load_map(MAP)
    rng = np.random.default_rng(0)
    free, truth, beams, ranges = _scene(grid, rng)
    print(f"map {MAP.name}: {grid.width} x {grid.height} cells of {grid.resolution_m} m; {N_BEAMS} beams")
    lf = _Model(RangeModelConfig(), grid)
    beam = _Model(RangeModelConfig(model=SensorModel.beam), grid)
    for n in (1000, 5000, 20000):
        _measure(n, grid, free, truth, beams, ranges, rng, lf, beam if n == 5000 else None)


if __name__ == "__main__":
    main()
