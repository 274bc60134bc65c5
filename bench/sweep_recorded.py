"""The localizer on the recorded data sets: windows of a real log from several start times, and two
diagnostics of the observation model. Prints one line per configuration (the figures quoted in
docs/localizer.md, "Real logs").

Usage (from the repository root)::

    .venv/bin/python bench/sweep_recorded.py windows --dataset intel [--sonar] [--true-heading] \
        [--starts 0,250,...] [--duration 150] [--variant NAME:key=value,key=value ...]
    .venv/bin/python bench/sweep_recorded.py rank --dataset intel [--variant ...]
    .venv/bin/python bench/sweep_recorded.py margin --dataset intel [--offset 0 1 2 5]
    .venv/bin/python bench/sweep_recorded.py scene --dataset intel --starts 365 --duration 15 --out hall.png

* ``windows``: each start time replays ``--duration`` seconds (the localizer is told nothing of the start);
  per window the held lock (metrics.held_lock_index: error < 0.5 m, then < 1 m for the next 10 m of
  travel), RMSE and the fraction over 1 m after it, and the time at level OK while more than 1 m off.
  ``--true-heading`` feeds the true heading as a compass (isolates the position part from the heading).
* ``rank``: with the true heading, how often the node nearest the truth scores best among all nodes
  farther than 2 m (eq. 1-2 over the whole map, every 40th update).
* ``structure``: every 2 s, the error of the structural heading candidate nearest the truth (modulo 180°).
* ``drift``: the raw odometry's systematic heading error per metre, per radian turned and per second.
* ``motion``: the odometry's relative motion over 2 s against the truth's (Freiburg 079's backing off).
* ``endpoints``: every ``--every``-th update, the window's echo end points placed along the true heading
  at the true position and scored in the likelihood field for rotations of -15..+15 deg: where the summed
  log-likelihood peaks and how the single updates' best rotations spread (the heading filter's evidence,
  ``structure.filter``, without the tracking's errors). ``--log PATH`` takes any log with a truth instead.
* ``scene``: the readings of log time [first of ``--starts``, + ``--duration``] placed at the true poses over
  the map, coloured by time, with the true path (``--out`` PNG): where the data and the map disagree.
* ``margin``: the tracking challenger's smoothed margin (gating.challenge_*) at the true pose and at
  poses ``--offset`` metres off.

The data set is imported once (histloc import carmen, with its corrected log as truth) into
``/tmp/histloc_recorded``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from histloc_cli.evaluate.baselines import odometry_heading_drift  # noqa: E402
from histloc_cli.evaluate.metrics import held_lock_index  # noqa: E402
from histloc_cli.localize import LocalizerConfig, localize_inputs  # noqa: E402
from histloc_cli.localize.hybrid_map import build_hybrid_map  # noqa: E402
from histloc_cli.localize.inputs import LocalizerInputs, read_inputs  # noqa: E402
from histloc_cli.localize.pipeline import _Replay, best_far_node  # noqa: E402
from histloc_cli.localize.step_kernels import weighted_histograms  # noqa: E402

DATASETS = {
    "intel": ("data/datasets/intel/intel.clf.bz2", "data/datasets/intel/intel-corrected.log.gz",
              "data/maps/intel_lab_gfs.yaml"),
    "fr079": ("data/datasets/fr079/fr079.clf.bz2", "data/datasets/fr079/fr079-corrected.log.gz",
              "data/maps/fr079_from_log.yaml"),
}  # fmt: skip


def imported(dataset: str, *, sonar: bool, keep_odometry: bool = False) -> Path:
    """The data set as an imported MCAP (made once per importer version)."""
    from histloc_cli.recorded import IMPORTER_VERSION
    from histloc_cli.recorded.importer import import_carmen
    from histloc_cli.recorded.writer import write_recorded

    raw, truth, map_yaml = (ROOT / p for p in DATASETS[dataset])
    name = f"{dataset}{'_sonar' if sonar else ''}{'_kept' if keep_odometry else ''}-v{IMPORTER_VERSION}.mcap"
    out = Path("/tmp/histloc_recorded") / name
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        log, _ = import_carmen(raw, truth_path=truth, map_path=map_yaml, sonar_from_laser=sonar,
                               keep_odometry=keep_odometry)
        write_recorded(log, out)
    return out


def truth_of(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from histloc_cli.recorded.writer import load_recorded

    log = load_recorded(path)
    return log.gt_t_ns, log.gt_pose


def config_of(variant: str) -> tuple[str, LocalizerConfig]:
    """``NAME:key=value,key=value`` (dotted LocalizerConfig keys, YAML values) -> (name, config)."""
    name, _, body = variant.partition(":")
    tree: dict[str, Any] = {}
    for item in filter(None, re.split(r",(?=[\w.]+=)", body)):
        key, _, value = item.partition("=")
        node = tree
        *parents, leaf = key.strip().split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = yaml.safe_load(value)
    return name or "base", LocalizerConfig.model_validate(tree)


def window_inputs(inp: LocalizerInputs, a_ns: int, b_ns: int) -> LocalizerInputs:
    r = (inp.reading_t_ns >= a_ns) & (inp.reading_t_ns < b_ns)
    o = (inp.odom_t_ns >= a_ns) & (inp.odom_t_ns < b_ns)
    return dataclasses.replace(
        inp, reading_t_ns=inp.reading_t_ns[r], reading_mount=inp.reading_mount[r],
        reading_range_m=inp.reading_range_m[r], reading_half_angle_rad=inp.reading_half_angle_rad[r],
        reading_range_max_m=inp.reading_range_max_m[r], reading_is_laser=inp.reading_is_laser[r],
        odom_t_ns=inp.odom_t_ns[o], odom_pose=inp.odom_pose[o],
    )  # fmt: skip


def with_true_heading(inp: LocalizerInputs, gt_t: np.ndarray, gt: np.ndarray) -> LocalizerInputs:
    t = np.arange(int(inp.odom_t_ns[0]), int(inp.odom_t_ns[-1]), 100_000_000, dtype=np.int64)
    yaw = np.interp(t, gt_t, np.unwrap(gt[:, 2]))
    return dataclasses.replace(inp, compass_t_ns=t, compass_heading_rad=(yaw + np.pi) % (2 * np.pi) - np.pi)


def truth_at(t_ns: np.ndarray, gt_t: np.ndarray, gt: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_ns, gt_t, gt[:, 0]), np.interp(t_ns, gt_t, gt[:, 1]),
                            np.interp(t_ns, gt_t, np.unwrap(gt[:, 2]))])  # fmt: skip


def run_windows(args: argparse.Namespace) -> None:
    path = imported(args.dataset, sonar=args.sonar)
    gt_t, gt = truth_of(path)
    starts = [float(s) for s in args.starts.split(",")]
    for variant in args.variant or ["base:"]:
        name, cfg = config_of(variant)
        cfg = cfg.model_copy(update={"local_grid": cfg.local_grid.model_copy(
            update={"heading_source": "compass"} if args.true_heading else {})})  # fmt: skip
        inp = read_inputs(path, cfg)
        rows, wall, n_upd = [], 0.0, 0
        for s in starts:
            a = int(gt_t[0] + s * 1e9)
            b = a + int(args.duration * 1e9)
            if b > gt_t[-1]:
                continue
            w = window_inputs(inp, a, b)
            if args.true_heading:
                w = with_true_heading(w, gt_t, gt)
            t0 = time.perf_counter()
            rec = localize_inputs(w, config=cfg, record_timing=False)
            wall += time.perf_counter() - t0
            n_upd += rec.pose_t_ns.size
            inside = (rec.pose_t_ns >= gt_t[0]) & (rec.pose_t_ns <= gt_t[-1])
            tr = truth_at(rec.pose_t_ns[inside], gt_t, gt)
            err = np.hypot(*(rec.pose[inside, :2] - tr[:, :2]).T)
            level = rec.diag_level[inside]
            path_m = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(tr[:, :2], axis=0).T))])
            lock = held_lock_index(err, path_m)
            after = slice(lock, None) if lock is not None else slice(0, 0)
            rows.append({
                "start": s,
                "lock_m": None if lock is None else float(path_m[lock]),
                "rmse": float(np.sqrt(np.mean(err[after] ** 2))) if lock is not None else None,
                "over1": float(np.mean(err[after] > 1.0)) if lock is not None else None,
                "cw_s": float(np.sum((level == 0) & (err > 1.0)) * cfg.update_period_s),
                "ok_n": int(np.sum((level == 0) & (err < 0.5))), "good_n": int(np.sum(err < 0.5)),
            })  # fmt: skip
        held = sum(r["lock_m"] is not None and r["lock_m"] <= args.lock_within_m for r in rows)
        ok_share = sum(r["ok_n"] for r in rows) / max(sum(r["good_n"] for r in rows), 1)
        rmse = [r["rmse"] for r in rows if r["rmse"] is not None]
        cells = " ".join(_cell(r) for r in rows)
        print(f"{args.dataset}{' sonar' if args.sonar else ''}{' true-heading' if args.true_heading else ''} "
              f"{name}: held lock within {args.lock_within_m:g} m {held}/{len(rows)}; RMSE after lock median "
              f"{np.median(rmse) if rmse else float('nan'):.2f} m; level OK while > 1 m: max "
              f"{max(r['cw_s'] for r in rows):.0f} s, total {sum(r['cw_s'] for r in rows):.0f} s; > 1 m "
              f"after "
              f"lock {np.mean([r['over1'] for r in rows if r['over1'] is not None] or [np.nan]):.3f} (mean), "
              f"in {sum(r['over1'] is not None and r['over1'] > 0.01 for r in rows)} windows > 1 %; "
              f"level OK while < 0.5 m: {ok_share:.2f}; "
              f"{n_upd / wall:.0f} updates/s | {cells}")  # fmt: skip


def _cell(r: dict[str, Any]) -> str:
    lock = "-" if r["lock_m"] is None else f"{r['lock_m']:.1f} m"
    after = "" if r["rmse"] is None else f", rmse {r['rmse']:.2f}, >1m {r['over1']:.3f}"
    return f"[{r['start']:.0f}s: lock {lock}{after}, cw {r['cw_s']:.0f} s]"


def _observations(args: argparse.Namespace, cfg: LocalizerConfig):  # type: ignore[no-untyped-def]
    path = imported(args.dataset, sonar=args.sonar)
    gt_t, gt = truth_of(path)
    inp = read_inputs(path, cfg)
    if inp.reading_is_laser.any():
        cfg = cfg.model_copy(update={"match": cfg.match.model_copy(
            update={"channel_weights": cfg.match.channel_weights_laser})})  # fmt: skip
    hmap = build_hybrid_map(inp.grid, cfg, range_max_m=inp.sonar_range_max_m)
    replay = _Replay(inp, cfg, hmap)
    loc = replay.branches[0]
    n = cfg.local_grid.size_cells
    for k in range(20, replay.n_upd, args.every):
        if not replay.have_data_upd[k]:
            continue
        tx, ty, tth = truth_at(replay.upd_t[k : k + 1], gt_t, gt)[0]
        seen, _placed, _ = replay.observe(k, float(tth))
        hx = np.empty((n, 3), np.int32)
        hy = np.empty((n, 3), np.int32)
        weighted_histograms(seen.states, loc.w, hx, hy)
        yield loc, hmap, hx, hy, float(tx), float(ty)


def run_rank(args: argparse.Namespace) -> None:
    for variant in args.variant or ["base:"]:
        name, cfg = config_of(variant)
        ranks = []
        for loc, hmap, hx, hy, tx, ty in _observations(args, cfg):
            _xy, log_l = loc.global_step(hx, hy)
            d = np.hypot(hmap.node_xy_m[:, 0] - tx, hmap.node_xy_m[:, 1] - ty)
            if not (d < 0.75).any():
                continue
            ranks.append(int(np.sum(log_l[d > 2.0] > log_l[d < 0.75].max())))
        r = np.array(ranks)
        print(f"{args.dataset}{' sonar' if args.sonar else ''} {name}: {r.size} updates; the node nearest "
              f"the truth best {np.mean(r == 0):.2f}, in the best 5 {np.mean(r < 5):.2f}, "
              f"best 20 {np.mean(r < 20):.2f}")


def run_margin(args: argparse.Namespace) -> None:
    _name, cfg = config_of(args.variant[0] if args.variant else "base:")
    rng = np.random.default_rng(0)
    for off in args.offset:
        margins = []
        for loc, _hmap, hx, hy, tx, ty in _observations(args, cfg):
            a = rng.uniform(0.0, 2.0 * math.pi)
            px, py = tx + off * math.cos(a), ty + off * math.sin(a)
            m = loc.match_in_window(hx, hy, np.array([px, py]), np.eye(2) * 0.05)
            if m is None:
                continue
            xy, log_l = loc.global_step(hx, hy)
            j = best_far_node(xy, log_l, px, py, cfg.hypotheses.challenger_distance_m)
            margins.append(loc.kappa * math.log(max(m.score, 1e-12)) - float(log_l[j]))
        a_ = cfg.gating.challenge_alpha
        ema, e = [], None
        for v in margins:
            e = v if e is None else (1 - a_) * e + a_ * v
            ema.append(e)
        x = np.array(ema)
        print(f"{args.dataset} {off:g} m off: {x.size} updates; smoothed margin median {np.median(x):.1f}, "
              f"5th percentile {np.percentile(x, 5):.1f}, 95th {np.percentile(x, 95):.1f} nats")


def run_structure(args: argparse.Namespace) -> None:
    """Error of the structural heading (the candidate nearest the truth, modulo 180 deg) every 2 s."""
    path = imported(args.dataset, sonar=args.sonar)
    gt_t, gt = truth_of(path)
    for variant in args.variant or ["base:"]:
        name, cfg = config_of(variant)
        inp = read_inputs(path, cfg)
        hmap = build_hybrid_map(inp.grid, cfg, range_max_m=inp.sonar_range_max_m)
        replay = _Replay(inp, cfg, hmap)
        if replay.structure is None:
            raise SystemExit("the structural heading is off for this log and configuration")
        step = max(1, int(round(2.0 / cfg.update_period_s)))
        errs = []
        for k in range(step, replay.n_upd, step):
            t_k = replay.upd_t[k : k + 1]
            if not gt_t[0] <= t_k[0] <= gt_t[-1]:
                continue
            offsets = replay.structural_offsets(k)
            if not offsets:
                errs.append(math.nan)
                continue
            true_off = float(truth_at(t_k, gt_t, gt)[0, 2]) - float(replay.odo_upd[k][2])
            wrapped = ((d - true_off + math.pi / 2) % math.pi - math.pi / 2 for d, _ in offsets)
            errs.append(min((math.degrees(w) for w in wrapped), key=abs))
        e = np.array(errs)
        v = np.abs(e[np.isfinite(e)])
        signed = float(np.median(e[np.isfinite(e)]))
        label = f"{args.dataset}{' sonar' if args.sonar else ''} {name}"
        print(f"{label}: {e.size} readings, {v.size / e.size:.2f} with a peak; error median "
              f"{np.median(v):.1f} deg, within 3 deg {np.mean(v < 3):.2f}, 90th percentile "
              f"{np.percentile(v, 90):.1f} deg (signed median {signed:+.1f})")


def run_drift(args: argparse.Namespace) -> None:
    """The raw odometry's systematic heading error against the corrected poses: least squares over 1 s steps
    of (true turn - odometry turn) on distance, |turn|, turn and time, over the whole log and its quarters."""
    path = imported(args.dataset, sonar=args.sonar)
    gt_t, gt = truth_of(path)
    inp = read_inputs(path, config_of("base:")[1])
    whole = odometry_heading_drift(inp.odom_t_ns, inp.odom_pose, gt_t, gt)
    quarters = odometry_heading_drift(inp.odom_t_ns, inp.odom_pose, gt_t, gt, parts=4)
    labels = ["whole log"] + [f"quarter {q + 1}" for q in range(4)]
    for label, c in zip(labels, whole + quarters, strict=True):
        print(f"{args.dataset} {label}: {c['per_m']:+.2f} deg/m, {c['per_abs_rad']:+.2f} deg per |rad|, "
              f"{c['per_rad']:+.2f} deg/rad, {c['per_s']:+.2f} deg/s (true minus odometry turn)")


def run_motion(args: argparse.Namespace) -> None:
    """The odometry's relative motion against the truth's over 2 s steps (every 1 s), in the frame of the
    step's first pose: mean and 99th percentile of the translation error, steps worse than 0.3 m, and steps
    where the two disagree on the direction of travel (one forwards, the other backwards, both > 0.1 m)."""
    from histloc_cli.recorded.writer import load_recorded

    log = load_recorded(imported(args.dataset, sonar=args.sonar, keep_odometry=args.keep_odometry))

    def at(t: np.ndarray, stamps: np.ndarray, pose: np.ndarray) -> np.ndarray:
        yaw = np.unwrap(pose[:, 2])
        return np.stack([np.interp(t, stamps, pose[:, 0]), np.interp(t, stamps, pose[:, 1]),
                         np.interp(t, stamps, yaw)], axis=1)

    def rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = b[:, :2] - a[:, :2]
        c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
        return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)

    t = np.arange(float(log.gt_t_ns[0]), float(log.gt_t_ns[-1]) - 2e9, 1e9)
    g = rel(at(t, log.gt_t_ns, log.gt_pose), at(t + 2e9, log.gt_t_ns, log.gt_pose))
    o = rel(at(t, log.odom_t_ns, log.odom_pose), at(t + 2e9, log.odom_t_ns, log.odom_pose))
    e = np.hypot(*(g - o).T)
    moving = (np.abs(g[:, 0]) > 0.1) & (np.abs(o[:, 0]) > 0.1)
    wrong_way = int(np.sum(moving & (np.sign(g[:, 0]) != np.sign(o[:, 0]))))
    reversed_steps = log.metadata.get("odometry_reversed_steps", "?")
    print(f"{args.dataset}: {e.size} steps of 2 s; translation error mean {e.mean():.3f} m, 99th percentile "
          f"{np.percentile(e, 99):.2f} m, worse than 0.3 m: {int(np.sum(e > 0.3))}; opposite directions of "
          f"travel: {wrong_way}; odometry steps reversed by the import: {reversed_steps}")


def run_endpoints(args: argparse.Namespace) -> None:
    from histloc_cli.evaluate.truth import load_run
    from histloc_cli.localize.mcl.sensor import COMBINE_PRODUCT, likelihood_field_loglik

    if args.log:
        path = Path(args.log)
        rec = load_run(path).record
        gt_t, gt, label = rec.gt_t_ns, rec.gt_pose, path.name
    else:
        path = imported(args.dataset, sonar=args.sonar)
        gt_t, gt = truth_of(path)
        label = f"{args.dataset}{' sonar' if args.sonar else ''}"
    _name, cfg = config_of(args.variant[0] if args.variant else "base:")
    inp = read_inputs(path, cfg)
    hmap = build_hybrid_map(inp.grid, cfg, range_max_m=inp.sonar_range_max_m)
    replay = _Replay(inp, cfg, hmap)
    if replay.structure is None:
        raise SystemExit("endpoints needs a log without a compass (the structure's likelihood field)")
    st, sc, g = replay.structure, cfg.structure, inp.grid
    rot = np.radians(np.arange(-15.0, 15.001, 0.5))
    total = np.zeros(rot.size)
    best = []
    for k in range(20, replay.n_upd, args.every):
        t_k = replay.upd_t[k : k + 1]
        if not replay.have_data_upd[k] or not gt_t[0] <= t_k[0] <= gt_t[-1]:
            continue
        tx, ty, tth = truth_at(t_k, gt_t, gt)[0]
        _seen, placed, _ = replay.observe(k, float(tth))
        lo, hi = int(replay.win_lo[k]), int(replay.win_hi[k])
        echo = np.flatnonzero(replay.echo[lo:hi])
        if echo.size < 5:
            continue
        poses = np.zeros((rot.size, 3))
        poses[:, 0], poses[:, 1], poses[:, 2] = tx, ty, rot
        out = np.empty(rot.size)
        likelihood_field_loglik(poses, np.ascontiguousarray(placed[:, echo].T),
                                np.ascontiguousarray(inp.reading_range_m[lo:hi][echo]),
                                np.ascontiguousarray(replay.range_max[lo:hi][echo]), st.field, st.field_far,
                                g.origin_x_m, g.origin_y_m, g.resolution_m, sc.evidence_z_hit,
                                1.0 - sc.evidence_z_hit, COMBINE_PRODUCT, out)  # fmt: skip
        out /= echo.size
        total += out
        best.append(math.degrees(rot[int(np.argmax(out))]))
    b = np.array(best)
    print(f"{label}: {b.size} updates; summed log-likelihood peaks at "
          f"{math.degrees(rot[int(np.argmax(total))]):+.1f} deg; single updates' best rotation median "
          f"{np.median(b):+.1f} deg, within 2 deg {np.mean(np.abs(b) <= 2):.2f}, within 5 deg "
          f"{np.mean(np.abs(b) <= 5):.2f}, 10th / 90th percentile {np.percentile(b, 10):+.1f} / "
          f"{np.percentile(b, 90):+.1f} deg")


def run_scene(args: argparse.Namespace) -> None:
    """The readings of log time [--starts, --starts + --duration] s placed at the true poses over the map
    (colour: time), with the true path: where the data and the map disagree."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = imported(args.dataset, sonar=args.sonar)
    gt_t, gt = truth_of(path)
    inp = read_inputs(path, LocalizerConfig())
    a = int(gt_t[0] + float(args.starts.split(",")[0]) * 1e9)
    b = a + int(args.duration * 1e9)
    sel = (inp.reading_t_ns >= a) & (inp.reading_t_ns < b)
    rng = inp.reading_range_m[sel]
    echo = np.isfinite(rng) & (rng < inp.reading_range_max_m[sel] * 0.999)
    t, mount, rng = inp.reading_t_ns[sel][echo], inp.reading_mount[sel][echo], rng[echo]
    tr = truth_at(t, gt_t, gt)
    c, s_ = np.cos(tr[:, 2]), np.sin(tr[:, 2])
    sx = tr[:, 0] + c * mount[:, 0] - s_ * mount[:, 1]
    sy = tr[:, 1] + s_ * mount[:, 0] + c * mount[:, 1]
    ex, ey = sx + rng * np.cos(tr[:, 2] + mount[:, 2]), sy + rng * np.sin(tr[:, 2] + mount[:, 2])
    g = inp.grid
    occ = np.asarray(g.occupancy)
    extent = (g.origin_x_m, g.origin_x_m + occ.shape[1] * g.resolution_m,
              g.origin_y_m, g.origin_y_m + occ.shape[0] * g.resolution_m)  # fmt: skip
    fig, ax = plt.subplots(figsize=(8, 8))
    ax.imshow(occ, origin="lower", extent=extent, cmap="Greys", vmin=-1, vmax=100)
    dots = ax.scatter(ex, ey, s=3, c=(t - a) / 1e9, cmap="viridis")
    path_t = truth_at(np.arange(a, b, 100_000_000), gt_t, gt)
    ax.plot(path_t[:, 0], path_t[:, 1], "r-", lw=1, label="true path")
    ax.plot(path_t[0, 0], path_t[0, 1], "ro")
    ax.set_xlim(min(ex.min(), path_t[:, 0].min()) - 1, max(ex.max(), path_t[:, 0].max()) + 1)
    ax.set_ylim(min(ey.min(), path_t[:, 1].min()) - 1, max(ey.max(), path_t[:, 1].max()) + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m], frame map")
    ax.set_ylabel("y [m]")
    fig.colorbar(dots, label=f"s after {(a - gt_t[0]) / 1e9:g} s of the log")
    ax.set_title(f"{args.dataset}{' pseudo-sonar' if args.sonar else ' laser'}: readings at the true poses")
    ax.legend(loc="upper right")
    fig.savefig(args.out, dpi=90)
    print(f"{args.out}: {ex.size} end points of {args.dataset} from {(a - gt_t[0]) / 1e9:g} s for "
          f"{args.duration:g} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    analyses = ["windows", "rank", "margin", "structure", "drift", "motion", "endpoints", "scene"]
    ap.add_argument("analysis", choices=analyses)
    ap.add_argument("--log", help="endpoints: any log with a truth and no compass instead of --dataset")
    ap.add_argument("--dataset", choices=sorted(DATASETS), default="intel")
    ap.add_argument("--sonar", action="store_true", help="the pseudo-sonar import (8 front sonars)")
    ap.add_argument("--keep-odometry", action="store_true", help="motion: the odometry as logged")
    ap.add_argument("--true-heading", action="store_true", help="feed the true heading as a compass")
    ap.add_argument("--starts", default="0,250,500,750,1000,1250,1500,1750,2000,2250")
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--lock-within-m", type=float, default=20.0)
    ap.add_argument("--variant", action="append")
    ap.add_argument("--every", type=int, default=40, help="rank / margin: every N-th update")
    ap.add_argument("--offset", type=float, nargs="*", default=[0.0, 1.0, 2.0, 5.0])
    ap.add_argument("--out", default="scene.png", help="scene: the figure (PNG)")
    args = ap.parse_args()
    runs = {"windows": run_windows, "rank": run_rank, "margin": run_margin, "structure": run_structure,
            "drift": run_drift, "motion": run_motion, "endpoints": run_endpoints, "scene": run_scene}
    runs[args.analysis](args)


if __name__ == "__main__":
    main()
