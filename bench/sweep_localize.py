"""Sweep the localizer over scenarios x seeds x config variants on the real simulator; print a metrics table.

Usage (from the repository root)::

    .venv/bin/python bench/sweep_localize.py --scenarios paper_office kidnapping --seeds 1-10 \
        --variant base: --variant k09:orientation.k=0.9 --workers 2

A variant is ``NAME:key=value,key=value`` with dotted ``LocalizerConfig`` keys and YAML values
(``match.channel_weights=[1,1,0]``). Simulations are cached as MCAP files in ``--sim-dir`` (default
``/tmp/histloc_sweep``); every localization reads its log from disk (the replay the targets measure).

Per run: converged, convergence distance, position RMSE after convergence, orientation RMSE of histloc
(whole run and after convergence) against calibrated odometry started at the *true* pose (the paper's
Fig. 6 comparison), kidnap recovery, time confidently wrong, false alarms in correct tracks (a tracked
estimate within 0.5 m sent back to the global search), replay speed. Per scenario and variant: the
rates and medians the targets are stated in.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent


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


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME:a.b=1,c=[1,2]`` -> (NAME, nested override dict)."""
    name, _, rest = text.partition(":")
    over: dict[str, Any] = {}
    depth = 0
    items: list[str] = []
    cur = ""
    for ch in rest:  # split on commas outside brackets
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
        else:
            cur += ch
    if cur:
        items.append(cur)
    for item in items:
        key, _, val = item.partition("=")
        node = over
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = yaml.safe_load(val)
    return name or "base", over


def sim_path(sim_dir: Path, scenario: str, seed: int) -> Path:
    return sim_dir / f"{Path(scenario).stem}_s{seed}.mcap"


def scenario_file(scenario: str) -> Path:
    """A bundled scenario by name, or any scenario file by path (``*.yaml``)."""
    return Path(scenario) if scenario.endswith(".yaml") else ROOT / "scenarios" / f"{scenario}.yaml"


def _simulate(args: tuple[str, int, str]) -> str:
    from histloc_cli.log.writer import write_simulation
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    scenario, seed, sim_dir = args
    path = sim_path(Path(sim_dir), scenario, seed)
    if not path.is_file():
        write_simulation(simulate(load_scenario(scenario_file(scenario)), seed=seed), path)
    return str(path)


def odometry_from_true_start(run: Any) -> tuple[np.ndarray, np.ndarray]:
    """Calibrated odometry re-anchored at the true start pose: (t_ns (M,), pose (M, 3)) in frame map."""
    gt0 = run.gt_pose[0]
    op = run.odom_pose
    j = int(np.searchsorted(run.odom_t_ns, run.gt_t_ns[0]))
    o0 = op[min(j, op.shape[0] - 1)]
    rot = gt0[2] - o0[2]
    c, s = math.cos(rot), math.sin(rot)
    dx, dy = op[:, 0] - o0[0], op[:, 1] - o0[1]
    pose = np.column_stack([gt0[0] + c * dx - s * dy, gt0[1] + s * dx + c * dy, op[:, 2] + rot])
    return run.odom_t_ns, pose


def yaw_rmse_deg(t_ns: np.ndarray, yaw: np.ndarray, run: Any, t_from_ns: int | None = None) -> float:
    """RMSE [deg] of yaw (at stamps t_ns) against ground truth (previous sample), from t_from_ns on."""
    i = np.clip(np.searchsorted(run.gt_t_ns, t_ns, side="right") - 1, 0, run.gt_t_ns.size - 1)
    err = np.mod(yaw - run.gt_pose[i, 2] + math.pi, 2 * math.pi) - math.pi
    if t_from_ns is not None:
        err = err[t_ns >= t_from_ns]
    return float(np.degrees(np.sqrt(np.mean(err**2)))) if err.size else float("nan")


def _localize(args: tuple[str, int, str, str, dict[str, Any]]) -> dict[str, Any]:
    from histloc_cli.evaluate.metrics import evaluate_run
    from histloc_cli.localize import LocalizerConfig, localize
    from histloc_cli.log.reader import load_simulation

    scenario, seed, sim_dir, vname, over = args
    path = sim_path(Path(sim_dir), scenario, seed)
    cfg = LocalizerConfig.model_validate(over)
    t0 = time.perf_counter()
    loc = localize(path, config=cfg, record_timing=True)
    wall_s = time.perf_counter() - t0
    run = load_simulation(path)
    m = evaluate_run(run, {"histloc": loc})
    h = m["methods"]["histloc"]
    ot, opose = odometry_from_true_start(run)
    odo_yaw = yaw_rmse_deg(ot, opose[:, 2], run)
    hl_yaw = yaw_rmse_deg(loc.pose_t_ns, loc.pose[:, 2], run)
    conv_t = h.get("convergence_time_s")
    t_conv = int(run.gt_t_ns[0] + conv_t * 1e9) if conv_t is not None else None
    hl_yaw_c = (
        yaw_rmse_deg(loc.pose_t_ns, loc.pose[:, 2], run, t_conv) if t_conv is not None else float("nan")
    )
    odo_yaw_c = yaw_rmse_deg(ot, opose[:, 2], run, t_conv) if t_conv is not None else float("nan")
    n_upd = int(loc.pose_t_ns.size)
    gi = np.clip(np.searchsorted(run.gt_t_ns, loc.pose_t_ns, side="right") - 1, 0, run.gt_t_ns.size - 1)
    right = np.hypot(*(loc.pose[:, :2] - run.gt_pose[gi, :2]).T) < 0.5
    mode = np.array(loc.diag_mode)
    left = np.flatnonzero((mode[:-1] == "tracking") & (mode[1:] != "tracking"))  # the last tracked updates
    return {
        "ok_right": float(np.mean(loc.diag_level[right] == 0)) if right.any() else None,
        # false alarms in correct tracks: a tracked estimate within 0.5 m sent back to the global search
        "false_alarms": int(np.sum(right[left])),
        "scenario": scenario,
        "seed": seed,
        "variant": vname,
        "converged": bool(h["converged"]),
        "conv_m": h["convergence_distance_m"],
        "rmse_c_m": h["position_rmse_converged_m"],
        "yaw_deg": hl_yaw,
        "yaw_c_deg": hl_yaw_c,
        "odo_yaw_deg": odo_yaw,
        "odo_yaw_c_deg": odo_yaw_c,
        "compass_yaw_deg": m["methods"].get("compass", {}).get("orientation_rmse_deg"),
        "recovered": h.get("recovered"),
        "recovery_m": h.get("recovery_distance_m"),
        "wrong_s": h.get("confidently_wrong_s"),
        "duration_s": m["run"]["duration_s"],
        "wall_s": wall_s,
        "x_realtime": m["run"]["duration_s"] / wall_s,
        "updates_per_s": n_upd / wall_s,
        "ms_per_update_median": h.get("cpu_ms_per_update_median"),
        "warn_by_reason": h.get("warn_by_reason"),
    }


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def summarize(rows: list[dict[str, Any]], *, within_m: float) -> list[dict[str, Any]]:
    """Per (scenario, variant): the rates and medians of the targets."""
    out = []
    keys = sorted({(r["scenario"], r["variant"]) for r in rows}, key=lambda k: (k[0], k[1]))
    for sc, var in keys:
        rs = [r for r in rows if r["scenario"] == sc and r["variant"] == var]
        n = len(rs)
        conv_ok = [r for r in rs if r["converged"] and r["conv_m"] is not None and r["conv_m"] <= within_m]
        rmse = [r["rmse_c_m"] for r in rs if r["rmse_c_m"] is not None]
        ratio = [r["yaw_deg"] / r["odo_yaw_deg"] for r in rs if r["odo_yaw_deg"] > 0]
        ratio_c = [
            r["yaw_c_deg"] / r["odo_yaw_c_deg"] for r in rs if r["odo_yaw_c_deg"] and r["odo_yaw_c_deg"] > 0
        ]
        rec = [r["recovered"] for r in rs if r["recovered"] is not None]
        out.append(
            {
                "scenario": sc,
                "variant": var,
                "runs": n,
                "conv_rate": sum(r["converged"] for r in rs) / n,
                f"conv_{within_m:g}m_rate": len(conv_ok) / n,
                "conv_m_median": statistics.median(
                    [r["conv_m"] for r in rs if r["conv_m"] is not None] or [-1]
                ),
                "rmse_c_m_median": statistics.median(rmse) if rmse else None,
                "rmse_c_m_max": max(rmse) if rmse else None,
                "yaw_ratio_median": statistics.median(ratio) if ratio else None,
                "yaw_c_ratio_median": statistics.median(ratio_c) if ratio_c else None,
                "yaw_deg_median": statistics.median([r["yaw_deg"] for r in rs]),
                "compass_yaw_deg_median": (statistics.median(cy) if (cy := [r["compass_yaw_deg"] for r in rs
                                           if r["compass_yaw_deg"] is not None]) else None),
                "recovered_rate": (sum(rec) / len(rec)) if rec else None,
                # the kidnapping scenario's expectation: recovery within 25 m of travel
                "recovered_25m_rate": (
                    sum(1 for r in rs if r["recovered"] and (r["recovery_m"] or 0.0) <= 25.0) / len(rec)
                )
                if rec
                else None,
                "recovery_m_max": max((r["recovery_m"] or math.inf) for r in rs) if rec else None,
                "wrong_s_max": max((r["wrong_s"] or 0.0) for r in rs),
                "wrong_s_total": sum((r["wrong_s"] or 0.0) for r in rs),
                "false_alarms_total": sum(r["false_alarms"] for r in rs),
                "ok_right_median": statistics.median([r["ok_right"] for r in rs if r["ok_right"] is not None]
                                                     or [float("nan")]),
                "x_realtime_median": statistics.median([r["x_realtime"] for r in rs]),
                "updates_per_s_median": statistics.median([r["updates_per_s"] for r in rs]),
            }
        )
    return out


def print_table(rows: list[dict[str, Any]], file: Any = sys.stdout) -> None:
    if not rows:
        return
    cols = list(rows[0])
    cells = [[_fmt(r[c]) for c in cols] for r in rows]
    widths = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
    print("| " + " | ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)) + " |", file=file)
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|", file=file)
    for x in cells:
        print("| " + " | ".join(v.ljust(w) for v, w in zip(x, widths, strict=True)) + " |", file=file)


def summarize_reasons(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scenario, variant and level rule (histloc_cli.localize.level): the WARN time it caused over all
    seeds, and of it the time while the estimate was right (< 0.5 m: held back) and wrong (> 1 m: caught)."""
    acc: dict[tuple[str, str, str], list[float]] = {}
    for r in rows:
        for rule, v in (r.get("warn_by_reason") or {}).items():
            a = acc.setdefault((r["scenario"], r["variant"], rule), [0.0, 0.0, 0.0])
            a[0] += v["warn_s"]
            a[1] += v["right_s"]
            a[2] += v["wrong_s"]
    return [
        {"scenario": sc, "variant": vn, "rule": rule, "warn_s": f"{a[0]:.1f}", "right_s": f"{a[1]:.1f}",
         "wrong_s": f"{a[2]:.1f}"}
        for (sc, vn, rule), a in sorted(acc.items())
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", nargs="+", default=["paper_office"])
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--variant", action="append", default=[], help="NAME:key=value,... (repeatable)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sim-dir", default="/tmp/histloc_sweep")
    ap.add_argument("--within-m", type=float, default=15.0, help="convergence-distance target [m]")
    ap.add_argument("--per-run", action="store_true", help="print the per-run table too")
    ap.add_argument("--json", help="write all rows to this JSON file")
    ap.add_argument("--reasons", action="store_true",
                    help="print, per scenario and variant, each level rule's WARN time while right / wrong")
    args = ap.parse_args(argv)
    sim_dir = Path(args.sim_dir)
    sim_dir.mkdir(parents=True, exist_ok=True)
    seeds = parse_seeds(args.seeds)
    variants = [parse_variant(v) for v in (args.variant or ["base:"])]
    sims = [(sc, s, str(sim_dir)) for sc in args.scenarios for s in seeds]
    jobs = [(sc, s, str(sim_dir), vn, vo) for sc, s, _ in sims for vn, vo in variants]
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        pool.map(_simulate, sims, chunksize=1)
        rows = pool.map(_localize, jobs, chunksize=1)
    if args.per_run:
        print_table([{k: v for k, v in r.items() if k not in ("duration_s", "wall_s")} for r in rows])
        print()
    print_table(summarize(rows, within_m=args.within_m))
    if args.reasons:
        print()
        print_table(summarize_reasons(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
