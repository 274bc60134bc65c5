"""``histloc report`` of the paper's 280 s run, as a user meets it: a fresh process, figures included.

Makes the demo logs once (``histloc run scenarios/paper_office.yaml --seed 7``, into a temporary folder,
or uses ``--logs DIR`` holding ``run.mcap`` and ``loc.mcap``), then times ``histloc report`` in fresh
processes: the figures drawn in two forked workers (the default on 2 cores) and in one process
(``HISTLOC_FIGURE_WORKERS=1``), in interleaved rounds so that a slow minute of the shared machine hits
both alike. Prints medians of wall time and of CPU time (user + sys of the process and its workers: what
the machine's load does not change). Target (issue 12): <= 3 s wall.

    .venv/bin/python bench/bench_report.py [--rounds 3] [--logs DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "paper_office.yaml"


def timed(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU seconds (user + sys, children included) of one command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--logs", type=Path, default=None, help="folder with run.mcap and loc.mcap")
    args = parser.parse_args()
    exe = [sys.executable, "-m", "histloc_cli"]
    with tempfile.TemporaryDirectory() as tmp:
        logs = args.logs
        if logs is None:
            logs = Path(tmp) / "demo"
            subprocess.run([*exe, "run", str(SCENARIO), "-o", str(logs), "--seed", "7"], check=True,
                           capture_output=True)  # fmt: skip
        base = [*exe, "report", str(logs / "run.mcap"), str(logs / "loc.mcap"), "-o"]
        variants = {"2 workers": {}, "1 process": {"HISTLOC_FIGURE_WORKERS": "1"}}
        results: dict[str, list[tuple[float, float]]] = {k: [] for k in variants}
        timed([*base, str(Path(tmp) / "warm")], dict(os.environ))  # page cache, numba cache, font cache
        for r in range(args.rounds):
            for name, extra in variants.items():
                env = {**os.environ, **extra}
                results[name].append(timed([*base, str(Path(tmp) / f"r{r}_{len(results[name])}")], env))
        for name, runs in results.items():
            walls = [w for w, _ in runs]
            cpus = [c for _, c in runs]
            print(
                f"histloc report, paper_office 280 s, figures {name}: median wall "
                f"{statistics.median(walls):.2f} s "
                f"({', '.join(f'{w:.2f}' for w in walls)}), median CPU {statistics.median(cpus):.2f} s "
                f"over {len(runs)} interleaved rounds"
            )
        print(f"machine load (1/5/15 min) at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
