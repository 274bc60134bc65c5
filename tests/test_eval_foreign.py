"""``histloc report`` on logs histloc did not write: rosbags-written ROS 2 MCAPs with no histloc metadata,
the truth on another topic or in another type (``--truth-topic``), no compass, and an odometry frame that
is rotated and shifted against ``map``.

The trajectories are the synthetic ones of ``eval_fixtures`` (no simulator), written message by message
with rosbags' rosbag2 writer; the estimates are a histloc localization log (histloc's writer) made for the
same run and, once, a foreign ``PoseWithCovarianceStamped`` topic.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import eval_fixtures as fx
import numpy as np
import pytest
from click.testing import CliRunner
from foreign_logs import write_rosbag2

from histloc_cli.errors import LogFormatError
from histloc_cli.evaluate import report as rep
from histloc_cli.evaluate.metrics import evaluate_run
from histloc_cli.evaluate.relations import parse_relations, relations_metrics, resolve_stamps
from histloc_cli.evaluate.report import RunMismatchError, write_report
from histloc_cli.evaluate.truth import MissingTruthError, RunTopics, load_run
from histloc_cli.log.writer import write_localization

ODOM_OFFSET = (12.0, -3.5, 2.2)  # odom frame against map: x [m], y [m], yaw [rad]
PS = "geometry_msgs/msg/PoseStamped"
PWCS = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOM = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"


@pytest.fixture(scope="module")
def case() -> dict[str, Any]:
    run = fx.make_run(kidnap_s=None, duration_s=40.0)
    return {"run": run, "loc": fx.make_localization(run)}


@pytest.fixture(scope="module")
def make_log(tmp_path_factory: pytest.TempPathFactory, case: dict[str, Any]) -> Callable[..., Path]:
    """``make_log(name, truth_topic, truth_type, odom_offset=None, odom=True)``: the run as a foreign log."""
    base = tmp_path_factory.mktemp("foreign")
    run = case["run"]

    def make(
        name: str,
        truth_topic: str = "/ground_truth/pose",
        truth_type: str = PS,
        *,
        odom_offset: tuple[float, float, float] | None = ODOM_OFFSET,
        odom: bool = True,
    ) -> Path:
        msgs = fx.pose_messages(run.gt_t_ns, run.gt_pose, truth_topic, truth_type)
        if odom:
            pose = fx.rigid(run.odom_pose, odom_offset) if odom_offset is not None else run.odom_pose
            msgs += fx.pose_messages(run.odom_t_ns, pose, "/odom", ODOM, frame="odom")
        return write_rosbag2(base / name, msgs)

    return make


def _loc_file(path: Path, case: dict[str, Any], source_log: str) -> Path:
    loc = fx.make_localization(case["run"], source_log=source_log)
    write_localization(loc, path)
    return path


def test_report_on_a_log_without_histloc_metadata(
    make_log: Callable[..., Path], case: dict[str, Any], tmp_path: Path
) -> None:
    run_path = make_log("plain")
    loc = _loc_file(tmp_path / "loc.mcap", case, run_path.name)
    result = write_report(run_path, [loc], tmp_path / "report")
    m = result.metrics
    assert set(m["methods"]) == {"histloc", "odometry"}  # no compass in the log: no compass method
    assert m["run"]["scenario"] == run_path.stem and m["run"]["seed"] is None
    assert m["run"]["source"]["kind"] == "ROS 2 log" and m["run"]["source"]["compass_topic"] is None
    assert "no compass baseline" in m["baselines"]
    # the same numbers as evaluating the records directly (the odometry frame does not matter)
    direct = json.loads(json.dumps(evaluate_run(case["run"], {"histloc": case["loc"]})))
    for method in ("histloc", "odometry"):
        for key in ("position_rmse_m", "orientation_rmse_deg", "convergence_time_s", "held_lock_distance_m"):
            assert m["methods"][method][key] == pytest.approx(direct["methods"][method][key], abs=1e-9), key
    md = (tmp_path / "report" / "report.md").read_text()
    assert "ground truth from `/ground_truth/pose`" in md and "seed None" not in md
    assert (tmp_path / "report" / "figures" / "trajectories.png").is_file()


def test_odometry_baseline_does_not_depend_on_the_odom_frame(
    make_log: Callable[..., Path], case: dict[str, Any]
) -> None:
    a = load_run(make_log("odom_rotated", odom_offset=ODOM_OFFSET))
    b = load_run(make_log("odom_aligned", odom_offset=None))
    c = load_run(make_log("odom_other", odom_offset=(-40.0, 7.0, -1.0)))
    loc = case["loc"]
    ma, mb, mc = (evaluate_run(r, {"histloc": loc})["methods"]["odometry"] for r in (a, b, c))
    assert ma["position_rmse_m"] > 0.05  # real drift, not zero
    for key in ("position_rmse_m", "orientation_rmse_deg", "relative_error_per_m", "held_lock_time_s"):
        assert ma[key] == pytest.approx(mb[key], abs=1e-9)
        assert mc[key] == pytest.approx(mb[key], abs=1e-9)
    # and it starts at the true start pose
    assert ma["position_max_m"] == pytest.approx(mb["position_max_m"], abs=1e-9)


@pytest.mark.parametrize("truth_type", [PS, PWCS, ODOM, TF])
def test_truth_topic_of_every_accepted_type(
    make_log: Callable[..., Path], case: dict[str, Any], truth_type: str
) -> None:
    topic = "/tf" if truth_type == TF else "/mocap/robot"
    run_log = load_run(
        make_log(f"truth_{truth_type.split('/')[-1]}", topic, truth_type), topics=RunTopics(truth=topic)
    )
    m = evaluate_run(run_log, {"histloc": case["loc"]})
    direct = evaluate_run(case["run"], {"histloc": case["loc"]})["methods"]["histloc"]
    assert m["methods"]["histloc"]["position_rmse_m"] == pytest.approx(direct["position_rmse_m"], abs=1e-9)
    assert m["run"]["source"]["truth_topic"] == topic
    assert m["run"]["ground_truth_samples"] == case["run"].gt_t_ns.size
    np.testing.assert_array_equal(run_log.record.gt_t_ns, case["run"].gt_t_ns)
    np.testing.assert_allclose(run_log.record.gt_pose[:, :2], case["run"].gt_pose[:, :2], atol=1e-12)


def test_missing_truth_names_the_file_and_its_topics(make_log: Callable[..., Path], tmp_path: Path) -> None:
    run_path = make_log("mocap", "/mocap/robot", PWCS)
    loc = tmp_path / "loc.mcap"
    loc.write_bytes(b"")  # never read: the run fails first
    with pytest.raises(MissingTruthError) as info:
        write_report(run_path, [loc], tmp_path / "r")
    text = str(info.value)
    assert "\n" not in text and info.value.exit_code == 2
    assert text.startswith(f"{run_path}: /ground_truth/pose: no ground truth")
    assert "/mocap/robot (geometry_msgs/msg/PoseWithCovarianceStamped)" in text and "/odom" in text
    assert not (tmp_path / "r").exists()
    with pytest.raises(LogFormatError, match=r"mocap\.mcap: /nope: no ground truth"):
        load_run(run_path, topics=RunTopics(truth="/nope"))


def test_foreign_estimate_file_and_run_without_odometry(
    make_log: Callable[..., Path], case: dict[str, Any], tmp_path: Path
) -> None:
    run_log = load_run(make_log("no_odom", odom=False))
    loc = case["loc"]
    est = write_rosbag2(
        tmp_path / "amcl", fx.pose_messages(loc.pose_t_ns, loc.pose, "/localization/pose", PWCS)
    )
    record = rep._read_localization(est)
    rep.check_inputs(run_log, Path("no_odom.mcap"), record, est)  # says nothing about its run: accepted
    assert rep.estimate_names([est], [rep.method_of(record)]) == [est.stem]  # named after the file
    m = evaluate_run(run_log, {est.stem: record})
    assert set(m["methods"]) == {est.stem}  # no odometry: no baselines
    got = m["methods"][est.stem]
    direct = evaluate_run(case["run"], {"histloc": loc})["methods"]["histloc"]
    for key in ("position_rmse_m", "orientation_rmse_deg", "convergence_time_s", "held_lock_time_s"):
        assert got[key] == pytest.approx(direct[key], abs=1e-9), key
    assert got["confidently_wrong_s"] is None  # no diagnostics in a foreign file
    np.testing.assert_allclose(record.pose_cov[:, 0, 0], 0.01)


def test_run_mismatch_without_histloc_metadata(
    make_log: Callable[..., Path], case: dict[str, Any], tmp_path: Path
) -> None:
    run_path = make_log("mismatch")
    loc = _loc_file(tmp_path / "loc.mcap", case, "some_other_log.mcap")
    with pytest.raises(RunMismatchError, match=r"loc\.mcap: metadata\.source_log: .*'some_other_log\.mcap'"):
        write_report(run_path, [loc], tmp_path / "r")
    assert not (tmp_path / "r").exists()


def test_relations_through_the_cli(
    make_log: Callable[..., Path], case: dict[str, Any], tmp_path: Path
) -> None:
    """Relations made from the truth itself (the truth given with --truth-topic): the odometry baseline's
    relation error equals that of the raw /odom in its own frame (anchoring moves it rigidly)."""
    main = pytest.importorskip("histloc_cli.cli.main")
    run = case["run"]
    run_path = make_log("relations", "/vicon/base", ODOM)
    loc = _loc_file(tmp_path / "loc.mcap", case, run_path.name)
    rng = np.random.default_rng(4)
    idx = np.sort(rng.integers(0, run.gt_t_ns.size, (200, 2)), axis=1)
    lines = []
    for i, j in idx.tolist():
        a, b = run.gt_pose[i], run.gt_pose[j]
        c, s = math.cos(a[2]), math.sin(a[2])
        dx = c * (b[0] - a[0]) + s * (b[1] - a[1])
        dy = -s * (b[0] - a[0]) + c * (b[1] - a[1])
        t1, t2 = (f"{int(run.gt_t_ns[k]) // 10**9}.{int(run.gt_t_ns[k]) % 10**9 // 1000:06d}" for k in (i, j))
        lines.append(f"{t1} {t2} {dx:.9f} {dy:.9f} 0 0 0 {math.remainder(b[2] - a[2], 2 * math.pi):.9f}")
    rel_path = tmp_path / "run.relations"
    rel_path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "rep"
    res = CliRunner().invoke(
        main.cli,
        [
            "report",
            str(run_path),
            str(loc),
            "-o",
            str(out),
            "--relations",
            str(rel_path),
            "--truth-topic",
            "/vicon/base",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "rel trans" in res.stdout
    assert res.stdout.splitlines()[0].startswith(f"{run_path.stem}: 40 s")
    m = json.loads((out / "metrics.json").read_text())
    assert m["relations"] == {
        "file": "run.relations",
        "relations": 200,
        "stamps_repaired": 0,
        "stamps_unmatched": 0,
    }
    h = m["methods"]["histloc"]["relations_trans_error_m"]
    assert h["n"] > 150  # pairs inside the estimate's span (it starts at the first truth stamp)
    rel = parse_relations(rel_path)
    raw = relations_metrics(
        run.odom_t_ns, fx.rigid(run.odom_pose, ODOM_OFFSET), rel, resolve_stamps(rel, run.gt_t_ns)
    )
    o = m["methods"]["odometry"]
    for key in ("relations_trans_error_m", "relations_rot_error_deg"):
        assert o[key]["n"] == raw[key]["n"] == 200
        assert o[key]["mean"] == pytest.approx(raw[key]["mean"], abs=1e-9)
        assert o[key]["squared_std"] == pytest.approx(raw[key]["squared_std"], rel=1e-9, abs=1e-12)
    assert "Relations (Kümmerle et al. 2009)" in (out / "report.md").read_text()
    # bad relations file: one line, exit 2, nothing written
    rel_path.write_text("1 2 3\n")
    bad = CliRunner().invoke(
        main.cli,
        ["report", str(run_path), str(loc), "-o", str(tmp_path / "bad"), "--relations", str(rel_path)],
    )
    assert bad.exit_code == 2
    assert [line for line in bad.output.splitlines() if line.strip()] == [
        f"error: {rel_path}:1: relation: expected 8 fields 't1 t2 dx dy dz roll pitch yaw', got 3"
    ]
    assert not (tmp_path / "bad").exists()


def test_cli_missing_truth_is_one_line(
    make_log: Callable[..., Path], case: dict[str, Any], tmp_path: Path
) -> None:
    main = pytest.importorskip("histloc_cli.cli.main")
    run_path = make_log("cli_truth", "/vicon/base", ODOM)
    loc = _loc_file(tmp_path / "loc.mcap", case, run_path.name)
    runner = CliRunner()
    missing = runner.invoke(main.cli, ["report", str(run_path), str(loc), "-o", str(tmp_path / "a")])
    assert missing.exit_code == 2
    lines = [line for line in missing.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "/vicon/base (nav_msgs/msg/Odometry)" in lines[0], lines
    assert not (tmp_path / "a").exists()
