"""Issue 11, bad values inside a valid MCAP log: every number is checked where it enters the localizer.

Each log is the simulated smoke run (12 s) rewritten message by message (``tests/robust_logs.py``), so the
file is well formed and only the values are bad. Each case either gives one ``error:`` line and exit 2,
or exit 0 with finite estimates and ONE ``warning:`` line that counts what was skipped or sorted.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import DATA_DIR, SCENARIO_DIR
from robust_logs import rewrite_mcap, with_stamp

from histloc_cli.cli.main import cli
from histloc_cli.errors import LogFormatError
from histloc_cli.log import cdr
from histloc_cli.log.reader import load_localization, load_simulation

NAN = float("nan")
INF = float("inf")


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 12 s smoke run and its estimates."""
    folder = tmp_path_factory.mktemp("robust_logs")
    text = (SCENARIO_DIR / "smoke.yaml").read_text()
    text = text.replace("../data/smoke.world", str(DATA_DIR / "smoke.world"))
    scenario = folder / "short.yaml"
    scenario.write_text(text.replace("duration_s: 45", "duration_s: 12"))
    runner = CliRunner()
    run = folder / "run.mcap"
    assert runner.invoke(cli, ["simulate", str(scenario), "-o", str(run)]).exit_code == 0
    loc = folder / "loc.mcap"
    assert runner.invoke(cli, ["localize", str(run), "-o", str(loc), "--no-timing"]).exit_code == 0
    return {"run": run, "loc": loc, "folder": folder}


def _localize(src: Path, out: Path, *extra: str) -> tuple[int, str, list[str]]:
    """Exit code, stderr and the warning texts of ``histloc localize src -o out`` in this process."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = CliRunner().invoke(cli, ["localize", str(src), "-o", str(out), "--no-timing", *extra])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exc_info
    return result.exit_code, result.stderr, [str(w.message) for w in caught]


def _one_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def _quat(msg: Any, q: tuple[float, float, float, float]) -> Any:
    pose = msg.pose.pose
    return msg._replace(pose=msg.pose._replace(pose=pose._replace(orientation=cdr.Quaternion(*q))))


def _mutate(base: dict[str, Path], name: str, edit: Any, topics: set[str] | None) -> Path:
    out = base["folder"] / f"{name}.mcap"
    assert rewrite_mcap(base["run"], out, edit, topics=topics) > 0
    return out


def test_one_nan_quaternion_is_skipped_not_propagated(base: dict[str, Path]) -> None:
    """One NaN in one /odom quaternion made 94 of 140 estimates NaN (and the report hid them)."""

    def edit(_t: str, _m: str, i: int, t: int, msg: Any) -> tuple[int, Any]:
        return (t, _quat(msg, (0.0, 0.0, NAN, 1.0))) if i == 40 else (t, msg)

    log = _mutate(base, "q_nan", edit, {"/odom"})
    out = base["folder"] / "loc_q_nan.mcap"
    code, stderr, texts = _localize(log, out)
    assert code == 0, stderr
    assert any("skipped 1 of 601 odometry messages on '/odom'" in w for w in texts), texts
    rec = load_localization(out)
    assert np.isfinite(rec.pose).all() and rec.pose.shape[0] > 30
    ref = load_localization(base["loc"])
    # one odometry sample of 601 less: the estimates stay close to those of the clean log
    assert np.max(np.hypot(*(rec.pose[:, :2] - ref.pose[:, :2]).T)) < 0.1


@pytest.mark.parametrize(
    ("name", "topic", "edit", "message"),
    [
        ("q_zero", "/odom", lambda m: _quat(m, (0.0, 0.0, 0.0, 0.0)),
         "fewer than two usable odometry messages"),
        ("x_inf", "/odom", lambda m: m._replace(pose=m.pose._replace(pose=m.pose.pose._replace(
            position=cdr.Point(INF, 0.0, 0.0)))), "fewer than two usable odometry messages"),
        ("rng_nan", "/sonar/range", lambda m: m._replace(range=NAN), "no usable range reading"),
        ("rng_neg", "/sonar/range", lambda m: m._replace(range=-1.0), "no usable range reading"),
        ("rng_zero", "/sonar/range", lambda m: m._replace(range=0.0), "no usable range reading"),
        ("rng_1e38", "/sonar/range", lambda m: m._replace(range=1e38), "no usable range reading"),
        ("stamps_0", "/odom", lambda m: with_stamp(m, 0), "span 0 s, less than one update_period_s"),
        ("map_res_nan", "/map", lambda m: m._replace(info=m.info._replace(resolution=NAN)),
         "/map: info.resolution: must be a finite number"),
        ("map_res_inf", "/map", lambda m: m._replace(info=m.info._replace(resolution=INF)), "got inf"),
        ("map_res_big", "/map", lambda m: m._replace(info=m.info._replace(resolution=1e30)), "m/cell"),
        ("map_width", "/map", lambda m: m._replace(info=m.info._replace(width=0)), "must be > 0 cells"),
        ("map_full", "/map", lambda m: m._replace(data=np.full(len(m.data), 100, dtype=np.int8)),
         "the map has no free cell"),
    ],
)
def test_bad_values_give_one_error(base: dict[str, Path], name: str, topic: str, edit: Any,
                                   message: str) -> None:
    log = _mutate(base, name, lambda _t, _m, _i, t, msg: (t, edit(msg)), {topic})
    out = base["folder"] / f"loc_{name}.mcap"
    code, stderr, _ = _localize(log, out)
    assert code == 2 and message in _one_error(stderr), stderr
    assert not out.exists()


def test_some_bad_ranges_are_counted_in_one_warning(base: dict[str, Path]) -> None:
    bad = {0: NAN, 1: -2.0, 2: 0.0}

    def edit(_t: str, _m: str, i: int, t: int, msg: Any) -> tuple[int, Any]:
        return (t, msg._replace(range=bad[i % 10])) if i % 10 in bad else (t, msg)

    log = _mutate(base, "rng_some", edit, {"/sonar/range"})
    out = base["folder"] / "loc_rng_some.mcap"
    code, stderr, texts = _localize(log, out)
    assert code == 0, stderr
    mine = [w for w in texts if "skipped" in w]
    assert len(mine) == 1 and "of 301 range readings on '/sonar/range'" in mine[0], texts
    n = int(mine[0].split("skipped ")[1].split(" of")[0])
    assert n == sum(1 for i in range(301) if i % 10 in bad)
    assert np.isfinite(load_localization(out).pose).all()


def test_nan_compass_is_skipped(base: dict[str, Path]) -> None:
    """``noise.compass.bias_deg: .nan`` made every estimate NaN; in a log, the readings are skipped."""
    log = _mutate(base, "compass_nan", lambda _t, _m, _i, t, msg: (t, msg._replace(data=NAN)),
                  {"/compass/heading"})
    out = base["folder"] / "loc_compass_nan.mcap"
    code, stderr, texts = _localize(log, out)
    assert code == 0, stderr
    assert any("compass readings on '/compass/heading'" in w for w in texts)
    assert np.isfinite(load_localization(out).pose).all()


def test_backwards_stamps_are_sorted_with_a_warning(base: dict[str, Path]) -> None:
    """Header stamps running backwards (neighbours' stamps swapped) are sorted, and said so."""

    def edit(_t: str, _m: str, i: int, t: int, msg: Any) -> tuple[int, Any]:
        stamp = cdr.ns_from_stamp(msg.header.stamp)
        if 100 <= i < 140:  # swap neighbours: stamp of i-1 for odd i, of i+1 for even i
            stamp += 20_000_000 if i % 2 == 0 else -20_000_000
        return (t, with_stamp(msg, stamp))

    log = _mutate(base, "odom_swapped", edit, {"/odom"})
    out = base["folder"] / "loc_odom_swapped.mcap"
    code, stderr, texts = _localize(log, out)
    assert code == 0, stderr
    assert any("sorted '/odom': 20 odometry stamps ran backwards" in w for w in texts), texts
    # 40 odometry samples 20 ms off their time: the estimates stay finite and close to the clean log's
    rec, ref = load_localization(out), load_localization(base["loc"])
    assert np.isfinite(rec.pose).all() and rec.pose.shape == ref.pose.shape
    assert np.max(np.hypot(*(rec.pose[:, :2] - ref.pose[:, :2]).T)) < 0.2


def test_log_time_jumping_back_is_reported(base: dict[str, Path]) -> None:
    def edit(_t: str, _m: str, i: int, t: int, msg: Any) -> tuple[int, Any]:
        return (t - 15_000_000_000, msg) if 50 <= i < 60 else (t, msg)

    log = _mutate(base, "logtime_back", edit, {"/compass/heading"})
    code, stderr, texts = _localize(log, base["folder"] / "loc_logtime_back.mcap")
    assert code == 0, stderr
    assert any("log times run backwards" in w and "/compass/heading" in w for w in texts), texts


def test_update_memory_cap(base: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = base["folder"] / "fast.yaml"
    cfg.write_text("update_period_s: 0.001\n")
    monkeypatch.setattr("histloc_cli.localize.inputs.UPDATE_MEMORY_CAP_BYTES", 2**20)
    code, stderr, _ = _localize(base["run"], base["folder"] / "loc_fast.mcap", "--config", str(cfg))
    line = _one_error(stderr)
    assert code == 2 and "update_period_s: " in line and "GiB, more than the cap" in line


def test_truncated_inside_its_only_chunk_warns(base: dict[str, Path]) -> None:
    """A log cut inside its only chunk said only "no '/map' topic"; the truncation is said first now."""
    data = base["run"].read_bytes()
    cut = base["folder"] / "cut.mcap"
    cut.write_bytes(data[: len(data) // 3])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = CliRunner().invoke(cli, ["localize", str(cut), "-o", str(base["folder"] / "x.mcap")])
    assert result.exit_code == 2
    _one_error(result.stderr)
    assert any("truncated" in str(w.message) for w in caught)


def test_report_refuses_lost_estimates(base: dict[str, Path], tmp_path: Path) -> None:
    """A loc.mcap with NaN estimates is refused, not evaluated over the estimates that are left."""

    def edit(_t: str, _m: str, i: int, t: int, msg: Any) -> tuple[int, Any]:
        if i < 10:
            return (t, msg)
        pose = msg.pose.pose
        lost = pose._replace(position=cdr.Point(NAN, NAN, 0.0))
        return (t, msg._replace(pose=msg.pose._replace(pose=lost)))

    bad = tmp_path / "loc_nan.mcap"
    rewrite_mcap(base["loc"], bad, edit, topics={"/localization/pose"})
    with pytest.raises(LogFormatError, match=r"non-finite values .* the estimates were lost"):
        load_localization(bad)
    result = CliRunner().invoke(cli, ["report", str(base["run"]), str(bad), "-o", str(tmp_path / "rep")])
    assert result.exit_code == 2 and "non-finite values" in _one_error(result.stderr)
    assert not (tmp_path / "rep").exists()


def test_simulation_log_with_nan_odometry_is_read_without_it(base: dict[str, Path], tmp_path: Path) -> None:
    def edit(_t: str, _m: str, i: int, t: int, msg: Any) -> tuple[int, Any]:
        return (t, _quat(msg, (0.0, 0.0, NAN, 1.0))) if i == 7 else (t, msg)

    bad = tmp_path / "run_nan.mcap"
    rewrite_mcap(base["run"], bad, edit, topics={"/odom"})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = load_simulation(bad)
    assert np.isfinite(rec.odom_pose).all() and rec.odom_pose.shape[0] == 600
    assert any("1 of 601 on /odom" in str(w.message) for w in caught)
    assert math.isfinite(float(rec.gt_pose.sum()))
