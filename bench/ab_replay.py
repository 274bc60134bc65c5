"""A/B of the whole replay: this tree against another commit, back to back, on the same log.

    .venv/bin/python bench/ab_replay.py 78d828c            # 3 pairs, median of 5 replays each
    .venv/bin/python bench/ab_replay.py 78d828c --pairs 5

The other commit is exported with ``git archive`` into a temporary directory and imported from there (in a
fresh process per measurement, ``PYTHONPATH`` first), so both trees run with this virtual environment's
packages. The log is paper_office seed 1 simulated by this tree. The first measurement of the other tree
compiles its kernels (numba caches them next to its sources) and is not counted.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_MEASURE = """
import statistics, sys, time
from pathlib import Path
from histloc_cli.localize import LocalizerConfig, localize
path, runs = Path(sys.argv[1]), int(sys.argv[2])
localize(path, config=LocalizerConfig())  # loads the compiled kernels and the hybrid map cache
times = []
for _ in range(runs):
    t0 = time.perf_counter()
    out = localize(path, config=LocalizerConfig())
    times.append(time.perf_counter() - t0)
m = statistics.median(times)
print(f"{m:.3f} s, {280.0 / m:.0f}x, {len(out.pose_t_ns) / m:.0f} updates/s")
"""


def _run(tree: Path, log: Path, runs: int, cache: Path) -> str:
    env = dict(os.environ, PYTHONPATH=str(tree), HISTLOC_CACHE=str(cache))
    done = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(log), str(runs)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
        cwd=tree,
    )
    return done.stdout.strip().splitlines()[-1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("commit", help="the other tree (any git revision)")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--runs", type=int, default=5, help="replays per measurement (median)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from histloc_cli.log.writer import write_simulation
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        other = tmp / "other"
        other.mkdir()
        archive = subprocess.run(["git", "archive", args.commit], cwd=ROOT, check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(other)], input=archive.stdout, check=True)
        log = tmp / "paper_office_s1.mcap"
        write_simulation(simulate(load_scenario(ROOT / "scenarios" / "paper_office.yaml"), seed=1), log)
        _run(other, log, 1, tmp / "cache_other")  # compiles the other tree's kernels
        print(f"paper_office seed 1, whole replay, median of {args.runs}; {args.commit} vs this tree")
        for i in range(args.pairs):
            before = _run(other, log, args.runs, tmp / "cache_other")
            after = _run(ROOT, log, args.runs, tmp / "cache_this")
            print(f"pair {i + 1}: {args.commit}: {before}   this tree: {after}")


if __name__ == "__main__":
    main()
