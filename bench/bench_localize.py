"""Localizer benchmarks: prints medians and ratios from one run (no pass/fail; targets in DESIGN.md).

    .venv/bin/python bench/bench_localize.py

1. global step: eq. 1 for 1000 nodes x +-30 cell shifts x (x and y), serial and parallel kernels
   (target <= 5 ms);
2. whole replay (MCAP reading included) of the real simulator's paper_office log (3 interleaved rounds of
   N runs, ``bench_localize.py N``, default 5; medians over all) and of a synthetic sonar run in
   data/paper_office.world (median of N): times real time and updates per second (targets >= 1000x,
   >= 2000 /s);
3. tracking cost per update on the 18 x 55 m office and on a 100 x 100 m map holding the same office
   (target: flat).
"""

from __future__ import annotations

import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from naive_loc import synthetic_run  # noqa: E402

from histloc_cli.localize import LocalizerConfig, localize, localize_inputs  # noqa: E402
from histloc_cli.localize.histograms import match_all_nodes  # noqa: E402
from histloc_cli.localize.inputs import inputs_from_simulation  # noqa: E402
from histloc_cli.maps import GridMap, load_world  # noqa: E402

ROUTE = [(6.0, 9.0), (6.0, 20.0), (6.0, 28.75), (6.0, 40.0), (6.0, 49.0), (9.5, 49.0)]


def bench_global_step() -> None:
    gen = np.random.default_rng(0)
    n, pad, shifts, nodes = 60, 30, 30, 1000
    node_h = gen.integers(0, 60, (n + 2 * pad, 3, nodes)).astype(np.int16)
    cur = gen.integers(0, 60, (n, 3)).astype(np.int32)
    for parallel in (False, True):
        match_all_nodes(node_h, cur, pad=pad, max_shift=shifts, parallel=parallel)  # compile / load
        times = []
        for _ in range(15):
            t0 = time.perf_counter()
            match_all_nodes(node_h, cur, pad=pad, max_shift=shifts, parallel=parallel)
            match_all_nodes(node_h, cur, pad=pad, max_shift=shifts, parallel=parallel)
            times.append((time.perf_counter() - t0) * 1e3)
        kind = "parallel" if parallel else "serial"
        print(f"global step, 1000 nodes, +-30 shifts, x+y, {kind}: median {statistics.median(times):.2f} ms")


def _big_map(office: GridMap) -> GridMap:
    """The office inside a 100 x 100 m map (the rest a grid of 5 m rooms with doors)."""
    res = office.resolution_m
    size = int(round(100.0 / res))
    occ = np.zeros((size, size), dtype=np.int8)
    step = int(round(5.0 / res))
    occ[::step, :] = 100
    occ[:, ::step] = 100
    door = int(round(0.9 / res))
    for k in range(0, size, step):
        for j in range(step // 2, size, step):
            occ[k : k + 2, j : j + door] = 0
            occ[j : j + door, k : k + 2] = 0
    h, w = office.occupancy.shape
    occ[:h, :w] = office.occupancy
    occ[h : h + 2, : w + 2] = 100
    occ[: h + 2, w : w + 2] = 100
    return GridMap(occ, res, 0.0, 0.0, name="big")


def _median_replay_s(path: Path, cfg: LocalizerConfig, runs: int) -> tuple[float, int]:
    """Median wall time [s] of ``runs`` whole replays of ``path`` (MCAP reading included), and updates."""
    out = localize(path, config=cfg)  # builds + caches the hybrid map, loads the compiled kernels
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        localize(path, config=cfg)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), len(out.pose_t_ns)


def bench_paper_office(runs: int, rounds: int = 3) -> None:
    """Whole replay of the real simulator's paper_office log (seed 1): the run the targets are stated on;
    the same with the estimates written to MCAP (``histloc localize`` without process start-up), and with
    the hypotheses' position update on the general (step-by-step) path instead of the fused kernels.

    The three are measured in ``rounds`` interleaved rounds of ``runs`` replays each, and the medians are
    taken over all rounds: this machine has slow spells of a minute or so, which would otherwise land on
    whichever variant happened to run then. The per-round medians are printed too.
    """
    from histloc_cli.localize import pipeline
    from histloc_cli.log.writer import write_localization, write_simulation
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    times: dict[str, list[list[float]]] = {"fused": [], "written": [], "general": []}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "paper_office.mcap"
        rec = simulate(load_scenario(ROOT / "scenarios" / "paper_office.yaml"), seed=1)
        write_simulation(rec, path)
        n_upd = len(localize(path, config=LocalizerConfig()).pose_t_ns)  # hybrid map cached, kernels loaded
        for _ in range(rounds):
            for kind in times:
                pipeline.FUSED_STEPS = kind != "general"
                got = []
                for _ in range(runs):
                    t0 = time.perf_counter()
                    out = localize(path, config=LocalizerConfig())
                    if kind == "written":
                        write_localization(out, Path(tmp) / "loc.mcap")
                    got.append(time.perf_counter() - t0)
                times[kind].append(got)
        pipeline.FUSED_STEPS = True
    d = rec.duration_s
    med = {k: statistics.median([t for r in v for t in r]) for k, v in times.items()}
    per_round = ", ".join(f"{statistics.median(r):.3f}" for r in times["fused"])
    wall = med["fused"]
    print(
        f"replay paper_office seed 1 (real simulator, MCAP read included), median of {rounds} x {runs}: "
        f"{d:.0f} s simulated, {wall:.3f} s -> {d / wall:.0f}x real time, "
        f"{n_upd / wall:.0f} updates/s, {rec.sonar_t_ns.size / wall:.0f} sonar readings/s "
        f"(round medians {per_round} s)"
    )
    w = med["written"]
    print(f"  with the estimates written to MCAP: {w:.3f} s -> {d / w:.0f}x real time")
    print(
        f"  position update on the general path (FUSED_STEPS off): {med['general']:.3f} s -> "
        f"{d / med['general']:.0f}x real time (fused kernels x{med['general'] / wall:.2f})"
    )


def bench_replay(runs: int) -> None:
    office = load_world(ROOT / "data" / "paper_office.world")
    rec = synthetic_run(office, ROUTE, seed=0)
    rec.scenario_yaml = "name: synthetic\n"
    from histloc_cli.log.writer import write_simulation

    cfg = LocalizerConfig()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        write_simulation(rec, path)
        wall, n_upd = _median_replay_s(path, cfg, runs)
    readings = rec.sonar_t_ns.size
    print(
        f"replay synthetic office (MCAP read included), median of {runs}: {readings} sonar readings, "
        f"{rec.duration_s:.0f} s simulated, {wall:.3f} s -> {readings / wall:.0f} readings/s, "
        f"{rec.duration_s / wall:.0f}x real time, {n_upd / wall:.0f} updates/s"
    )

    def tracking_ms(grid: GridMap) -> tuple[float, float, int]:
        r = synthetic_run(grid, ROUTE, seed=0)
        inp = inputs_from_simulation(r)
        localize_inputs(inp, config=cfg)
        o = localize_inputs(inp, config=cfg)
        trk = o.diag_cpu_ms[np.array([m == "tracking" for m in o.diag_mode])]
        glob = o.diag_cpu_ms[np.array([m == "global" for m in o.diag_mode])]
        nodes = int(o.metadata["hybrid_map_nodes"])
        return (
            float(np.median(trk)) if trk.size else math.nan,
            float(np.median(glob)) if glob.size else math.nan,
            nodes,
        )

    small = tracking_ms(office)
    big = tracking_ms(_big_map(office))
    print(
        f"tracking update, 18 x 55 m ({small[2]} nodes): median {small[0]:.3f} ms; "
        f"global update {small[1]:.2f} ms"
    )
    print(
        f"tracking update, 100 x 100 m ({big[2]} nodes): median {big[0]:.3f} ms; "
        f"global update {big[1]:.2f} ms"
    )
    print(f"ratio tracking 100x100 / 18x55: {big[0] / small[0]:.2f}; global: {big[1] / small[1]:.2f}")


if __name__ == "__main__":
    n_runs = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    bench_global_step()
    bench_paper_office(n_runs)
    bench_replay(n_runs)
