"""Start-up and end-to-end command costs, measured as a user meets them (fresh processes).

* ``histloc --help``: must compile nothing (target <= 0.3 s). On a busy machine the absolute time moves
  with the load, so it is quoted beside a bare ``python -c "import click"`` (the floor any click CLI pays),
  both measured in interleaved rounds, and their ratio.
* ``histloc simulate scenarios/paper_office.yaml``: a fresh process with numba's on-disk cache warm (a
  "second run"), against the same work in a warm process: the difference is what start-up costs (target:
  a second run pays <= 1 s of compilation).
* ``simulate`` end to end in-process, MCAP writing included, against real time (target >= 2000x).

Medians of several runs; the machine is shared, so compare the ratios printed in the same run.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "paper_office.yaml"


def wall_s(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    from histloc_cli.log.writer import write_simulation
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    exe = [sys.executable, "-m", "histloc_cli"]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.mcap"
        help_s, click_s = [], []
        for _ in range(11):  # interleaved, so a slow minute of the shared machine hits both alike
            help_s.append(wall_s([*exe, "--help"]))
            click_s.append(wall_s([sys.executable, "-c", "import click"]))
        help_med, click_med = statistics.median(help_s), statistics.median(click_s)
        print(
            f"histloc --help: median {help_med * 1e3:.0f} ms over 11 fresh processes; a bare "
            f"`python -c 'import click'` {click_med * 1e3:.0f} ms in the same rounds: ratio "
            f"{help_med / click_med:.2f} (what histloc adds to the interpreter and click)"
        )
        wall_s([*exe, "simulate", str(SCENARIO), "-o", str(out)])  # fills numba's cache if it is cold
        fresh = [wall_s([*exe, "simulate", str(SCENARIO), "-o", str(out)]) for _ in range(5)]
        loaded = load_scenario(SCENARIO)
        simulate(loaded)  # compile / load the cache in this process
        warm = []
        for _ in range(7):
            t0 = time.perf_counter()
            record = simulate(loaded)
            write_simulation(record, out)
            warm.append(time.perf_counter() - t0)
        fresh_s, warm_s = statistics.median(fresh), statistics.median(warm)
        duration = loaded.scenario.duration_s
        print(
            f"histloc simulate paper_office ({duration:g} s simulated) in a fresh process: median "
            f"{fresh_s:.2f} s (imports, numba cache load, simulate, MCAP)"
        )
        print(
            f"simulate + write_simulation in a warm process: median {warm_s * 1e3:.1f} ms = "
            f"{duration / warm_s:.0f}x real time"
        )
        print(f"start-up a second run pays: {fresh_s - warm_s:.2f} s (fresh process minus warm work)")


if __name__ == "__main__":
    main()
