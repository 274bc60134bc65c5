"""First-run compilation: what a fresh install pays before its first result, and where it goes.

In a fresh process on an empty numba cache (a temporary ``NUMBA_CACHE_DIR``) and an empty hybrid-map
cache (``HISTLOC_CACHE``), runs ``histloc simulate`` and ``histloc localize`` on the paper's scenario
and records numba's ``numba:compile`` events (fired only on a cache miss): seconds per kernel that the
commands call from Python (its callees included), and how many type signatures each kernel got. Then the
same commands in a second fresh process on the now warm cache: no compilation at all is the target. Then
``python -m histloc_cli.warmup`` (what ``make venv`` runs) on another empty cache, and the demo's
commands after it. The numbers feed :data:`histloc_cli.jit.ENTRY_KERNEL_COMPILE_S` (the estimate the
compile notice prints).

    .venv/bin/python bench/bench_compile.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "paper_office.yaml"

_CHILD = r"""
import json, sys, time
from collections import defaultdict
from numba.core import event as ev

class Listener(ev.Listener):
    def __init__(self):
        self.stack = []
        self.top = []
        self.sigs = defaultdict(set)
    def on_start(self, event):
        self.stack.append(time.perf_counter())
    def on_end(self, event):
        t0 = self.stack.pop()
        d = event.data["dispatcher"]
        name = f"{d.py_func.__module__}.{d.py_func.__name__}"
        if name.startswith("histloc_cli."):
            self.sigs[name].add(str(event.data["args"]))
        if not self.stack:
            self.top.append((name, time.perf_counter() - t0))

listener = Listener()
ev.register("numba:compile", listener)
from histloc_cli.cli.main import cli
out = {}
for step, argv in json.loads(sys.argv[1]):
    listener.top.clear()
    t0 = time.perf_counter()
    try:
        cli.main(args=argv, prog_name="histloc", standalone_mode=False)
    except SystemExit:
        pass
    out[step] = {"wall_s": time.perf_counter() - t0, "top": listener.top[:]}
out["signatures"] = {k: len(v) for k, v in listener.sigs.items()}
print(json.dumps(out))
"""


def run_child(steps: list[tuple[str, list[str]]], env: dict[str, str]) -> dict[str, object]:
    done = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(steps)], env=env, check=True,
                          capture_output=True, text=True)  # fmt: skip
    return json.loads(done.stdout.strip().splitlines()[-1])


def report(label: str, result: dict[str, object]) -> None:
    for step in ("simulate", "localize"):
        info = result[step]
        assert isinstance(info, dict)
        top = info["top"]
        total = sum(s for _n, s in top)
        print(f"{label}, {step}: {info['wall_s']:.1f} s wall, {total:.1f} s compiling {len(top)} kernels")
        for name, seconds in sorted(top, key=lambda x: -x[1])[:8]:
            print(f"    {seconds:5.1f} s  {name}")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        run = str(Path(tmp) / "run.mcap")
        steps = [("simulate", ["simulate", str(SCENARIO), "-o", run, "--seed", "7"]),
                 ("localize", ["localize", run, "-o", str(Path(tmp) / "loc.mcap")])]  # fmt: skip
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba"),
               "HISTLOC_CACHE": str(Path(tmp) / "hm")}  # fmt: skip
        cold = run_child(steps, env)
        report("empty cache", cold)
        sigs = cold["signatures"]
        assert isinstance(sigs, dict)
        several = {k: v for k, v in sigs.items() if v > 1}
        print(f"kernels compiled for several type signatures: {several or 'none'}")
        report("second run (cache warm)", run_child(steps, env))
        env2 = {**env, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba2"), "HISTLOC_CACHE": str(Path(tmp) / "hm2")}
        t0 = time.perf_counter()
        warm = [sys.executable, "-m", "histloc_cli.warmup", "--root", str(ROOT)]
        subprocess.run(warm, env=env2, check=True, capture_output=True)
        print(f"python -m histloc_cli.warmup on an empty cache (make venv): {time.perf_counter() - t0:.1f} s")
        report("after the warm-up", run_child(steps, env2))
        print(f"machine load (1/5/15 min) at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
