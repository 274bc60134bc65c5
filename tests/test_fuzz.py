"""Fuzz suite (issue 11): seeded random mutations of every input histloc reads, through the real CLI.

About 240 cases, generated from one seed (:data:`SEED`), each a mutation of a valid input:

* scenarios: a field set to NaN, inf, a huge, tiny, negative or zero number, a wrong type; a duplicated
  key; YAML-1.1-style floats; cut-off text (``histloc simulate``);
* text worlds: a number replaced, the text cut, binary bytes, a lost header (``simulate``);
* map_server maps: YAML values (resolution, origin, thresholds, negate, image), PGM header values, cut
  or corrupted images (``simulate``);
* localizer configs: a field set to a bad value, a misspelt or duplicated key (``localize --config``);
* MCAP logs: cut at random points, bit flips, message fields re-encoded with bad values (odometry pose and
  quaternion, ranges, cone angles, compass, map info, ``/tf_static``), stamps shuffled or shifted, log
  times moved back (``localize``); and estimate logs with lost estimates (``report``).

Every case runs in ONE child process (``tests/fuzz_child.py``) fed case after case, so the suite is fast
and a crash (a signal such as SIGSEGV) is attributed to its case; the child is restarted for the rest.
Asserted for each case: exit 0 with finite output (read back), or exit 2 with exactly one ``error:`` line;
never a signal, a traceback, any other exit code, a hang (:data:`CASE_TIMEOUT_S`) or a changed input
file (hashed before and after). A failure lists every offending case with its mutation.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import random
import select
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from conftest import DATA_DIR, REPO_ROOT, SCENARIO_DIR
from robust_logs import rewrite_mcap, with_stamp

from histloc_cli.log import cdr
from histloc_cli.maps import load_map, save_map_server

#: The suite's seed; ``HISTLOC_FUZZ_SEED=N`` explores another set of cases (CI runs the default).
SEED = int(os.environ.get("HISTLOC_FUZZ_SEED", "20261216"))
CASE_TIMEOUT_S = 60.0
CHILD = Path(__file__).with_name("fuzz_child.py")

BAD_NUMBERS: list[Any] = [
    float("nan"), float("inf"), float("-inf"), 1e300, -1e300, 1e9, -1.0, 0.0, 1e-9, 1e-300, -0.0, 2**70,
]
BAD_TYPES: list[Any] = ["abc", True, [1, 2], {"a": 1}, None, "1e3", ""]


@dataclass
class Case:
    """One CLI invocation on mutated input files."""

    kind: str
    what: str  # the mutation, for the failure message
    argv: list[str]
    inputs: list[Path]
    output: Path | None = None
    output_kind: str = ""  # "simulation", "localization", "report" or "" (nothing to read back)
    id: int = 0
    hashes: dict[str, str] = field(default_factory=dict)


def _sha(path: Path) -> str:
    h = hashlib.sha256()
    h.update(path.read_bytes())
    return h.hexdigest()


def _set(data: Any, path: tuple[Any, ...], value: Any) -> None:
    cur = data
    for part in path[:-1]:
        cur = cur[part]
    cur[path[-1]] = value


def _leaves(data: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a scalar leaf of ``data``."""
    out: list[tuple[Any, ...]] = []
    if isinstance(data, dict):
        for k, v in data.items():
            out += _leaves(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += _leaves(v, (*prefix, i))
    else:
        out.append(prefix)
    return out


def _dump(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=1000)


# --------------------------------------------------------------------------------------------- inputs


def _base_scenario(map_file: str, duration_s: float = 6.0) -> dict[str, Any]:
    sc = yaml.safe_load((SCENARIO_DIR / "smoke.yaml").read_text())
    sc["map"]["file"] = map_file
    sc["duration_s"] = duration_s
    sc.pop("expect", None)
    sc["robot"] = {
        "radius_m": 0.25,
        "sonar": {"firing_period_s": 0.04, "beam_width_deg": 30.0, "range_max_m": 5.0, "rays_per_beam": 7,
                  "transducers": [{"x_m": 0.1, "y_m": 0.0, "yaw_deg": 0.0},
                                  {"x_m": -0.1, "y_m": 0.0, "yaw_deg": 180.0}]},
        "compass": {"rate_hz": 10.0},
    }
    disturbance = {"x_m": 5.0, "y_m": 3.0, "radius_m": 1.0, "deflection_deg": 30}
    sc["noise"] = {"compass": {"bias_deg": 1.5, "sigma_deg": 1.0, "disturbances": [disturbance]},
                   "sonar": {"range": {"sigma_m": 0.01}}, "odometry": {"actual": {"ed": 1.004, "eb": 1.02}}}
    sc["rates"] = {"ground_truth_hz": 50.0, "odom_hz": 50.0, "physics_hz": 100.0}
    sc["navigation"] = {"resolution_m": 0.1, "lookahead_m": 0.5}
    sc["events"] = [{"type": "kidnap", "time_s": 3.0, "to": {"x_m": 8.5, "y_m": 3.8, "yaw_deg": 90.0}},
                    {"type": "sensor_failure", "time_s": 4.0, "duration_s": 1.0, "sensor": "compass"}]
    return sc


#: Fields whose huge values would legitimately run long (a 1e9 s run is refused, but 86 400 s is valid).
_NO_HUGE = {"duration_s", "time_s", "physics_hz", "ground_truth_hz", "odom_hz", "rate_hz"}


def _scenario_cases(rng: random.Random, folder: Path, map_file: str, n: int) -> list[Case]:
    base = _base_scenario(map_file)
    leaves = [p for p in _leaves(base) if p[0] not in ("schema_version", "name", "description", "map")]
    cases: list[Case] = []
    for i in range(n):
        sc = copy.deepcopy(base)
        roll = rng.random()
        if roll < 0.7:
            path = rng.choice(leaves)
            pool = BAD_NUMBERS + BAD_TYPES
            if path[-1] in _NO_HUGE:
                pool = [v for v in pool if not (isinstance(v, float | int) and not isinstance(v, bool)
                                                and abs(v) > 1e4)]
            value = rng.choice(pool)
            _set(sc, path, value)
            text, what = _dump(sc), f"{'.'.join(map(str, path))} = {value!r}"
        elif roll < 0.8:
            lines = _dump(sc).splitlines()
            j = rng.randrange(1, len(lines))
            text, what = "\n".join(lines[: j + 1] + [lines[j]] + lines[j + 1 :]) + "\n", f"line {j + 1} twice"
        elif roll < 0.9:
            full = _dump(sc)
            cut = rng.randrange(len(full))
            text, what = full[:cut], f"cut at char {cut}"
        else:
            raw = bytearray(_dump(sc).encode())
            for _ in range(rng.randint(1, 4)):
                raw[rng.randrange(len(raw))] = rng.randrange(256)
            text, what = raw.decode("utf-8", errors="replace"), "byte flips"
        path_in = folder / f"sc_{i}.yaml"
        path_in.write_text(text)
        out = folder / f"sc_{i}.mcap"
        cases.append(Case("scenario", what, ["simulate", str(path_in), "-o", str(out)], [path_in], out,
                          "simulation"))
    return cases


def _world_cases(rng: random.Random, folder: Path, n: int) -> list[Case]:
    text = (DATA_DIR / "smoke.world").read_text()
    lines = text.splitlines()
    cases: list[Case] = []
    for i in range(n):
        roll = rng.random()
        if roll < 0.6:
            numbered = [k for k, ln in enumerate(lines) if ln.split("#")[0].split()[1:]]
            k = rng.choice(numbered)
            words = lines[k].split("#")[0].split()
            j = rng.randrange(1, len(words))
            value = rng.choice(["nan", "inf", "-inf", "1e300", "-5", "0", "1e-300", "x", "1e6"])
            words[j] = value
            new = lines[:k] + [" ".join(words)] + lines[k + 1 :]
            data, what = ("\n".join(new) + "\n").encode(), f"line {k + 1} word {j} = {value}"
        elif roll < 0.8:
            cut = rng.randrange(len(text))
            data, what = text[:cut].encode(), f"cut at char {cut}"
        elif roll < 0.9:
            data, what = bytes(rng.randrange(256) for _ in range(400)), "binary"
        else:
            data, what = "\n".join(lines[1:]).encode(), "no header"
        world = folder / f"w_{i}.world"
        world.write_bytes(data)
        sc = folder / f"w_{i}.yaml"
        sc.write_text(_dump(_base_scenario(world.name)))
        out = folder / f"w_{i}.mcap"
        cases.append(Case("world", what, ["simulate", str(sc), "-o", str(out)], [sc, world], out,
                          "simulation"))
    return cases


def _map_cases(rng: random.Random, folder: Path, n: int) -> list[Case]:
    grid = load_map(DATA_DIR / "smoke.world")
    ref = folder / "ref_map.yaml"
    save_map_server(grid, ref)
    pgm = ref.with_suffix(".pgm").read_bytes()
    meta = yaml.safe_load(ref.read_text())
    header_end = pgm.index(b"255\n") + 4
    cases: list[Case] = []
    for i in range(n):
        sub = folder / f"m_{i}"
        sub.mkdir()
        m = dict(meta)
        image = pgm
        roll = rng.random()
        if roll < 0.45:
            key = rng.choice(["resolution", "origin", "occupied_thresh", "free_thresh", "negate", "image",
                              "mode"])
            value: Any = rng.choice(BAD_NUMBERS + BAD_TYPES)
            if key == "origin" and rng.random() < 0.5:
                value = [0.0, rng.choice(BAD_NUMBERS), 0.0]
            m[key] = value
            what = f"{key} = {value!r}"
        elif roll < 0.7:
            w, h = pgm[3:header_end].split()[:2]
            tokens = [w, h, b"255"]
            j = rng.randrange(3)
            tokens[j] = rng.choice([b"-1", b"0", b"99999", b"abc", b"-200", b"65536", b"1"])
            image = b"P5\n" + b" ".join(tokens[:2]) + b"\n" + tokens[2] + b"\n" + pgm[header_end:]
            what = f"PGM header token {j} = {tokens[j]!r}"
        elif roll < 0.85:
            cut = rng.randrange(len(pgm))
            image, what = pgm[:cut], f"PGM cut at byte {cut}"
        else:
            image = b"\x89PNG\r\n\x1a\n" + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
            what = "corrupt PNG"
        img_name = "m.png" if image.startswith(b"\x89PNG") else "m.pgm"
        if "image" not in what:
            m["image"] = img_name
        (sub / img_name).write_bytes(image)
        my = sub / "m.yaml"
        my.write_text(_dump(m))
        sc = sub / "s.yaml"
        sc.write_text(_dump(_base_scenario("m.yaml")))
        out = sub / "run.mcap"
        cases.append(Case("map", what, ["simulate", str(sc), "-o", str(out)], [sc, my, sub / img_name], out,
                          "simulation"))
    return cases


_CONFIG_BASE: dict[str, Any] = {
    "update_period_s": 0.32,
    "min_readings_per_update": 6,
    "local_grid": {"size_cells": 60, "resolution_m": 0.1, "window_readings": 24, "window_max_age_s": 4.0,
                   "arc_thickness_m": 0.1, "compass_gate_deg": 6.0},
    "hybrid_map": {"node_spacing_m": 0.5, "visibility_rays": 720, "pad_cells": 30, "cache": False},
    "match": {"global_shift_cells": 5, "likelihood_exponent": 8.0, "channel_weights": [1, 1, 0]},
    "imm": {"p_stay": 0.95, "measurement_sigma_m": 0.08,
            "models": [{"name": "a", "sigma_floor_m": 0.005, "sigma_per_m": 0.03},
                       {"name": "b", "sigma_floor_m": 0.05, "sigma_per_m": 0.25}]},
    "hypotheses": {"max_hypotheses": 30, "gamma_factor": 0.05, "merge_distance_m": 0.4},
    "gating": {"gate_chi2": 9.21, "max_gate_cells": 8, "min_gate_cells": 2},
    "orientation": {"k": 0.95, "sectors": 360, "max_shift_deg": 10.0},
    "output": {"belief_period_s": 1.0},
    "sensor": {"sonar_range_max_m": 5.0, "sonar_beam_width_deg": 30.0},
}

#: Config fields whose extreme (valid) values would only make a case slow, not wrong.
_CONFIG_SLOW = {"visibility_rays", "sectors", "size_cells", "max_hypotheses", "window_readings"}


def _config_cases(rng: random.Random, folder: Path, run: Path, n: int) -> list[Case]:
    leaves = [p for p in _leaves(_CONFIG_BASE) if p[-1] not in ("cache", "name")]
    cases: list[Case] = []
    for i in range(n):
        cfg = copy.deepcopy(_CONFIG_BASE)
        roll = rng.random()
        if roll < 0.75:
            path = rng.choice(leaves)
            pool = BAD_NUMBERS + BAD_TYPES
            if path[-1] in _CONFIG_SLOW or (len(path) > 1 and path[-2] in _CONFIG_SLOW):
                pool = [v for v in pool if not (isinstance(v, float | int) and not isinstance(v, bool)
                                                and abs(v) > 100)]
            value = rng.choice(pool)
            _set(cfg, path, value)
            text, what = _dump(cfg), f"{'.'.join(map(str, path))} = {value!r}"
        elif roll < 0.9:
            text, what = _dump(cfg).replace("update_period_s", "update_perod_s"), "misspelt key"
        else:
            text, what = _dump(cfg) + "update_period_s: 0.5\n", "duplicate key"
        path_in = folder / f"cfg_{i}.yaml"
        path_in.write_text(text)
        out = folder / f"cfg_{i}.mcap"
        cases.append(Case("config", what, ["localize", str(run), "--config", str(path_in), "-o", str(out),
                                           "--no-timing"], [run, path_in], out, "localization"))
    return cases


def _quat(msg: Any, q: cdr.Quaternion) -> Any:
    pose = msg.pose.pose
    return msg._replace(pose=msg.pose._replace(pose=pose._replace(orientation=q)))


def _pos(msg: Any, x: float, y: float) -> Any:
    pose = msg.pose.pose
    return msg._replace(pose=msg.pose._replace(pose=pose._replace(position=cdr.Point(x, y, 0.0))))


def _value_edit(rng: random.Random) -> tuple[str, str, Callable[[Any, float], Any]]:
    """(topic, field, function(msg, bad value) -> msg) for one field of one topic."""
    options: list[tuple[str, str, Callable[[Any, float], Any]]] = [
        ("/odom", "position.x", lambda m, v: _pos(m, v, m.pose.pose.position.y)),
        ("/odom", "position.y", lambda m, v: _pos(m, m.pose.pose.position.x, v)),
        ("/odom", "orientation.z", lambda m, v: _quat(m, m.pose.pose.orientation._replace(z=v))),
        ("/odom", "orientation = 0", lambda m, v: _quat(m, cdr.Quaternion(0.0, 0.0, 0.0, 0.0))),
        ("/odom", "orientation.w", lambda m, v: _quat(m, m.pose.pose.orientation._replace(w=v))),
        ("/sonar/range", "range", lambda m, v: m._replace(range=v)),
        ("/sonar/range", "field_of_view", lambda m, v: m._replace(field_of_view=v)),
        ("/sonar/range", "max_range", lambda m, v: m._replace(max_range=v)),
        ("/sonar/range", "frame_id", lambda m, v: m._replace(header=m.header._replace(frame_id="sonar_99"))),
        ("/compass/heading", "data", lambda m, v: m._replace(data=v)),
        ("/map", "info.resolution", lambda m, v: m._replace(info=m.info._replace(resolution=v))),
        ("/map", "info.width", lambda m, v: m._replace(info=m.info._replace(width=int(abs(v)) % 2**32
                                                                             if math.isfinite(v) else 0))),
        ("/map", "info.height", lambda m, v: m._replace(info=m.info._replace(height=int(abs(v)) % 2**32
                                                                               if math.isfinite(v) else 0))),
        ("/map", "origin.x", lambda m, v: m._replace(info=m.info._replace(origin=m.info.origin._replace(
            position=cdr.Point(v, 0.0, 0.0))))),
        ("/tf_static", "translation.x", lambda m, v: m._replace(transforms=tuple(
            t._replace(transform=t.transform._replace(translation=cdr.Vector3(v, 0.0, 0.0)))
            for t in m.transforms))),
        ("/tf_static", "rotation.z", lambda m, v: m._replace(transforms=tuple(
            t._replace(transform=t.transform._replace(rotation=t.transform.rotation._replace(z=v)))
            for t in m.transforms))),
    ]
    return rng.choice(options)


def _log_cases(rng: random.Random, folder: Path, run: Path, n: int) -> list[Case]:
    data = run.read_bytes()
    cases: list[Case] = []
    for i in range(n):
        bad = folder / f"log_{i}.mcap"
        roll = rng.random()
        if roll < 0.15:
            cut = rng.randrange(len(data))
            bad.write_bytes(data[:cut])
            what = f"cut at byte {cut} of {len(data)}"
        elif roll < 0.35:
            flipped = bytearray(data)
            spots = [rng.randrange(len(data)) for _ in range(rng.randint(1, 6))]
            for s in spots:
                flipped[s] ^= 1 << rng.randrange(8)
            bad.write_bytes(bytes(flipped))
            what = f"bits flipped at {spots}"
        elif roll < 0.8:
            topic, name, fn = _value_edit(rng)
            value = rng.choice([float("nan"), float("inf"), float("-inf"), 1e38, -1.0, 0.0, 1e9, -1e9])
            share = rng.choice(["one", "some", "all"])
            pick = rng.randrange(1000)

            def edit(_t: str, _m: str, idx: int, t: int, msg: Any, fn: Any = fn, value: float = value,
                     share: str = share, pick: int = pick) -> tuple[int, Any]:
                hit = (share == "all" or (share == "some" and idx % 7 == pick % 7)
                       or (share == "one" and idx == pick % 50))
                return (t, fn(msg, value)) if hit else (t, msg)

            rewrite_mcap(run, bad, edit, topics={topic})
            what = f"{topic} {name} = {value!r} ({share})"
        else:
            topic = rng.choice(["/odom", "/sonar/range", "/compass/heading"])
            mode = rng.choice(["shuffle stamps", "stamps 0", "log time back 15 s", "stamps reversed"])
            order = list(range(2000))
            rng.shuffle(order)

            def edit2(_t: str, _m: str, idx: int, t: int, msg: Any, mode: str = mode,
                      order: list[int] = order) -> tuple[int, Any]:
                has_header = hasattr(msg, "header")
                if mode == "log time back 15 s":
                    return (t - 15_000_000_000 if idx >= 40 else t, msg)
                if not has_header:
                    return (t + (order[idx % 2000] - 1000) * 1_000_000, msg)
                stamp = cdr.ns_from_stamp(msg.header.stamp)
                if mode == "stamps 0":
                    return (t, with_stamp(msg, 0))
                if mode == "stamps reversed":
                    return (t, with_stamp(msg, max(0, 2 * 1_704_067_200_000_000_000 + 6_000_000_000 - stamp)))
                return (t, with_stamp(msg, stamp + (order[idx % 2000] - 1000) * 1_000_000))

            rewrite_mcap(run, bad, edit2, topics={topic})
            what = f"{topic}: {mode}"
        out = folder / f"log_{i}.loc.mcap"
        cases.append(Case("log", what, ["localize", str(bad), "-o", str(out), "--no-timing"], [bad], out,
                          "localization"))
    return cases


def _report_cases(rng: random.Random, folder: Path, run: Path, loc: Path, n: int) -> list[Case]:
    cases: list[Case] = []
    for i in range(n):
        bad = folder / f"rep_{i}.loc.mcap"
        value = rng.choice([float("nan"), float("inf")])

        def edit(_t: str, _m: str, idx: int, t: int, msg: Any, value: float = value) -> tuple[int, Any]:
            return (t, _pos(msg, value, value)) if idx >= 5 else (t, msg)

        rewrite_mcap(loc, bad, edit, topics={"/localization/pose"})
        out = folder / f"rep_{i}"
        cases.append(Case("report", f"/localization/pose = {value!r} from the 6th on",
                          ["report", str(run), str(bad), "-o", str(out)], [run, bad], out, "report"))
    return cases


# ----------------------------------------------------------------------------------------------- runner


class _Child:
    """The fuzz child process (see ``tests/fuzz_child.py``)."""

    def __init__(self, cwd: Path) -> None:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), env.get("PYTHONPATH", "")])
        self.proc = subprocess.Popen([sys.executable, str(CHILD)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=cwd, env=env,
                                     text=True, bufsize=1)
        first = self._read(120.0)
        assert first is not None and first.get("ready"), "the fuzz child did not start"

    def _read(self, timeout_s: float) -> dict[str, Any] | None:
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        if not ready:
            return None
        line = self.proc.stdout.readline()
        return json.loads(line) if line else {"eof": True}

    def run(self, case: Case) -> dict[str, Any]:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(json.dumps({"id": case.id, "argv": case.argv}) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            return {"died": self.proc.wait()}
        got = self._read(CASE_TIMEOUT_S)
        if got is None:
            self.proc.kill()
            self.proc.wait()
            return {"hang": True}
        if got.get("eof"):
            return {"died": self.proc.wait()}
        return got

    def close(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def _check_output(case: Case) -> str | None:
    """None if the output of a successful case exists and is finite, else what is wrong."""
    from histloc_cli.log.reader import load_localization, load_simulation

    if case.output is None or not case.output_kind:
        return None
    if not case.output.exists():
        return f"exit 0 but {case.output} was not written"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning while reading our own output = a non-finite value in it
        try:
            if case.output_kind == "simulation":
                rec = load_simulation(case.output)
                arrays = [rec.gt_pose, rec.odom_pose, rec.compass_heading_rad]
            elif case.output_kind == "localization":
                loc = load_localization(case.output)
                arrays = [loc.pose, loc.pose_cov, loc.baseline_odom_pose, loc.baseline_compass_pose]
            else:
                metrics = json.loads((case.output / "metrics.json").read_text())
                arrays = []
                del metrics
        except Exception as exc:  # noqa: BLE001 - anything here is the finding
            return f"exit 0 but its output does not read back: {type(exc).__name__}: {exc}"
    for a in arrays:
        if not np.isfinite(np.asarray(a, dtype=np.float64)).all():
            return "exit 0 but the output holds non-finite values"
    return None


def _verdict(case: Case, got: dict[str, Any]) -> str | None:
    if got.get("hang"):
        return f"no answer within {CASE_TIMEOUT_S:g} s (hang)"
    if "died" in got:
        return f"the process died (return code {got['died']}: a signal?)"
    if got.get("traceback"):
        return "traceback: " + got["traceback"].strip().splitlines()[-1]
    stderr: str = got["stderr"]
    if "Traceback" in stderr:
        return "traceback on stderr"
    errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    if got["exit"] == 2:
        if len(errors) != 1:
            return f"exit 2 with {len(errors)} error lines: {stderr!r}"
    elif got["exit"] == 0:
        if errors:
            return f"exit 0 with an error line: {errors[0]}"
        problem = _check_output(case)
        if problem:
            return problem
    else:
        return f"exit code {got['exit']}: {stderr.strip()[-300:]!r}"
    for p in case.inputs:
        if p.exists() and _sha(p) != case.hashes.get(str(p)):
            return f"input {p} changed"
        if not p.exists() and str(p) in case.hashes:
            return f"input {p} was removed"
    return None


def _make_cases(folder: Path) -> list[Case]:
    rng = random.Random(SEED)
    folder.mkdir(parents=True, exist_ok=True)
    sc_dir = folder / "scenarios"
    sc_dir.mkdir()
    world = sc_dir / "smoke.world"
    world.write_bytes((DATA_DIR / "smoke.world").read_bytes())
    base_sc = folder / "base.yaml"
    base_sc.write_text(_dump(_base_scenario(str(world))))
    run = folder / "base.mcap"
    loc = folder / "base.loc.mcap"
    from click.testing import CliRunner

    from histloc_cli.cli.main import cli

    runner = CliRunner()
    res = runner.invoke(cli, ["simulate", str(base_sc), "-o", str(run)])
    assert res.exit_code == 0, res.stderr
    res = runner.invoke(cli, ["localize", str(run), "-o", str(loc), "--no-timing"])
    assert res.exit_code == 0, res.stderr
    sub = {name: folder / name for name in ("worlds", "maps", "configs", "logs", "reports")}
    for d in sub.values():
        d.mkdir()
    cases = (
        _scenario_cases(rng, sc_dir, "smoke.world", 95)
        + _world_cases(rng, sub["worlds"], 30)
        + _map_cases(rng, sub["maps"], 30)
        + _config_cases(rng, sub["configs"], run, 25)
        + _log_cases(rng, sub["logs"], run, 60)
        + _report_cases(rng, sub["reports"], run, loc, 2)
    )
    for i, case in enumerate(cases):
        case.id = i
        case.hashes = {str(p): _sha(p) for p in case.inputs if p.exists()}
    return cases


def run_cases(cases: list[Case], cwd: Path) -> list[tuple[Case, str]]:
    """Run every case in a child process (restarted after a crash or hang); the failures with why."""
    failures: list[tuple[Case, str]] = []
    child = _Child(cwd)
    try:
        for case in cases:
            got = child.run(case)
            verdict = _verdict(case, got)
            if verdict is not None:
                failures.append((case, verdict))
            if "died" in got or got.get("hang"):
                child = _Child(cwd)
    finally:
        child.close()
    return failures


def test_fuzz(tmp_path: Path) -> None:
    start = time.monotonic()
    cases = _make_cases(tmp_path / "fuzz")
    assert 200 <= len(cases) <= 300
    failures = run_cases(cases, tmp_path)
    elapsed = time.monotonic() - start
    kinds = sorted({c.kind for c in cases})
    summary = "\n".join(f"  [{c.id} {c.kind}] {c.what}: {why}\n    histloc {' '.join(c.argv)}"
                        for c, why in failures)
    assert not failures, f"{len(failures)} of {len(cases)} fuzz cases failed ({elapsed:.0f} s):\n{summary}"
    print(f"fuzz: {len(cases)} cases ({', '.join(kinds)}) in {elapsed:.1f} s, all passed")


def test_a_crashing_case_is_attributed(tmp_path: Path) -> None:
    """The runner itself: a case during which the child dies by a signal (as by a segfault in a compiled
    kernel) is reported as that case, and a new child runs the cases after it."""
    ok = Case("probe", "validate smoke", ["validate", str(SCENARIO_DIR / "smoke.yaml")], [], None, "", 0)
    boom = Case("probe", "killed", ["--version"], [], None, "", 1)
    child = _Child(tmp_path)
    try:
        assert _verdict(ok, child.run(ok)) is None
        child.proc.send_signal(signal.SIGSEGV)
        child.proc.wait(timeout=30)
        got = child.run(boom)
        assert "died" in got and "died (return code -11" in (_verdict(boom, got) or "")
    finally:
        child.close()
    child = _Child(tmp_path)
    try:
        assert _verdict(ok, child.run(ok)) is None
    finally:
        child.close()
