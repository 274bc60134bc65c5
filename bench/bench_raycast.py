"""Benchmark of the ray caster on the real Intel lab map (DESIGN.md target: >= 10 M rays/s per core, 5 m).

Rays start at uniformly random points of free map cells (unknown cells excluded) in uniformly random
directions. Prints, as medians over repetitions of one run of this script:

* rays/s of the serial kernel and of the ``prange`` driver on 1 and 2 threads (``numba.set_num_threads``),
  and the 2-thread speed-up;
* the textbook Amanatides & Woo traversal (floating-point ``t_max`` branch per cell, compiled with the
  project's JIT options) on the same rays, for comparison with the major-axis loop the kernel uses;
* how the cost per ray grows with the maximum range (0.25 .. 20 m), with the fraction of rays that hit;
* all of it side by side for the kernel (``_cast_ray``) and the one it replaced (``_cast_ray_reference``,
  identical results), with a check that both return identical ranges and faces on these rays.

Run: ``.venv/bin/python bench/bench_raycast.py [--rays 1000000] [--repeat 7]``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

from histloc_cli.jit import njit
from histloc_cli.maps import FREE, GridMap, load_map
from histloc_cli.simulate.raycast import (
    _cast_rays_parallel,
    _cast_rays_serial,
    padded_occupancy,
)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from reference_raycast import (  # noqa: E402  (the pre-speed-up kernel, kept with the tests)
    _cast_rays_reference_parallel,
    _cast_rays_reference_serial,
)

INTEL_MAP = Path(__file__).resolve().parents[1] / "data" / "maps" / "intel_lab_gfs.yaml"


@njit
def _amanatides_woo(
    occupied: np.ndarray,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    x_m: np.ndarray,
    y_m: np.ndarray,
    angle_rad: np.ndarray,
    max_range_m: float,
    out: np.ndarray,
) -> None:
    """Reference: the textbook traversal (``occupied`` uint8 (H, W) unpadded), ranges into ``out``."""
    h, w = occupied.shape
    max_t = max_range_m / resolution_m
    for k in range(x_m.shape[0]):
        dx = math.cos(angle_rad[k])
        dy = math.sin(angle_rad[k])
        gx = (x_m[k] - origin_x_m) / resolution_m
        gy = (y_m[k] - origin_y_m) / resolution_m
        col = int(math.floor(gx))
        row = int(math.floor(gy))
        step_c = 1 if dx > 0 else -1
        step_r = 1 if dy > 0 else -1
        t_max_x = ((col + 1 - gx) / dx if dx > 0 else (col - gx) / dx) if dx != 0 else math.inf
        t_max_y = ((row + 1 - gy) / dy if dy > 0 else (row - gy) / dy) if dy != 0 else math.inf
        t_dx = abs(1.0 / dx) if dx != 0 else math.inf
        t_dy = abs(1.0 / dy) if dy != 0 else math.inf
        r = math.inf
        while True:
            if t_max_x < t_max_y:
                t = t_max_x
                col += step_c
                t_max_x += t_dx
            else:
                t = t_max_y
                row += step_r
                t_max_y += t_dy
            if t > max_t or col < 0 or col >= w or row < 0 or row >= h:
                break
            if occupied[row, col]:
                r = t * resolution_m
                break
        out[k] = r


def median_s(fn: Callable[[], object], repeat: int) -> float:
    fn()  # compile / warm up
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def random_rays(grid: GridMap, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    free = np.argwhere(grid.occupancy == FREE)
    pick = free[rng.integers(0, free.shape[0], n)]
    x = grid.origin_x_m + (pick[:, 1] + rng.random(n)) * grid.resolution_m
    y = grid.origin_y_m + (pick[:, 0] + rng.random(n)) * grid.resolution_m
    return x, y, rng.uniform(-math.pi, math.pi, n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--map", type=Path, default=INTEL_MAP)
    args = ap.parse_args()
    grid = load_map(args.map)
    available = numba.get_num_threads()
    padded = padded_occupancy(grid)
    flat = padded.reshape(-1)
    x, y, a = random_rays(grid, args.rays, np.random.default_rng(0))
    out_r = np.empty(args.rays)
    out_a = np.empty(args.rays, dtype=np.int8)
    geo = (grid.width, grid.height, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
    print(
        f"map {args.map.name}: {grid.width} x {grid.height} cells of {grid.resolution_m} m; {args.rays} rays "
        f"from random free cells; {available} numba threads available"
    )

    def serial(max_range: float) -> Callable[[], None]:
        return lambda: _cast_rays_serial(flat, *geo, x, y, a, max_range, out_r, out_a)

    def parallel(max_range: float) -> Callable[[], None]:
        return lambda: _cast_rays_parallel(flat, *geo, x, y, a, max_range, out_r, out_a)

    out_r2 = np.empty(args.rays)
    out_a2 = np.empty(args.rays, dtype=np.int8)

    def ref_serial(max_range: float) -> Callable[[], None]:
        return lambda: _cast_rays_reference_serial(flat, *geo, x, y, a, max_range, out_r2, out_a2)

    def ref_parallel(max_range: float) -> Callable[[], None]:
        return lambda: _cast_rays_reference_parallel(flat, *geo, x, y, a, max_range, out_r2, out_a2)

    threads = min(2, available)
    t: dict[str, tuple[float, float, float]] = {}
    for name, ser, par in (("new", serial, parallel), ("reference", ref_serial, ref_parallel)):
        numba.set_num_threads(available)
        t_ser = median_s(ser(5.0), args.repeat)
        numba.set_num_threads(1)
        t_p1 = median_s(par(5.0), args.repeat)
        numba.set_num_threads(threads)
        t_p2 = median_s(par(5.0), args.repeat)
        t[name] = (t_ser, t_p1, t_p2)
    same = bool(np.array_equal(out_r, out_r2) and np.array_equal(out_a, out_a2))
    hit = float(np.isfinite(out_r).mean())
    mean_hit = float(out_r[np.isfinite(out_r)].mean())
    occupied = np.ascontiguousarray(grid.occupancy == 100, dtype=np.uint8)
    ref = np.empty(args.rays)
    t_aw = median_s(
        lambda: _amanatides_woo(
            occupied, grid.resolution_m, grid.origin_x_m, grid.origin_y_m, x, y, a, 5.0, ref
        ),
        args.repeat,
    )
    agree = np.isclose(ref, out_r, rtol=0, atol=1e-9) | (np.isinf(ref) & np.isinf(out_r))
    n = args.rays
    print(f"5 m range: {100 * hit:.1f} % of rays hit, mean hit range {mean_hit:.2f} m")
    print(f"kernel identical to the reference kernel (ranges and faces, 5 m): {same}")
    print("  M rays/s                 reference      new   new/reference")
    for i, label in enumerate(("serial kernel", "prange, 1 thread", f"prange, {threads} threads")):
        tr, tn = t["reference"][i], t["new"][i]
        print(f"  {label:24s} {n / tr / 1e6:8.2f} {n / tn / 1e6:8.2f}   x{tr / tn:.2f}")
    for name in ("reference", "new"):
        _, t_p1, t_p2 = t[name]
        print(
            f"  {name}: {threads} threads x{t_p1 / t_p2:.2f} over 1 thread, "
            f"{n / t_p2 / threads / 1e6:.2f} M rays/s per core"
        )
    print(
        f"  Amanatides & Woo loop     {n / t_aw / 1e6:7.2f} M rays/s  "
        f"(new kernel x{t_aw / t['new'][0]:.2f}; "
        f"{100 * agree.mean():.4f} % identical ranges)"
    )
    numba.set_num_threads(available)
    print("cost against maximum range (serial kernels):")
    print("  range [m]   reference ns/ray   new ns/ray   hit %")
    for max_range in (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0):
        tr = median_s(ref_serial(max_range), args.repeat)
        tn = median_s(serial(max_range), args.repeat)
        print(
            f"  {max_range:8.2f}  {1e9 * tr / n:16.1f}  {1e9 * tn / n:11.1f}   "
            f"{100 * np.isfinite(out_r).mean():5.1f}"
        )


if __name__ == "__main__":
    main()
