"""Benchmark: the same regression cases on 1 and on 2 local worker processes (target: >= 1.8x).

Usage::

    .venv/bin/python bench/bench_batch.py                        # scenarios/paper_office.yaml, 48 seeds
    .venv/bin/python bench/bench_batch.py --scenario scenarios/smoke.yaml --seeds 8
    .venv/bin/python bench/bench_batch.py --synthetic            # executor only: a fixed CPU-bound case

Runs one warm-up case first (fills numba's on-disk cache, so neither measurement pays compilation), then the
batch with ``workers=1`` and with ``workers=2`` (cache off), ``--repeats`` times interleaved, and prints the
median wall times, the per-case medians and the speed-up (ratio of the medians). The worker processes are
started inside the measured time (as ``histloc regress`` does).
The machine's load average is printed too: on a shared 2-core machine other work lowers the ratio.
Each worker pays about 1.3 s of fixed cost (imports, loading the compiled kernels in its first case) that
one worker pays once, so the ratio grows with the batch. Measured on paper_office (2026-12-13, after the
localizer became 1.75x faster, cases 0.55 s): 24 cases 1.72-1.90x across four runs, 48 cases 1.94x; at the
first stop (cases 0.82 s) 12 cases gave 1.70x, 24 1.87-1.93x, 30 1.87x. The default of 48 cases is about the
work of the first stop's 24, and smaller than the suite ``histloc regress --seeds 10`` runs (60 cases).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))


def synthetic_case(spec: Any) -> dict[str, Any]:
    """About a second of pure-Python floating point work (no I/O, no numba), metrics-shaped output."""
    acc = 0.0
    n = 6_000_000
    for i in range(1, n):
        acc += math.sin(i * 1e-3 + spec.seed) / i
    return {
        "run": {"seed": spec.seed},
        "methods": {"histloc": {"converged": True, "position_rmse_m": abs(acc)}},
    }


def _cpu_busy_s() -> float | None:
    """Busy CPU seconds of the whole machine so far (all cores, from /proc/stat), None where unknown."""
    try:
        fields = [float(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)  # idle + iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)  # the joined worker processes
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _measure(scenario: Path, *, seeds: list[int], workers: int, synthetic: bool) -> tuple[float, list[float]]:
    from histloc_cli.batch.regress import regress

    case_fn = None
    if synthetic:
        import bench_batch

        case_fn = bench_batch.synthetic_case
    busy0, own0 = _cpu_busy_s(), _own_cpu_s()
    start = time.perf_counter()
    result = regress(
        [scenario],
        seeds=seeds,
        workers=workers,
        cache_dir=None,
        out_dir=None,
        baselines_dir=None,
        case_fn=case_fn,
    )
    wall = time.perf_counter() - start
    busy1, own1 = _cpu_busy_s(), _own_cpu_s()
    if busy0 is not None and busy1 is not None:
        others = max(0.0, (busy1 - busy0) - (own1 - own0)) / wall
        print(f"  workers={workers}: {wall:6.2f} s; other processes on this machine used {others:.2f} cores")
    cases = result.scenarios[0].cases
    failed = [c for c in cases if not c.ok]
    if failed or result.scenarios[0].invalid:
        raise SystemExit(f"benchmark cases failed: {result.scenarios[0].error or failed[0].error}")
    return wall, [c.elapsed_s for c in cases]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_office.yaml")
    parser.add_argument("--seeds", type=int, default=48, help="cases per measurement (seeds 0..N-1)")
    parser.add_argument("--repeats", type=int, default=2, help="measurements per worker count, interleaved")
    parser.add_argument("--synthetic", action="store_true", help="a fixed CPU-bound case, not the stages")
    args = parser.parse_args()
    seeds = list(range(args.seeds))
    kind = "synthetic" if args.synthetic else "real"
    print(
        f"scenario {args.scenario}, {len(seeds)} cases, {kind} case function, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    _measure(args.scenario, seeds=[1000], workers=1, synthetic=args.synthetic)  # warm-up: numba disk cache
    walls: dict[int, list[float]] = {1: [], 2: []}
    per_case: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(args.repeats):
        for workers in (1, 2):  # interleaved, so a burst of other load hits both alike
            wall, cases = _measure(args.scenario, seeds=seeds, workers=workers, synthetic=args.synthetic)
            walls[workers].append(wall)
            per_case[workers].extend(cases)
    for workers in (1, 2):
        print(
            f"workers={workers}: wall median {statistics.median(walls[workers]):7.2f} s "
            f"(runs {', '.join(f'{w:.2f}' for w in walls[workers])}), "
            f"per case median {statistics.median(per_case[workers]):5.2f} s"
        )
    ratios = [a / b for a, b in zip(walls[1], walls[2], strict=True)]
    print(
        f"speed-up 2 workers vs 1: {statistics.median(walls[1]) / statistics.median(walls[2]):.2f}x "
        f"(per repeat {', '.join(f'{r:.2f}' for r in ratios)}; target >= 1.8x); "
        f"load average now {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":
    main()
