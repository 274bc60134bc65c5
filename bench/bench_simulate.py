"""Benchmark of ``histloc_cli.simulate.simulate`` (DESIGN.md target: >= 2000x real time end to end).

The test world is the 18 x 55 m office of the simulator tests (the paper's environment size) with 7 goals
visited in a loop, all noise models on, default rates (physics 100 Hz, ground truth and odometry 50 Hz,
16 sonars at 25 firings/s, compass 10 Hz). Prints, as medians over repetitions of one run of this script:

* a 300 s run: seconds, real-time factor, and the stages (timed at the progress callbacks: checks, drive
  loop, sonar, compass + assembly); the first call in the process (numba cache load, world and navigation
  grid built) separately;
* growth with duration (60 .. 1200 s) on the office;
* growth with map size: the office tiled 1 x 1, 2 x 2 and 5 x 2 (18 x 55 .. 90 x 110 m) with the same goals,
  with the cost of a new map (parsing it, building the world and the navigation grid; cached per process);
* the shipped ``paper_office`` scenario (280 s; odometry in a random frame of its own) against
  ``paper_office_changes`` (300 s, the same route with 8 world changes and 4 people: the people cost one
  ray-circle test per ray and person, and a distance test per physics step and person).

MCAP writing is not included (``bench/bench_log.py`` measures it). Run:
``.venv/bin/python bench/bench_simulate.py [--repeat 5]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_sim_worlds import OFFICE_GOALS, OFFICE_WORLD, write_scenario  # noqa: E402

from histloc_cli.scenario import LoadedScenario, load_scenario  # noqa: E402
from histloc_cli.simulate import engine, simulate  # noqa: E402

_COMMANDS_WITH_POINTS = {"wall": 4, "room": 4, "door": 4, "box": 4, "pillar": 2, "unknown": 4}


def tiled_office(nx: int, ny: int) -> str:
    """The office world repeated nx x ny times (18 x 55 m tiles); one outer border."""
    lines = ["histloc-world 1", f"size {18 * nx} {55 * ny}", "resolution 0.05", "border 0.1"]
    for row in OFFICE_WORLD.splitlines()[1:]:
        words = row.split("#", 1)[0].split()
        if not words or words[0] not in _COMMANDS_WITH_POINTS:
            continue
        n = _COMMANDS_WITH_POINTS[words[0]]
        values = [float(v) for v in words[1:]]
        for i in range(nx):
            for j in range(ny):
                shifted = [
                    v + (18 * i if k % 2 == 0 else 55 * j) if k < n else v for k, v in enumerate(values)
                ]
                lines.append(" ".join([words[0], *(f"{v:g}" for v in shifted)]))
    return "\n".join(lines) + "\n"


def timed_run(loaded: LoadedScenario) -> dict[str, float]:
    marks: list[tuple[float, float]] = []
    t0 = time.perf_counter()
    simulate(loaded, progress=lambda f: marks.append((f, time.perf_counter())))
    end = time.perf_counter()
    at = {round(f, 2): t for f, t in marks}
    return {
        "total": end - t0,
        "checks": at[0.02] - t0,
        "drive": at[0.8] - at[0.02],
        "sonar": at[0.92] - at[0.8],
        "rest": end - at[0.92],
    }


def medians(loaded: LoadedScenario, repeat: int) -> dict[str, float]:
    runs = [timed_run(loaded) for _ in range(repeat)]
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scenarios", nargs="*", default=["paper_office", "paper_office_changes"],
                    help="shipped scenarios (names in scenarios/) to time at the end")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)

        def office(duration_s: float, world: str = OFFICE_WORLD, name: str = "office") -> LoadedScenario:
            folder = tmp / f"{name}_{duration_s:g}"
            folder.mkdir(exist_ok=True)
            return write_scenario(
                folder,
                world,
                name=name,
                duration_s=duration_s,
                start=(8.5, 2.0, 90.0),
                goals=OFFICE_GOALS,
                loop_goals=True,
            )

        base = office(300.0)
        first = timed_run(base)
        m = medians(base, args.repeat)
        rec = simulate(base)
        print(
            f"office 18 x 55 m, 300 s: {rec.metadata['sim_distance_m']} m driven, "
            f"{rec.metadata['sim_goals_reached']} goals, {rec.sonar_t_ns.size} sonar readings"
        )
        print(
            f"  first call in this process: {first['total']:.3f} s "
            "(numba cache load, world + navigation grid)"
        )
        print(
            f"  median {m['total'] * 1e3:.1f} ms = {300.0 / m['total']:.0f}x real time; stages [ms]: checks "
            f"{m['checks'] * 1e3:.1f}, drive {m['drive'] * 1e3:.1f}, sonar {m['sonar'] * 1e3:.1f}, compass + "
            f"assembly {m['rest'] * 1e3:.1f}"
        )
        print("growth with duration (office):")
        print("  duration [s]   median [ms]   real-time factor   ms per simulated minute")
        for duration in (60.0, 300.0, 1200.0):
            t = medians(office(duration), args.repeat)["total"]
            print(
                f"  {duration:12.0f}   {t * 1e3:11.1f}   {duration / t:16.0f}   "
                f"{t * 1e3 / (duration / 60):10.2f}"
            )
        print("growth with map size (300 s, same goals):")
        print(
            "  map [m]        cells      new-map prep [ms]   median [ms]   real-time factor   "
            "checks / drive / "
            "sonar [ms]"
        )
        for nx, ny in ((1, 1), (2, 2), (5, 2)):
            loaded = office(300.0, tiled_office(nx, ny), name=f"tiled{nx}x{ny}")
            engine._PREPARED.clear()
            engine._MAPS.clear()
            t_prep = time.perf_counter()
            grid = engine.load_map_cached(loaded.map_path())
            engine.prepare(grid, loaded.scenario)
            t_prep = time.perf_counter() - t_prep
            mm = medians(loaded, args.repeat)
            t = mm["total"]
            print(
                f"  {18 * nx:3d} x {55 * ny:3d}   {grid.width * grid.height:9d}   {t_prep * 1e3:17.1f}   "
                f"{t * 1e3:11.1f}   {300.0 / t:16.0f}   {mm['checks'] * 1e3:.1f} / {mm['drive'] * 1e3:.1f} / "
                f"{mm['sonar'] * 1e3:.1f}"
            )
    scenarios = Path(__file__).resolve().parents[1] / "scenarios"
    print("shipped scenarios (medians):")
    for name in args.scenarios:
        loaded = load_scenario(scenarios / f"{name}.yaml")
        timed_run(loaded)  # world and navigation grid of a changed world: built once per process
        mm = medians(loaded, args.repeat)
        d = loaded.scenario.duration_s
        print(
            f"  {name:22s} {d:5.0f} s: {mm['total'] * 1e3:6.1f} ms = {d / mm['total']:5.0f}x real time; "
            f"drive {mm['drive'] * 1e3:.1f}, sonar {mm['sonar'] * 1e3:.1f} ms"
        )


if __name__ == "__main__":
    main()
