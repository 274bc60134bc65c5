"""Both localization methods (histloc, mcl) over scenarios x seeds on the real simulator, side by side.

Usage (from the repository root)::

    .venv/bin/python bench/sweep_methods.py --scenarios smoke paper_office --seeds 1-10 --workers 2
    .venv/bin/python bench/sweep_methods.py --scenarios paper_office --seeds 1-5 --methods mcl \\
        --mcl sonar.model=beam,sonar.cone_rays=5 --mcl-name beam5

``--mcl`` overrides MCL settings with dotted ``MclConfig`` keys and YAML values. Simulations are cached as
MCAP files in ``--sim-dir`` (default ``/tmp/histloc_sweep_methods``); each method replays the log from disk
exactly as ``histloc localize`` does, and ``histloc_cli.evaluate.metrics.evaluate_run`` scores both.

Per scenario and method: global localization success rate (converged, and recovered where the scenario
kidnaps the robot) with its Wilson 95 % interval; convergence distance, position RMSE after convergence,
time confidently wrong (level OK while > 1 m off) and CPU per update as mean +- half the Student-t 95 %
interval over the seeds that measured them (``histloc_cli.batch.expectations``' statistics, the same as
``histloc regress``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
METRICS = (
    ("success", "success"),
    ("convergence_distance_m", "conv dist [m]"),
    ("position_rmse_converged_m", "RMSE conv [m]"),
    ("confidently_wrong_s", "conf. wrong [s]"),
    ("recovery_distance_m", "recovery dist [m]"),
    ("held_lock_distance_m", "held lock [m]"),
    ("cpu_ms_per_update", "CPU/update [ms]"),
    ("cpu_ms_per_update_median", "CPU median [ms]"),
)


def parse_seeds(text: str) -> list[int]:
    """``"1-10"`` or ``"1,3,7"`` -> list of seeds."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def parse_overrides(text: str) -> dict[str, Any]:
    """``a.b=1,c=x`` -> nested dict (values parsed as YAML)."""
    over: dict[str, Any] = {}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        node = over
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = yaml.safe_load(value)
    return over


def _simulate(scenario: str, seed: int, sim_dir: Path) -> Path:
    from histloc_cli.log.writer import write_simulation
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    path = sim_dir / f"{scenario}_{seed}.mcap"
    if not path.is_file():
        loaded = load_scenario(ROOT / "scenarios" / f"{scenario}.yaml")
        write_simulation(simulate(loaded, seed=seed), path)
    return path


def _run_one(job: tuple[str, int, str, list[str], dict[str, Any]]) -> dict[str, Any]:
    scenario, seed, sim_dir, methods, mcl_over = job
    from histloc_cli.batch.expectations import flatten_case_metrics
    from histloc_cli.evaluate.metrics import evaluate_run
    from histloc_cli.localize import localize
    from histloc_cli.localize.mcl import MclConfig, localize_mcl
    from histloc_cli.log.reader import load_simulation

    run_path = _simulate(scenario, seed, Path(sim_dir))
    locs = {}
    wall = {}
    for method in methods:
        t0 = time.perf_counter()
        if method == "mcl":
            locs[method] = localize_mcl(run_path, config=MclConfig.model_validate(mcl_over))
        else:
            locs[method] = localize(run_path)
        wall[method] = time.perf_counter() - t0
    run = load_simulation(run_path)
    metrics = evaluate_run(run, locs)
    flat = flatten_case_metrics(metrics, has_kidnaps=bool(run.kidnaps))
    return {"scenario": scenario, "seed": seed, "flat": flat, "wall_s": wall}


def _fmt_mean(values: list[float], digits: int) -> str:
    from histloc_cli.batch.expectations import describe_values

    if not values:
        return "-"
    d = describe_values(values)
    if d["ci95_low"] is None or d["ci95_high"] is None or d["mean"] is None:
        return f"{values[0]:.{digits}f}"
    return f"{d['mean']:.{digits}f} ± {(d['ci95_high'] - d['ci95_low']) / 2:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    from histloc_cli.batch.expectations import wilson_interval

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", nargs="+", default=["smoke", "paper_office"])
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--methods", default="histloc,mcl")
    ap.add_argument(
        "--mcl", default="", help="MclConfig overrides, e.g. sonar.model=beam,filter.max_particles=3000"
    )
    ap.add_argument("--mcl-name", default="mcl", help="label of the MCL variant in the table")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--sim-dir", type=Path, default=Path("/tmp/histloc_sweep_methods"))
    ap.add_argument("--json", type=Path, default=None, help="also write every per-seed result here")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    seeds = parse_seeds(args.seeds)
    args.sim_dir.mkdir(parents=True, exist_ok=True)
    over = parse_overrides(args.mcl)
    jobs = [(sc, s, str(args.sim_dir), methods, over) for sc in args.scenarios for s in seeds]
    t0 = time.perf_counter()
    if args.workers > 1:
        with mp.get_context("spawn").Pool(args.workers) as pool:
            results = pool.map(_run_one, jobs)
    else:
        results = [_run_one(j) for j in jobs]
    print(f"# {len(jobs)} runs in {time.perf_counter() - t0:.1f} s; seeds {args.seeds}; mcl overrides {over}")
    header = ["scenario", "method", "n", *[h for _k, h in METRICS]]
    rows = []
    for sc in args.scenarios:
        mine = [r for r in results if r["scenario"] == sc]
        for method in methods:
            row = [sc, args.mcl_name if method == "mcl" else method, str(len(mine))]
            for key, _h in METRICS:
                vals = [r["flat"].get(f"{method}.{key}") for r in mine]
                if key == "success":
                    hits = sum(1 for v in vals if v is True)
                    lo, hi = wilson_interval(hits, len(vals))
                    row.append(f"{hits}/{len(vals)} [{lo:.2f}, {hi:.2f}]")
                else:
                    nums = [float(v) for v in vals if isinstance(v, float)]
                    row.append(_fmt_mean(nums, 3 if "rmse" in key or "cpu" in key else 2))
            rows.append(row)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    for sc in args.scenarios:
        for method in methods:
            per = [
                (
                    r["seed"],
                    r["flat"].get(f"{method}.success"),
                    r["flat"].get(f"{method}.convergence_distance_m"),
                )
                for r in results
                if r["scenario"] == sc
            ]
            print(f"# {sc} {method} per seed (seed, success, conv dist): {per}")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
