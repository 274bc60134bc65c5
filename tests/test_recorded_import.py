"""``histloc import carmen`` / ``import rosbag1`` end to end: MCAP round trip (histloc's reader and
rosbags'), determinism, pseudo-sonar, a ROS 1 bag written by rosbags, a slice of the real Intel log through
``histloc localize``, and the recorded regression case's windows."""

from __future__ import annotations

import bz2
import gzip
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from naive_recorded import flaser_line, odom_line

from histloc_cli.cli.main import cli
from histloc_cli.log import topics as T
from histloc_cli.log.reader import LogReader, load_localization
from histloc_cli.recorded import sonar_from_laser as sfl
from histloc_cli.recorded.importer import import_carmen
from histloc_cli.recorded.replay import window_bounds
from histloc_cli.recorded.writer import SCAN, load_recorded, write_recorded

REPO = Path(__file__).resolve().parent.parent
INTEL = REPO / "data" / "datasets" / "intel"
INTEL_MAP = REPO / "data" / "maps" / "intel_lab_gfs.yaml"
SLICE_S = 60.0


@pytest.fixture(scope="module")
def intel_slice(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The first 60 s of the real Intel raw log (bz2) and the corrected lines of the same span (gz)."""
    return _intel_slice(tmp_path_factory.mktemp("intel"), SLICE_S)


def _intel_slice(out: Path, slice_s: float, start_s: float = 0.0) -> tuple[Path, Path]:
    """The Intel log's data lines from start_s to slice_s [s since its first line] (raw and corrected)."""
    raw_lines: list[str] = []
    t0 = None
    with bz2.open(INTEL / "intel.clf.bz2", "rt") as fh:
        for line in fh:
            w = line.split()
            if w and w[0] in ("ODOM", "FLASER"):
                t = float(w[-3])
                t0 = t if t0 is None else t0
                if t - t0 > slice_s:
                    break
                if t - t0 < start_s:
                    continue
            raw_lines.append(line)
    cor_lines: list[str] = []
    with gzip.open(INTEL / "intel-corrected.log.gz", "rt") as fh:
        for line in fh:
            w = line.split()
            data = w and w[0] in ("ODOM", "FLASER", "NEFF") and len(w) > 3
            if data and float(w[-3]) > slice_s:
                break
            if data and float(w[-3]) < start_s:
                continue
            cor_lines.append(line)
    name = f"intel{slice_s:g}" if start_s == 0.0 else f"intel{start_s:g}-{slice_s:g}"
    raw = out / f"{name}.clf.bz2"
    raw.write_bytes(bz2.compress("".join(raw_lines).encode()))
    cor = out / f"{name}-corrected.log.gz"
    cor.write_bytes(gzip.compress("".join(cor_lines).encode(), mtime=0))
    return raw, cor


def _synthetic_log(tmp: Path, y0: float = 0.0) -> Path:
    """A robot driving along +x at 0.5 m/s for 10 s between walls at y = y0 +- 2 m (FLASER, 180 beams)."""
    lines = ["PARAM robot_frontlaser_offset 0.1 nohost 0", "PARAM robot_front_laser_max 40.0 nohost 0"]
    beams = np.radians(np.arange(-90, 90, 1.0))
    for k in range(51):
        t = 1000.0 + 0.2 * k
        x = 0.1 * k
        s = np.sin(beams)
        with np.errstate(divide="ignore"):
            r = np.where(np.abs(s) > 1e-6, 2.0 / np.abs(s), 40.0)
        r = np.minimum(r, 40.0)
        lines.append(odom_line(x, y0, 0.0, f"{t:.6f}", tv=0.5))
        lines.append(flaser_line(r, (x + 0.1, y0, 0.0), (x, y0, 0.0), f"{t + 0.01:.6f}"))
    p = tmp / "corridor.clf"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_import_round_trip_and_determinism(tmp_path: Path) -> None:
    raw = _synthetic_log(tmp_path)
    log, summary = import_carmen(raw, truth_path=raw)  # the log is its own "corrected" log: exact truth
    assert summary.scans == 51 and summary.truth_paired == 51
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_recorded(log, a)
    write_recorded(import_carmen(raw, truth_path=raw)[0], b)
    assert a.read_bytes() == b.read_bytes()
    back = load_recorded(a)
    assert np.array_equal(back.scan.ranges_m, log.scan.ranges_m)  # type: ignore[union-attr]
    assert back.scan.mount == (0.1, 0.0, 0.0)  # type: ignore[union-attr]
    assert np.array_equal(back.odom_t_ns, log.odom_t_ns) and np.array_equal(back.gt_t_ns, log.gt_t_ns)
    np.testing.assert_allclose(back.gt_pose, log.gt_pose, atol=1e-12)
    np.testing.assert_allclose(back.gt_pose[:, 0], 0.1 * np.arange(51), atol=1e-9)  # robot, not laser
    with LogReader(a) as r:
        topics = r.topics()
        meta = r.metadata()["histloc"]
        first = next(iter(r.iter_messages([SCAN])))
    assert topics == {
        T.TF_STATIC: T.TF_MESSAGE,
        T.GROUND_TRUTH_POSE: T.POSE_STAMPED,
        T.ODOM: T.ODOMETRY,
        T.TF: T.TF_MESSAGE,
        SCAN: T.LASER_SCAN,
    }
    assert meta["kind"] == "recorded" and meta["source_format"] == "carmen"
    inputs = json.loads(meta["inputs"])
    assert [i["role"] for i in inputs] == ["raw", "truth"] and len(inputs[0]["sha256"]) == 64
    assert first.msg.header.frame_id == "laser" and first.log_time_ns == 1000_010000000
    assert first.msg.range_max == pytest.approx(40.0)
    assert first.msg.angle_min == pytest.approx(-math.pi / 2)


def test_rosbags_anyreader_reads_the_import(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    out = tmp_path / "run.mcap"
    write_recorded(import_carmen(_synthetic_log(tmp_path))[0], out)
    n = 0
    with AnyReader([out]) as reader:
        conns = [c for c in reader.connections if c.topic == SCAN]
        for conn, t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            assert stamp == t and len(msg.ranges) == 180
            n += 1
    assert n == 51


def test_sonar_from_laser_import(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    raw = _synthetic_log(tmp_path)
    out = tmp_path / "sonar.mcap"
    res = runner.invoke(cli, ["import", "carmen", str(raw), "-o", str(out), "--sonar-from-laser"])
    assert res.exit_code == 0, res.output
    with LogReader(out) as r:
        topics = r.topics()
        meta = r.metadata()["histloc"]
        cols = r.read_columns(T.SONAR_RANGE)
        tf = next(iter(r.iter_messages([T.TF_STATIC]))).msg
    assert SCAN not in topics and T.SONAR_RANGE in topics
    assert meta["sensor"].startswith("pseudo-sonar from laser (min range in a 15 deg cone")
    assert sorted(set(cols["frame_id"].tolist())) == [f"sonar_{i:02d}" for i in range(8)]
    assert cols["t_ns"].size == 51 * 8
    np.testing.assert_allclose(cols["field_of_view"], math.radians(15.0), rtol=1e-6)
    assert float(cols["max_range"][0]) == 5.0
    # side sonars (+-90 deg, 0.136 m off centre) see the corridor walls at 2 m - 0.136 m
    side = cols["range"][cols["frame_id"] == "sonar_00"]
    np.testing.assert_allclose(side, 2.0 - 0.136, atol=0.01)
    assert {t.child_frame_id for t in tf.transforms} == {f"sonar_{i:02d}" for i in range(8)}


def test_intel_slice_imports_and_localizes(intel_slice: tuple[Path, Path], tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    raw, cor = intel_slice
    run = tmp_path / "intel60.mcap"
    res = runner.invoke(
        cli, ["import", "carmen", str(raw), "--truth", str(cor), "--map", str(INTEL_MAP), "-o", str(run)]
    )
    assert res.exit_code == 0, res.output
    assert "corrected scans paired" in res.output
    log = load_recorded(run)
    assert log.scan is not None and log.scan.t_ns.size > 250
    assert log.grid is not None and log.grid.width == 865
    # the truth is the corrected log's (frame of the map): inside the map's extent
    assert log.gt_t_ns.size > 10
    gx, gy = log.gt_pose[:, 0], log.gt_pose[:, 1]
    assert np.all((gx > log.grid.origin_x_m) & (gx < log.grid.origin_x_m + log.grid.size_m[0]))
    assert np.all((gy > log.grid.origin_y_m) & (gy < log.grid.origin_y_m + log.grid.size_m[1]))
    meta = log.metadata
    assert int(meta["truth_paired"]) == int(meta["truth_corrected_scans"]) > 0
    assert int(meta["repaired_stamps"]) > 0
    loc = tmp_path / "loc.mcap"
    res = runner.invoke(cli, ["localize", str(run), "-o", str(loc), "--no-timing"])
    assert res.exit_code == 0, res.output
    with LogReader(loc) as r:
        n_est = r.message_count(T.LOCALIZATION_POSE)
    assert n_est > 0
    # on the real laser data, without a compass and in the log's own odometry frame, the localizer finds
    # the robot (it drives only 1.5 m in this slice, turning on the spot) and holds it to a few centimetres
    # (the 2-D fit, docs/localizer.md "Real logs"); never level OK while more than 1 m off
    est = load_localization(loc)
    t = est.pose_t_ns
    inside = (t >= log.gt_t_ns[0]) & (t <= log.gt_t_ns[-1])
    tx = np.interp(t[inside], log.gt_t_ns, log.gt_pose[:, 0])
    ty = np.interp(t[inside], log.gt_t_ns, log.gt_pose[:, 1])
    err = np.hypot(est.pose[inside, 0] - tx, est.pose[inside, 1] - ty)
    tracking = np.array([m == "tracking" for m in est.diag_mode])[inside]
    assert tracking[-20:].all() and tracking.mean() > 0.2
    assert float(np.sqrt(np.mean(err[tracking] ** 2))) < 0.15
    assert not np.any((est.diag_level[inside] == 0) & (err > 1.0))


def test_missing_file_and_bad_truth(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    res = runner.invoke(cli, ["import", "carmen", str(tmp_path / "nope.clf"), "-o", str(tmp_path / "o.mcap")])
    assert res.exit_code == 2 and "log file not found" in res.output
    raw = _synthetic_log(tmp_path)
    other = tmp_path / "other.clf"
    other.write_text(flaser_line(np.full(180, 7.77), (0, 0, 0), (0, 0, 0), "5.100001") + "\n")  # 90 ms off
    res = runner.invoke(
        cli, ["import", "carmen", str(raw), "--truth", str(other), "-o", str(tmp_path / "o.mcap")]
    )
    assert res.exit_code == 2 and "no scan of the corrected log matches" in res.output


# ------------------------------------------------------------------------------------------ rosbag1

_TF2 = """
geometry_msgs/TransformStamped[] transforms
"""


def _write_bag(path: Path, *, sonar: bool = False) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg(_TF2, "tf2_msgs/msg/TFMessage"))
    ty = ts.types
    t0 = 1_600_000_000_000_000_000

    def header(t: int, frame: str) -> object:
        return ty["std_msgs/msg/Header"](
            seq=0, stamp=ty["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id=frame
        )

    def quat(yaw: float) -> object:
        return ty["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    vec = ty["geometry_msgs/msg/Vector3"]
    with Writer(path) as w:
        c_scan = w.add_connection("/p3dx/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        c_odom = w.add_connection("/p3dx/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_gt = w.add_connection("/truth", "geometry_msgs/msg/PoseStamped", typestore=ts)
        c_tf = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        if sonar:
            c_sonar = w.add_connection("/RosAria/sonar", "sensor_msgs/msg/PointCloud", typestore=ts)
        tf = ty["tf2_msgs/msg/TFMessage"](
            transforms=[
                ty["geometry_msgs/msg/TransformStamped"](
                    header=header(t0, "base_link"),
                    child_frame_id="laser_mount",
                    transform=ty["geometry_msgs/msg/Transform"](
                        translation=vec(x=0.1, y=0.0, z=0.3), rotation=quat(0.0)
                    ),
                ),
                ty["geometry_msgs/msg/TransformStamped"](
                    header=header(t0, "laser_mount"),
                    child_frame_id="hokuyo",
                    transform=ty["geometry_msgs/msg/Transform"](
                        translation=vec(x=0.05, y=0.0, z=0.0), rotation=quat(0.2)
                    ),
                ),
            ]
        )
        w.write(c_tf, t0, ts.serialize_ros1(tf, "tf2_msgs/msg/TFMessage"))
        for k in range(20):
            t = t0 + k * 100_000_000
            pose = ty["geometry_msgs/msg/Pose"](
                position=ty["geometry_msgs/msg/Point"](x=0.05 * k, y=0.0, z=0.0), orientation=quat(0.01 * k)
            )
            odom = ty["nav_msgs/msg/Odometry"](
                header=header(t, "odom"),
                child_frame_id="base_link",
                pose=ty["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=ty["geometry_msgs/msg/TwistWithCovariance"](
                    twist=ty["geometry_msgs/msg/Twist"](
                        linear=vec(x=0.5, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.1)
                    ),
                    covariance=np.zeros(36),
                ),
            )
            w.write(c_odom, t, ts.serialize_ros1(odom, "nav_msgs/msg/Odometry"))
            scan = ty["sensor_msgs/msg/LaserScan"](
                header=header(t + 5_000_000, "hokuyo"),
                angle_min=-2.0,
                angle_max=2.0,
                angle_increment=0.01,
                time_increment=0.0,
                scan_time=0.1,
                range_min=0.02,
                range_max=30.0,
                ranges=np.full(401, 3.0 + 0.01 * k, dtype=np.float32),
                intensities=np.zeros(0, dtype=np.float32),
            )
            w.write(c_scan, t + 5_000_000, ts.serialize_ros1(scan, "sensor_msgs/msg/LaserScan"))
            if sonar:
                # RosAria-style sonar: one point per front transducer, 1.5 m out along its axis
                ring = sfl.pioneer_mounts()[:8]
                pts = [
                    ty["geometry_msgs/msg/Point32"](
                        x=float(mx + 1.5 * math.cos(my)), y=float(myy + 1.5 * math.sin(my)), z=0.0
                    )
                    for mx, myy, my in ring.tolist()
                ]
                pts[2] = ty["geometry_msgs/msg/Point32"](x=5.2, y=0.0, z=0.0)  # beyond 5 m: no echo
                cloud = ty["sensor_msgs/msg/PointCloud"](
                    header=header(t, "base_link"), points=pts, channels=[]
                )
                w.write(c_sonar, t, ts.serialize_ros1(cloud, "sensor_msgs/msg/PointCloud"))
            gt = ty["geometry_msgs/msg/PoseStamped"](header=header(t, "map"), pose=pose)
            w.write(c_gt, t, ts.serialize_ros1(gt, "geometry_msgs/msg/PoseStamped"))


def test_rosbag1_import(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    bag = tmp_path / "pioneer.bag"
    _write_bag(bag)
    out = tmp_path / "run.mcap"
    res = runner.invoke(cli, ["import", "rosbag1", str(bag), "--truth-topic", "/truth", "-o", str(out)])
    assert res.exit_code == 0, res.output
    log = load_recorded(out)
    assert log.scan is not None and log.scan.ranges_m.shape == (20, 401)
    np.testing.assert_allclose(log.scan.ranges_m[3], 3.03, rtol=1e-6)
    np.testing.assert_allclose(log.scan.mount, (0.15, 0.0, 0.2), atol=1e-9)  # base_link->laser_mount->hokuyo
    assert log.scan.t_ns[0] == 1_600_000_000_005_000_000
    assert log.odom_t_ns.size == 20 and log.gt_t_ns.size == 20
    np.testing.assert_allclose(log.odom_pose[5], [0.25, 0.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(log.odom_twist[0], [0.5, 0.1])
    assert log.metadata["source_format"] == "rosbag1"
    # a topic that is not there, or of the wrong type: one line, exit 2
    res = runner.invoke(cli, ["import", "rosbag1", str(bag), "--scan-topic", "/nope", "-o", str(out)])
    assert res.exit_code == 2 and "--scan-topic: the bag has no topic '/nope'" in res.output
    res = runner.invoke(cli, ["import", "rosbag1", str(bag), "--odom-topic", "/truth", "-o", str(out)])
    assert res.exit_code == 2 and "expected nav_msgs/msg/Odometry" in res.output
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag")
    res = runner.invoke(cli, ["import", "rosbag1", str(junk), "-o", str(out)])
    assert res.exit_code == 2 and "cannot read the ROS 1 bag" in res.output


# ------------------------------------------------------------------------------------ recorded cases


def test_window_bounds_from_seed_and_offsets(tmp_path: Path) -> None:
    log, _ = import_carmen(_synthetic_log(tmp_path), truth_path=_synthetic_log(tmp_path))
    g0 = int(log.gt_t_ns.min())
    a = window_bounds(log, seed=3, duration_s=4.0, start_offsets_s=None)
    assert a == window_bounds(log, seed=3, duration_s=4.0, start_offsets_s=None)  # deterministic
    b = window_bounds(log, seed=4, duration_s=4.0, start_offsets_s=None)
    assert a[0] != b[0] and 0 <= a[2] <= 6.0 and a[1] - a[0] == 4_000_000_000
    s, e, off = window_bounds(log, seed=5, duration_s=2.0, start_offsets_s=[1.0, 3.0])
    assert off == 3.0 and s == g0 + 3_000_000_000 and e == s + 2_000_000_000
    from histloc_cli.errors import InputError

    with pytest.raises(InputError, match="start_offsets_s"):
        window_bounds(log, seed=0, duration_s=2.0, start_offsets_s=[9.5])


def test_recorded_scenario_validation(tmp_path: Path) -> None:
    from histloc_cli.errors import ScenarioError
    from histloc_cli.scenario import parse_scenario

    base = "schema_version: 1\nname: r\nmap: {file: m.yaml}\nduration_s: 60\n"
    s = parse_scenario(base + "recorded: {carmen: a.clf.bz2, truth: b.log.gz}\n")
    assert s.recorded is not None and s.recorded.truth == "b.log.gz"
    with pytest.raises(ScenarioError, match="only a simulation uses these"):
        parse_scenario(base + "start: {x_m: 0, y_m: 0}\nrecorded: {carmen: a.clf}\n")
    with pytest.raises(ScenarioError, match="exactly one of carmen"):
        parse_scenario(base + "recorded: {carmen: a.clf, log: b.mcap}\n")
    with pytest.raises(ScenarioError, match="missing start and goals"):
        parse_scenario(base)


def test_recorded_case_runs_and_caches_the_import(tmp_path: Path) -> None:
    """run_case on a recorded scenario: the window is localized and evaluated against the log's truth; the
    import is cached and not repeated."""
    from histloc_cli.batch.case import CaseSpec, run_case
    from histloc_cli.recorded.replay import imported_log

    raw = _synthetic_log(tmp_path, y0=3.0)
    (tmp_path / "corridor.world").write_text(
        "histloc-world 1\nsize 8 6\nresolution 0.05\nwall 0 1 8 1\nwall 0 5 8 5\nwall 0 1 0 5\nwall 8 1 8 5\n"
    )
    text = (
        "schema_version: 1\nname: corridor_recorded\nmap: {file: corridor.world}\nduration_s: 6\n"
        "recorded: {carmen: corridor.clf, truth: corridor.clf, start_offsets_s: [0, 2]}\n"
        "expect:\n  odometry.position_rmse_m: {max: 0.01}\n"
    )
    scenario = tmp_path / "corridor_recorded.yaml"
    scenario.write_text(text)
    cache = tmp_path / "cache"
    spec = CaseSpec("corridor_recorded", str(scenario), text, seed=1, recorded_cache_dir=str(cache))
    metrics = run_case(spec)
    assert metrics["recorded"] == {"source": "corridor.clf", "start_offset_s": 2.0, "window_s": 6.0}
    assert metrics["run"]["distance_m"] == pytest.approx(3.0, abs=0.25)
    odo = metrics["methods"]["odometry"]
    assert odo["position_rmse_m"] < 1e-6  # the odometry is the truth here
    assert "histloc" in metrics["methods"]
    cached = list((cache / "recorded").glob("*.mcap"))
    assert len(cached) == 1
    stamp = cached[0].stat().st_mtime_ns
    again = imported_log(carmen=raw, truth=raw, sonar_from_laser=False, cache_dir=cache, scratch_dir=tmp_path)
    assert again == cached[0] and again.stat().st_mtime_ns == stamp


def test_rosbag1_pointcloud_sonar(tmp_path: Path) -> None:
    from histloc_cli.recorded.rosbag1 import import_rosbag1

    bag = tmp_path / "sonar.bag"
    _write_bag(bag, sonar=True)
    log, summary = import_rosbag1(bag, sonar_topic="/RosAria/sonar")
    assert "160 sonar readings" in summary
    assert log.sonar is not None and log.scan is not None
    first = log.sonar.range_m[log.sonar.t_ns == log.sonar.t_ns[0]]
    np.testing.assert_allclose(np.delete(first, 2), 1.5, atol=1e-5)
    assert math.isinf(first[2])
    out = tmp_path / "sonar.mcap"
    write_recorded(log, out)
    with LogReader(out) as r:
        cols = r.read_columns(T.SONAR_RANGE)
    assert sorted(set(cols["frame_id"].tolist())) == [f"sonar_{i:02d}" for i in range(8)]


def test_intel_slice_fit_rules(intel_slice: tuple[Path, Path], tmp_path: Path) -> None:
    """The laser fit's level rule and settings act on the real slice: a bound no pose can reach keeps every
    update at WARN; with the fit off the estimate is the histogram method's alone (and differs)."""
    from histloc_cli.localize import localize_inputs, parse_localizer_config
    from histloc_cli.localize.inputs import read_inputs

    raw, cor = intel_slice
    log, _ = import_carmen(raw, truth_path=cor, map_path=INTEL_MAP)
    run = tmp_path / "slice.mcap"
    write_recorded(log, run)
    out = {}
    # the slice's track travels 2.3 m, less than a track needs without a compass to be OK
    # (fit.ok_track_travel_m_no_compass_laser): that rule is off here
    t = "ok_track_travel_m_no_compass_laser: null"
    variants = (("default", f"fit: {{{t}}}"), ("strict", f"fit: {{{t}, unsure_score: 1.0}}"),
                ("off", f"fit: {{{t}, mode: 'off'}}"))  # fmt: skip
    for name, text in variants:
        # the odometry drift is learnt at level OK only (orientation.drift_*): without it the level rule
        # must change no estimate
        nodrift = "orientation: {drift_travel_m: null}"
        cfg = parse_localizer_config(f"{nodrift}\n{text}")
        with pytest.warns(UserWarning, match="no compass"):
            out[name] = localize_inputs(read_inputs(run, cfg), config=cfg, record_timing=False)
    assert out["default"].metadata["fit"] == "on" and out["off"].metadata["fit"] == "off"
    assert int(np.sum(out["default"].diag_level == 0)) > 20
    assert not np.any(out["strict"].diag_level == 0)  # tracking, but never OK: the fit score is the bound
    assert "tracking" in out["strict"].diag_mode
    # the level rule changes no estimate
    np.testing.assert_array_equal(out["strict"].pose, out["default"].pose)
    assert not np.array_equal(out["off"].pose, out["default"].pose)


def _laser_slice_runs(intel_slice: tuple[Path, Path], tmp_path: Path, variants: dict[str, str]) -> dict:
    """The Intel laser slice imported and localized once per config text (name -> LocalizerRecord)."""
    raw, cor = intel_slice
    log, _ = import_carmen(raw, truth_path=cor, map_path=INTEL_MAP)
    run = tmp_path / "slice.mcap"
    write_recorded(log, run)
    return _replays(run, variants)


def test_intel_slice_drift_is_not_learnt_where_the_laser_fit_tracks(
    intel_slice: tuple[Path, Path], tmp_path: Path
) -> None:
    """orientation.drift_with_fit: on a laser log the 2-D fit measures the tracked heading every update, and
    the odometry drift is not learnt by default (the same estimates as with the drift off); asked for, it
    is learnt, reported and changes the estimates."""
    out = _laser_slice_runs(intel_slice, tmp_path, {
        "default": "{}", "off": "orientation: {drift_travel_m: null}",
        "with_fit": "orientation: {drift_with_fit: true}"})  # fmt: skip
    assert out["default"].metadata["fit"] == "on"
    assert "odometry_drift_deg_per_m" not in out["default"].metadata
    np.testing.assert_array_equal(out["default"].pose, out["off"].pose)
    assert float(out["with_fit"].metadata["odometry_drift_deg_per_m"]) != 0.0
    assert not np.array_equal(out["with_fit"].pose, out["default"].pose)


def test_intel_slice_new_laser_track_must_beat_far_places(
    intel_slice: tuple[Path, Path], tmp_path: Path
) -> None:
    """fit.laser_margin_unsure: over the first 10 m of a laser track the level is OK only once the tracked
    place fits the scan at least as well as every far place. It changes the level only: the same estimates
    without it and with a bound no track reaches (then no update of a track's first 10 m is OK). Without
    the travel a track must have (fit.ok_track_travel_m_no_compass_laser): the slice's track travels 2.3 m."""
    t = "ok_track_travel_m_no_compass_laser: null"
    out = _laser_slice_runs(intel_slice, tmp_path, {
        "default": f"fit: {{{t}}}", "off": f"fit: {{{t}, laser_margin_unsure: null}}",
        "strict": f"fit: {{{t}, laser_margin_unsure: 5.0, laser_margin_track_m: 1000.0}}"})  # fmt: skip
    np.testing.assert_array_equal(out["default"].pose, out["off"].pose)
    np.testing.assert_array_equal(out["strict"].pose, out["off"].pose)
    ok = {name: int(np.sum(r.diag_level == 0)) for name, r in out.items()}
    assert ok["off"] > 20 and ok["strict"] == 0
    assert ok["strict"] <= ok["default"] <= ok["off"]
    assert "tracking" in out["strict"].diag_mode


def test_intel_slice_track_travel_and_jump_rules(intel_slice: tuple[Path, Path], tmp_path: Path) -> None:
    """fit.ok_track_travel_m_no_compass_laser, fit.jump_m and fit.jump_ok_travel_m on the Intel laser slice
    (no compass): a track is OK only once the robot has travelled that far since the switch to tracking, or
    since the tracked position last jumped against the odometry (then fit.jump_ok_travel_m). They change
    the level only: the same estimates without them and with a jump bound every update's correction
    exceeds (then no track ever has its travel and nothing is OK). Here with 1 m of travel."""
    # the slice's only track travels 2.3 m: at the default 3 m nothing in it would be OK; the probation after
    # a long WARN (output.ok_hold_s) is off, as it would hold the short OK stretches of these rules back
    t = "ok_track_travel_m_no_compass_laser"
    h = "output: {ok_hold_s: 0}\n"
    out = _laser_slice_runs(intel_slice, tmp_path, {
        "default": h + f"fit: {{{t}: 1.0}}",
        "off": h + f"fit: {{{t}: null, jump_m: null}}",
        "no jumps": h + f"fit: {{{t}: 1.0, jump_m: null}}",
        "every jump": h + f"fit: {{{t}: 1.0, jump_m: 1.0e-9}}",
        "short after jumps": h + f"fit: {{{t}: 1.0, jump_ok_travel_m: null}}",
        "jumps at 5 cm": h + f"fit: {{{t}: 1.0, jump_m: 0.05, jump_ok_travel_m: null}}",
        "jumps at 5 cm, 6 m after": h + f"fit: {{{t}: 1.0, jump_m: 0.05}}"})  # fmt: skip
    for name in out:
        np.testing.assert_array_equal(out[name].pose, out["default"].pose)
    ok = {name: out[name].diag_level == 0 for name in out}
    assert ok["off"].sum() > 20 and ok["every jump"].sum() == 0
    # each rule only turns OK into WARN
    assert not np.any(ok["default"] & ~ok["no jumps"]) and not np.any(ok["no jumps"] & ~ok["off"])
    assert not np.any(ok["default"] & ~ok["short after jumps"])
    # fit.jump_ok_travel_m: after a jump the track needs 6 m, not the 1 m of a new one (the slice's track
    # travels 2.3 m, so nothing after its jumps is OK)
    assert int(out["jumps at 5 cm"].metadata["track_jumps"]) > 0
    assert ok["jumps at 5 cm"].sum() > ok["jumps at 5 cm, 6 m after"].sum()
    assert not np.any(ok["jumps at 5 cm, 6 m after"] & ~ok["jumps at 5 cm"])
    assert int(out["every jump"].metadata["track_jumps"]) > 10
    # the first OK update comes after the track's travel: odometry travel since the switch to tracking
    tracking = np.array([m == "tracking" for m in out["no jumps"].diag_mode])
    first_track, first_ok = np.flatnonzero(tracking)[0], np.flatnonzero(ok["no jumps"])[0]
    log = load_recorded(tmp_path / "slice.mcap")
    step = np.hypot(*np.diff(log.odom_pose[:, :2], axis=0).T)
    travel = np.interp(out["default"].pose_t_ns, log.odom_t_ns[1:], np.cumsum(step))
    assert travel[first_ok] - travel[first_track] >= 1.0 - 0.05


def test_intel_sonar_slice_margin_rule(tmp_path: Path) -> None:
    """The pseudo-sonar level rule without a compass (fit.monitor_margin_unsure_no_compass) on 200 s of the
    real Intel log: the tracked place must fit the end points at least as well as the best far place. It
    only ever turns OK into WARN: the same estimates with the rule, without it and with a bound no place
    can reach (then tracking is never OK), and fewer OK updates with it than without. The same holds for
    the margin over nearer places (fit.monitor_margin_near_*)."""
    from histloc_cli.localize import localize_inputs, parse_localizer_config
    from histloc_cli.localize.inputs import read_inputs

    raw, cor = _intel_slice(tmp_path, 200.0)
    log, _ = import_carmen(raw, truth_path=cor, map_path=INTEL_MAP, sonar_from_laser=True)
    run = tmp_path / "slice.mcap"
    write_recorded(log, run)
    out = {}
    key = "fit: {monitor_margin_unsure_no_compass: "
    near = "fit: {monitor_margin_near_unsure: null}"
    travel = "fit: {monitor_ok_travel_m_no_compass: "
    variants = (("default", "{}"), ("none", key + "null}"), ("strict", key + "5.0}"), ("far only", near),
                ("any travel", travel + "null}"), ("long travel", travel + "1000.0}"))  # fmt: skip
    for name, text in variants:
        # without the odometry drift, learnt at level OK only (orientation.drift_*), the rule changes no
        # estimate
        nodrift = "orientation: {drift_travel_m: null}"
        cfg = parse_localizer_config(nodrift if text == "{}" else f"{nodrift}\n{text}")
        with pytest.warns(UserWarning, match="no compass"):
            out[name] = localize_inputs(read_inputs(run, cfg), config=cfg, record_timing=False)
    assert out["default"].metadata["fit"] == "monitor"
    tracking = np.array([m == "tracking" for m in out["default"].diag_mode])
    assert tracking.sum() > 30
    ok = {name: int(np.sum(r.diag_level == 0)) for name, r in out.items()}
    assert ok["strict"] == 0
    assert 0 < ok["default"] < ok["none"]
    # OK only while tracking, and never before the first comparison of a track (its first update)
    first = np.flatnonzero(tracking)[0]
    assert out["default"].diag_level[first] == 1
    for name in ("none", "strict", "far only", "any travel", "long travel"):
        np.testing.assert_array_equal(out[name].pose, out["default"].pose)
    # the nearer places' margin (fit.monitor_margin_near_*) only turns OK into WARN as well, and so does the
    # travel a track must have behind it (fit.monitor_ok_travel_m_no_compass): nothing is OK before the
    # robot has travelled 10 m since the search began at the start of the log
    assert np.all(out["default"].diag_level >= out["far only"].diag_level)
    assert np.all(out["default"].diag_level >= out["any travel"].diag_level)
    step = np.hypot(*np.diff(log.odom_pose[:, :2], axis=0).T)
    odo_travel = np.interp(out["default"].pose_t_ns, log.odom_t_ns[1:], np.cumsum(step))
    first_ok = np.flatnonzero(out["default"].diag_level == 0)[0]
    assert odo_travel[first_ok] >= 10.0
    assert ok["long travel"] == 0
    # fit.monitor_k_heading_no_compass (off by default): the tracked pose's fitted rotation turns the heading
    cfg = parse_localizer_config("orientation: {drift_travel_m: null}\n"
                                 "fit: {monitor_k_heading_no_compass: 0.85}")  # fmt: skip
    with pytest.warns(UserWarning, match="no compass"):
        turned = localize_inputs(read_inputs(run, cfg), config=cfg, record_timing=False)
    assert not np.array_equal(turned.pose[:, 2], out["default"].pose[:, 2])


def test_intel_sonar_slice_estimate_continues_the_lost_track(tmp_path: Path) -> None:
    """output.switch_ratio on the real Intel log as pseudo-sonars, 230-420 s: the sure track is lost in the
    hall at about 383 s among objects the map does not have. The search is the same with and without the
    rule (hypotheses, probabilities, modes, levels); only the published point differs, only while
    searching, and there it is a live hypothesis near the estimate before it. It stays on the lost track,
    which is right (measured 0.23 m median), where the old rule published a far place (23 m)."""
    from histloc_cli.localize import LocalizerConfig, localize_inputs, parse_localizer_config
    from histloc_cli.localize.inputs import read_inputs

    raw, cor = _intel_slice(tmp_path, 420.0, 230.0)
    log, _ = import_carmen(raw, truth_path=cor, map_path=INTEL_MAP, sonar_from_laser=True)
    run = tmp_path / "slice.mcap"
    write_recorded(log, run)
    out = {}
    for name, text in (("new", "{}"), ("old", "output: {switch_ratio: null}")):
        cfg = parse_localizer_config(text)
        with pytest.warns(UserWarning, match="no compass"):
            out[name] = localize_inputs(read_inputs(run, cfg), config=cfg, record_timing=False)
    new, old = out["new"], out["old"]
    assert new.diag_mode == old.diag_mode
    np.testing.assert_array_equal(new.diag_level, old.diag_level)
    np.testing.assert_array_equal(new.hyp_offsets, old.hyp_offsets)
    np.testing.assert_array_equal(new.hyp_pose, old.hyp_pose)
    np.testing.assert_array_equal(new.hyp_prob, old.hyp_prob)
    moved = np.flatnonzero(np.any(new.pose != old.pose, axis=1))
    assert moved.size >= 5
    radius = LocalizerConfig().output.follow_radius_m
    for k in moved:
        assert new.diag_mode[k] == "global" and new.diag_level[k] == 1
        hyps = new.hyp_pose[new.hyp_offsets[k] : new.hyp_offsets[k + 1]]
        assert np.any(np.all(hyps == new.pose[k], axis=1))
        assert float(np.hypot(*(new.pose[k, :2] - new.pose[k - 1, :2]))) <= radius
    gi = np.clip(np.searchsorted(log.gt_t_ns, new.pose_t_ns[moved]), 0, log.gt_t_ns.size - 1)
    err_new = np.hypot(*(new.pose[moved, :2] - log.gt_pose[gi, :2]).T)
    err_old = np.hypot(*(old.pose[moved, :2] - log.gt_pose[gi, :2]).T)
    assert err_new.max() < 1.0 and np.median(err_old) > 5.0


def test_intel_sonar_slice_reference_level_rule(tmp_path: Path) -> None:
    """The fit reference's level rule (fit.monitor_unsure_ratio) on 200 s of the real Intel log as
    pseudo-sonars: WARN also where the tracked pose fits the end points worse than that ratio x the median
    fit of the log's sure tracks (0.9 here: at the default 0.6 no update of this slice falls below it). It
    only tells the reader more: the same estimates (the odometry drift and the reference learn from the
    level before this rule), WARN wherever it was WARN without the rule, and at some tracked updates more."""
    from histloc_cli.localize import localize_inputs, parse_localizer_config
    from histloc_cli.localize.inputs import read_inputs

    raw, cor = _intel_slice(tmp_path, 200.0)
    log, _ = import_carmen(raw, truth_path=cor, map_path=INTEL_MAP, sonar_from_laser=True)
    run = tmp_path / "slice.mcap"
    write_recorded(log, run)
    out = {}
    for name, ratio in (("on", "0.9"), ("off", "null")):
        text = f"fit: {{monitor_unsure_ratio: {ratio}}}"
        cfg = parse_localizer_config(text)
        with pytest.warns(UserWarning, match="no compass"):
            out[name] = localize_inputs(read_inputs(run, cfg), config=cfg, record_timing=False)
    on, off = out["on"], out["off"]
    np.testing.assert_array_equal(on.pose, off.pose)
    assert np.all(on.diag_level >= off.diag_level)
    assert np.any(on.diag_level > off.diag_level)


def _backing_log(tmp: Path) -> Path:
    """Forwards along +x for 2 m, then backing off (tv < 0 on 10 lines) while the driver's ODOM pose keeps
    moving forwards (Freiburg 079's fault), then forwards 0.5 m; FLASER lines carry the same odometry."""
    lines = ["PARAM robot_frontlaser_offset 0.0 nohost 0"]
    beams = np.radians(np.arange(-90, 90, 1.0))
    with np.errstate(divide="ignore"):
        r = np.minimum(np.where(np.abs(np.sin(beams)) > 1e-6, 2.0 / np.abs(np.sin(beams)), 40.0), 40.0)
    logged = 0.0
    for k in range(36):
        tv = 0.5 if k <= 20 or k > 30 else -0.5
        t = 1000.0 + 0.2 * k
        lines.append(odom_line(logged, 0.0, 0.0, f"{t:.6f}", tv=tv))
        lines.append(flaser_line(r, (logged, 0.0, 0.0), (logged, 0.0, 0.0), f"{t + 0.01:.6f}"))
        logged += 0.1
    p = tmp / "backing.clf"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_odometry_that_hides_backing_off_is_reversed(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    raw = _backing_log(tmp_path)
    out = tmp_path / "run.mcap"
    with pytest.warns(UserWarning, match=r"backing\.clf: 9 odometry steps \(0\.9 m\) moved forwards"):
        res = runner.invoke(cli, ["import", "carmen", str(raw), "-o", str(out)])
    assert res.exit_code == 0, res.output
    log = load_recorded(out)
    # steps 21->22 .. 29->30 back off (the mean tv of their two lines is negative; 20->21 and 30->31 have
    # a mean of 0, the turning points): 2.1 m, back to 1.2 m, then on to 1.7 m
    np.testing.assert_allclose(log.odom_pose[21, 0], 2.1, atol=1e-9)
    np.testing.assert_allclose(log.odom_pose[30, 0], 1.2, atol=1e-9)
    np.testing.assert_allclose(log.odom_pose[35, 0], 1.7, atol=1e-9)
    assert np.all(log.odom_pose[:, 2] == 0.0)
    assert json.loads(log.metadata["options"])["keep_odometry"] is False
    assert log.metadata["odometry_reversed_steps"] == "9"
    kept = tmp_path / "kept.mcap"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = runner.invoke(cli, ["import", "carmen", str(raw), "--keep-odometry", "-o", str(kept)])
    assert res.exit_code == 0, res.output
    np.testing.assert_allclose(load_recorded(kept).odom_pose[35, 0], 3.5, atol=1e-9)


def test_signed_odometry_against_a_step_by_step_twin() -> None:
    from histloc_cli.recorded.importer import signed_odometry

    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(2, 60))
        pose = np.cumsum(rng.normal(0, [0.1, 0.1, 0.2], size=(n, 3)), axis=0)
        tv = rng.normal(0, 0.5, size=n) * (rng.random(n) < 0.8)
        twist = np.stack([tv, np.zeros(n)], 1)
        got, mask = signed_odometry(pose, twist)
        want = [pose[0].copy()]
        flips = 0
        for k in range(n - 1):
            d = pose[k + 1, :2] - pose[k, :2]
            ahead = d[0] * math.cos(pose[k, 2]) + d[1] * math.sin(pose[k, 2])
            if tv[k] + tv[k + 1] < 0 and ahead > 0:
                d = -d
                flips += 1
            want.append(np.array([want[-1][0] + d[0], want[-1][1] + d[1], pose[k + 1, 2]]))
        np.testing.assert_allclose(got, np.array(want), atol=1e-9)
        assert int(mask.sum()) == flips

def _replays(log: Path, configs: dict[str, str]) -> dict[str, Any]:
    """Each named localizer configuration (YAML) replayed on the recorded ``log`` (no compass)."""
    from histloc_cli.localize import localize_inputs, parse_localizer_config
    from histloc_cli.localize.inputs import read_inputs

    out = {}
    for name, text in configs.items():
        cfg = parse_localizer_config(text)
        with pytest.warns(UserWarning, match="no compass"):
            out[name] = localize_inputs(read_inputs(log, cfg), config=cfg, record_timing=False)
    return out


def test_the_match_spread_as_noise_on_sonar_and_laser_logs(
    intel_slice: tuple[Path, Path], tmp_path: Path
) -> None:
    """imm.spread_sigma_max_m (off by default): on the real Intel log as pseudo-sonars (200 s) the tracked
    match's noise is widened to the score curve's spread, so the tracked position's covariance is wider and
    the estimates differ; on the laser log only imm.spread_sigma_max_m_laser applies (the sonar bound alone
    changes nothing there)."""
    raw, cor = _intel_slice(tmp_path, 200.0)
    sonar = tmp_path / "sonar.mcap"
    write_recorded(import_carmen(raw, truth_path=cor, map_path=INTEL_MAP, sonar_from_laser=True)[0], sonar)
    spread = "imm: {spread_sigma_max_m: 1.0"
    sure = f"{spread}, spread_sure_only: true"
    out = _replays(sonar, {"default": "{}", "spread": f"{spread}}}", "sure only": f"{sure}}}",
                           "pull": f"{sure}, spread_pull_unsure_m: 0.01}}"})  # fmt: skip
    modes = {k: np.array(r.diag_mode) for k, r in out.items()}
    both = (modes["default"] == "tracking") & (modes["spread"] == "tracking")
    assert both.sum() > 15
    cov = {k: out[k].pose_cov[both] for k in ("default", "spread")}
    std = {k: np.sqrt(c[:, 0, 0] + c[:, 1, 1]) for k, c in cov.items()}
    assert float(np.median(std["spread"])) > float(np.median(std["default"]))
    assert not np.array_equal(out["spread"].pose, out["default"].pose)
    # imm.spread_sure_only: the same as the default until a track is first reported sure (level OK)
    first_ok = int(np.flatnonzero(out["default"].diag_level == 0)[0])
    np.testing.assert_array_equal(out["sure only"].pose[: first_ok + 1], out["default"].pose[: first_ok + 1])
    # imm.spread_pull_unsure_m: the level only (the same estimates), OK turned into WARN where the matches
    # pull the spread-noise estimate by more than the bound, never the other way
    np.testing.assert_array_equal(out["pull"].pose, out["sure only"].pose)
    assert np.all(out["pull"].diag_level >= out["sure only"].diag_level)
    assert int(np.sum(out["pull"].diag_level == 0)) < int(np.sum(out["sure only"].diag_level == 0))

    bounds = {"default": "{}", "sonar bound": "imm: {spread_sigma_max_m: 1.0}",
              "laser bound": "imm: {spread_sigma_max_m_laser: 1.0}"}  # fmt: skip
    runs = _laser_slice_runs(intel_slice, tmp_path, bounds)
    np.testing.assert_array_equal(runs["sonar bound"].pose, runs["default"].pose)
    assert not np.array_equal(runs["laser bound"].pose_cov, runs["default"].pose_cov)
