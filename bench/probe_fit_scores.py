"""The 2-D fit's scores on a sonar log against the truth: what docs/localizer.md "Fit reference" is built on.

Usage (from the repository root)::

    .venv/bin/python bench/probe_fit_scores.py --sim /tmp/histloc_sweep/paper_office_nocompass_s{1..20}.mcap
    .venv/bin/python bench/probe_fit_scores.py --dataset intel --starts 0,57.5,115 [--variant NAME:key=value]

docs/localizer.md's table was made with the bounds before the reference:
``--variant old:fit.monitor_hold_ratio=null,fit.monitor_unsure_ratio=null``.

Replays each log (simulation MCAPs, or 300 s pseudo-sonar windows of a recorded data set as in
``bench/sweep_recorded.py``) and records, with the error against the truth,

* the fit score (geometric-mean likelihood per end point) of every tracked update at level OK, and
* every missed-gate decision (``false_alarm``): the tracked pose's fit score then, whether the track
  was kept, and where the score was under the false-alarm bound the fit margin (the tracked pose's mean
  log-likelihood per end point minus the best far place's of a fresh global step; computed where
  ``fit.monitor_hold_margin`` is set: ``--variant probe:fit.monitor_hold_margin=1e9`` records it without
  keeping any track by it, docs/localizer.md "Fit margin at missed gates").

Prints, per log group, the percentiles of both for correct (< 0.5 m) and wrong (> 1 m) tracks, in absolute
terms and relative to the run's median sure fit, and how many correct / wrong tracks each bound would drop /
keep. It reads the replay through two wrapped private methods of ``localize.pipeline`` (a probe, not an
interface).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sweep_recorded as sr  # noqa: E402

import histloc_cli.localize.pipeline as P  # noqa: E402
from histloc_cli.localize import localize_inputs  # noqa: E402
from histloc_cli.localize.inputs import read_inputs  # noqa: E402


class _Probe:
    """Collects (update time, score, x, y, kept) rows while a replay runs."""

    def __init__(self) -> None:
        self.tracked: list[tuple[int, float, float, float]] = []
        self.decisions: list[tuple[int, float, float, float, bool, float]] = []
        self.t_ns = 0
        record_update, false_alarm, branch_update = P._Replay.record_update, P._Localizer.false_alarm, \
            P._Replay.branch_update
        probe = self

        def on_branch(replay: Any, loc: Any, k: int, *a: Any, **kw: Any) -> Any:
            probe.t_ns = int(replay.upd_t[k])
            return branch_update(replay, loc, k, *a, **kw)

        def on_record(replay: Any, k: int, *a: Any, **kw: Any) -> None:
            record_update(replay, k, *a, **kw)
            b = max(replay.branches, key=lambda br: br.log_w)
            if replay.diag_level[k] == 0 and b.fit_score is not None and len(b.hyps) == 1:
                xy, _ = b.hyps.state.combined()
                probe.tracked.append((int(replay.upd_t[k]), b.fit_score, float(xy[0, 0]), float(xy[0, 1])))

        def on_false_alarm(loc: Any, hx: Any, hy: Any, *, fit_failed: bool = False) -> bool:
            kept = false_alarm(loc, hx, hy, fit_failed=fit_failed)
            if loc.fit_monitor_only and len(loc.hyps) == 1 and loc.fit_score is not None:
                xy, _ = loc.hyps.state.combined()
                below = loc.fit_score < loc.hold_bound() and loc.fit_margin is not None
                margin = float(loc.fit_margin) if below else float("nan")
                row = (probe.t_ns, loc.fit_score, float(xy[0, 0]), float(xy[0, 1]), kept, margin)
                probe.decisions.append(row)
            return kept

        P._Replay.branch_update = on_branch  # type: ignore[method-assign]
        P._Replay.record_update = on_record  # type: ignore[method-assign]
        P._Localizer.false_alarm = on_false_alarm  # type: ignore[method-assign]

    def take(self, gt_t: np.ndarray, gt: np.ndarray) -> dict[str, np.ndarray]:
        """This run's rows with their errors; clears the probe."""

        def err(rows: list[tuple[Any, ...]]) -> np.ndarray:
            if not rows:
                return np.zeros(0)
            t = np.array([r[0] for r in rows])
            xy = np.array([[r[2], r[3]] for r in rows])  # (t, score, x, y, ...)
            tr = sr.truth_at(t, gt_t, gt)
            return np.hypot(xy[:, 0] - tr[:, 0], xy[:, 1] - tr[:, 1])

        out = {"s": np.array([r[1] for r in self.tracked]), "e": err(self.tracked),
               "fs": np.array([r[1] for r in self.decisions]), "fe": err(self.decisions),
               "kept": np.array([r[4] for r in self.decisions], dtype=bool),
               "fm": np.array([r[5] for r in self.decisions])}  # fmt: skip
        self.tracked, self.decisions = [], []
        return out


def _pct(a: np.ndarray) -> str:
    return " / ".join(f"{v:.2f}" for v in np.percentile(a, [10, 50, 90])) if a.size else "-"


def report(group: str, runs: list[dict[str, np.ndarray]]) -> None:
    sure = [r for r in runs if r["s"].size]
    # the run's median sure fit, as the localizer's reference sees it (it does not know the truth)
    med = {id(r): float(np.median(r["s"])) for r in sure}
    s = np.concatenate([r["s"][r["e"] < 0.5] for r in sure]) if sure else np.zeros(0)
    fs = np.concatenate([r["fs"] for r in sure]) if sure else np.zeros(0)
    fe = np.concatenate([r["fe"] for r in sure]) if sure else np.zeros(0)
    ref = np.concatenate([np.full(r["fs"].size, med[id(r)]) for r in sure]) if sure else np.zeros(0)
    good, bad = fe < 0.5, fe > 1.0
    print(f"== {group}: {len(runs)} runs; sure tracks within 0.5 m: score p10/50/90 {_pct(s)}; run medians "
          f"{min(med.values(), default=np.nan):.2f}-{max(med.values(), default=np.nan):.2f}")
    print(f"   missed gates, correct: {good.sum()}, score {_pct(fs[good])}, ratio to the run's median "
          f"{_pct(fs[good] / ref[good])}")
    print(f"   missed gates, wrong:   {bad.sum()}, score {_pct(fs[bad])}, ratio {_pct(fs[bad] / ref[bad])}")
    bounds = (("0.2", np.full(fs.size, 0.2)), ("0.6 x median", 0.6 * ref), ("0.7 x median", 0.7 * ref),
              ("min(0.2, 0.6 x median)", np.minimum(0.2, 0.6 * ref)))
    for name, bound in bounds:
        hold = fs >= bound
        print(f"   bound {name}: correct dropped {(~hold & good).sum()}/{good.sum()}, wrong kept "
              f"{(hold & bad).sum()}/{bad.sum()}")
    fm = np.concatenate([r["fm"] for r in sure]) if sure else np.zeros(0)
    has = np.isfinite(fm)
    if has.any():
        g, b = fm[has & good], fm[has & bad]
        def span(a: np.ndarray) -> str:
            return f"{a.size} (min {a.min():.2f}, p10/50/90 {_pct(a)}, max {a.max():.2f})" if a.size else "0"

        print(f"   under the bound, fit margin [nats per end point]: correct {span(g)}, wrong {span(b)}")
        for m in (-0.3, 0.0, 0.2):
            kg, kb = int((g >= m).sum()), int((b >= m).sum())
            print(f"   margin >= {m:g}: correct kept {kg}/{g.size}, wrong kept {kb}/{b.size}")
        rg, rb = (fs / ref)[has & good], (fs / ref)[has & bad]
        for r in (0.4, 0.5):
            kg, kb = int(((g >= 0) & (rg >= r)).sum()), int(((b >= 0) & (rb >= r)).sum())
            print(f"   margin >= 0 and score >= {r:g} x the run's median: correct kept {kg}/{g.size}, "
                  f"wrong kept {kb}/{b.size}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", nargs="*", default=[], help="simulation MCAP files (histloc simulate)")
    ap.add_argument("--dataset", choices=sorted(sr.DATASETS), help="a recorded data set, as pseudo-sonars")
    ap.add_argument("--starts", default="0", help="window starts [s] into the recorded log, comma-separated")
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--variant", default="base:", help="NAME:key=value,... (LocalizerConfig keys)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    _, cfg = sr.config_of(args.variant)
    probe = _Probe()
    groups: dict[str, list[dict[str, np.ndarray]]] = {}
    if args.sim:
        from histloc_cli.log.reader import load_simulation

        for p in args.sim:
            sim = load_simulation(p)
            localize_inputs(read_inputs(Path(p), cfg), config=cfg, record_timing=False)
            group = Path(p).stem.rsplit("_s", 1)[0]
            groups.setdefault(group, []).append(probe.take(sim.gt_t_ns, sim.gt_pose))
    if args.dataset:
        path = sr.imported(args.dataset, sonar=True)
        gt_t, gt = sr.truth_of(path)
        inp = read_inputs(path, cfg)
        for start in (float(s) for s in args.starts.split(",")):
            a = int(gt_t[0] + start * 1e9)
            localize_inputs(sr.window_inputs(inp, a, a + int(args.duration * 1e9)), config=cfg,
                            record_timing=False)  # fmt: skip
            groups.setdefault(f"{args.dataset} pseudo-sonar", []).append(probe.take(gt_t, gt))
    for group, runs in groups.items():
        report(group, runs)


if __name__ == "__main__":
    main()
