"""The odometry's clock offset against the laser's (histloc_cli.recorded.clock) and its correction by
``histloc import carmen --odometry-lag``: a robot turning in a rectangular room, its odometry stamped a known
lag off."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from naive_recorded import flaser_line, odom_line

from histloc_cli.cli.main import cli
from histloc_cli.recorded import clock
from histloc_cli.recorded.writer import load_recorded

ROOM = (-4.0, 4.0, -2.5, 2.5)  # x min, x max, y min, y max [m]
ROBOT_XY = (1.0, 0.6)
BEAMS = np.radians(np.arange(-90.0, 90.0, 1.0))


def _room_ranges(x: float, y: float, theta: float) -> np.ndarray:
    """Ranges of a laser at (x, y) looking along theta to the walls of ROOM."""
    a = theta + BEAMS
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (ROOM[1] - x) / c, np.where(c < 0, (ROOM[0] - x) / c, np.inf))
        ty = np.where(s > 0, (ROOM[3] - y) / s, np.where(s < 0, (ROOM[2] - y) / s, np.inf))
    return np.minimum(tx, ty)


def _yaw(t: np.ndarray, seed: int) -> np.ndarray:
    """A robot turning on the spot: turns of +-0.7 rad/s for 1-3 s between pauses of 0.5-2 s."""
    rng = np.random.default_rng(seed)
    edges, rates, now = [0.0], [], 0.0
    while now < float(t.max()) + 5:
        turn = float(rng.uniform(1, 3))
        pause = float(rng.uniform(0.5, 2))
        rates += [float(rng.choice([-0.7, 0.7])), 0.0]
        now += turn
        edges.append(now)
        now += pause
        edges.append(now)
    e = np.array(edges)
    yaw_at_edges = np.concatenate([[0.0], np.cumsum(np.diff(e) * np.array(rates))])
    return np.interp(t, e, yaw_at_edges)


def _series(lag_s: float, seed: int = 1, duration_s: float = 80.0):  # type: ignore[no-untyped-def]
    """Scans at 5 Hz and odometry at 20 Hz; the odometry stamped t + lag_s describes the robot at t."""
    scan_t = np.arange(0.0, duration_s, 0.2) + 0.013
    ranges = np.stack([_room_ranges(*ROBOT_XY, float(th)) for th in _yaw(scan_t, seed)])
    odom_t = np.arange(0.0, duration_s, 0.05)
    odom_yaw = _yaw(odom_t - lag_s, seed)
    return scan_t, ranges, odom_t, odom_yaw


@pytest.mark.parametrize("lag_s", [-0.3, -0.11, 0.0, 0.15, 0.25])
def test_the_lag_is_measured_from_the_scans(lag_s: float) -> None:
    scan_t, ranges, odom_t, odom_yaw = _series(lag_s)
    est = clock.estimate_odometry_lag((scan_t * 1e9).astype(np.int64), ranges, float(BEAMS[0]),
                                      math.radians(1.0), 40.0, (odom_t * 1e9).astype(np.int64),
                                      odom_yaw)  # fmt: skip
    assert est is not None and est.pairs > 300
    assert abs(est.lag_s - lag_s) <= 0.02
    assert est.cost_at_lag <= est.cost_at_zero


def test_too_few_scans_measure_nothing() -> None:
    scan_t, ranges, odom_t, odom_yaw = _series(0.1, duration_s=10.0)
    est = clock.estimate_odometry_lag((scan_t * 1e9).astype(np.int64), ranges, float(BEAMS[0]),
                                      math.radians(1.0), 40.0, (odom_t * 1e9).astype(np.int64),
                                      odom_yaw)  # fmt: skip
    assert est is None


def test_a_robot_that_does_not_turn_has_no_lag() -> None:
    scan_t = np.arange(0.0, 60.0, 0.2)
    ranges = np.stack([_room_ranges(-2.0 + 0.05 * k, 0.0, 0.0) for k in range(scan_t.size)])
    odom_t = np.arange(0.0, 60.0, 0.05)
    est = clock.estimate_odometry_lag((scan_t * 1e9).astype(np.int64), ranges, float(BEAMS[0]),
                                      math.radians(1.0), 40.0, (odom_t * 1e9).astype(np.int64),
                                      np.zeros(odom_t.size))  # fmt: skip
    assert est is not None and est.lag_s == 0.0


def _naive_histogram(ranges: np.ndarray, a0: float, da: float, rmax: float) -> np.ndarray:
    """clock.direction_histograms for one scan, loop by loop."""
    bins = clock.BINS
    h = [0.0] * bins
    cap = min(rmax, clock.RANGE_CAP_M) - 1e-3
    for k in range(len(ranges) - 1):
        r0, r1 = float(ranges[k]), float(ranges[k + 1])
        if not (0.05 < r0 < cap and 0.05 < r1 < cap):
            continue
        x0, y0 = r0 * math.cos(a0 + k * da), r0 * math.sin(a0 + k * da)
        x1, y1 = r1 * math.cos(a0 + (k + 1) * da), r1 * math.sin(a0 + (k + 1) * da)
        length = math.hypot(x1 - x0, y1 - y0)
        if not (clock.SEGMENT_MIN_M < length < clock.SEGMENT_MAX_M):
            continue
        phi = math.atan2(y1 - y0, x1 - x0) % math.pi
        h[min(int(phi * bins / math.pi), bins - 1)] += length
    half = int(math.ceil(3 * clock.SMOOTH_DEG * bins / 180.0))
    g = [math.exp(-0.5 * (k * 180.0 / bins / clock.SMOOTH_DEG) ** 2) for k in range(-half, half + 1)]
    total = sum(g)
    return np.array([sum(h[(b - k) % bins] * g[k + half] / total for k in range(-half, half + 1))
                     for b in range(bins)])  # fmt: skip


def test_direction_histograms_against_a_loop_twin() -> None:
    rng = np.random.default_rng(3)
    for _ in range(6):
        pose = (float(rng.uniform(-3, 3)), float(rng.uniform(-2, 2)), float(rng.uniform(-math.pi, math.pi)))
        r = _room_ranges(*pose) + rng.normal(0, 0.01, BEAMS.size)
        r[rng.random(BEAMS.size) < 0.1] = 40.0  # no return
        got = clock.direction_histograms(r[None, :], float(BEAMS[0]), math.radians(1.0), 40.0)[0]
        np.testing.assert_allclose(got, _naive_histogram(r, float(BEAMS[0]), math.radians(1.0), 40.0),
                                   atol=1e-9)  # fmt: skip


def test_scan_rotations_recover_a_known_turn() -> None:
    rng = np.random.default_rng(4)
    turns = rng.uniform(-12, 12, 40)
    scans = [_room_ranges(*ROBOT_XY, 0.3)] + [_room_ranges(*ROBOT_XY, 0.3 + math.radians(d)) for d in turns]
    hist = clock.direction_histograms(np.stack(scans), float(BEAMS[0]), math.radians(1.0), 40.0)
    i = np.zeros(turns.size, dtype=np.int64)
    j = np.arange(1, turns.size + 1)
    # the odometry's guess may be 10 deg off; the search window is 15 deg
    got = clock.scan_rotations(hist, i, j, np.radians(turns + rng.uniform(-10, 10, turns.size)), 15.0)
    np.testing.assert_allclose(np.degrees(got), turns, atol=0.2)


def _turning_clf(tmp: Path, lag_s: float, t0: float = 1000.0) -> Path:
    scan_t, ranges, odom_t, odom_yaw = _series(lag_s)
    lines = ["PARAM robot_frontlaser_offset 0.0 nohost 0", "PARAM robot_front_laser_max 40.0 nohost 0"]
    events = [(t, odom_line(*ROBOT_XY, float(th), f"{t0 + t:.6f}"))
              for t, th in zip(odom_t, odom_yaw, strict=True)]  # fmt: skip
    scan_yaw = np.interp(scan_t, odom_t, odom_yaw)
    for t, r, th in zip(scan_t, ranges, scan_yaw, strict=True):
        pose = (*ROBOT_XY, float(th))
        events.append((t, flaser_line(r, pose, pose, f"{t0 + t:.6f}")))
    events.sort(key=lambda e: e[0])
    p = tmp / "turning.clf"
    p.write_text("\n".join(lines + [e[1] for e in events]) + "\n")
    return p


def test_import_corrects_the_odometry_clock(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    raw = _turning_clf(tmp_path, -0.2)
    out = tmp_path / "run.mcap"
    ahead = r"turning\.clf: the odometry's clock runs 0\.2. s ahead of the laser"
    with pytest.warns(UserWarning, match=ahead):
        res = runner.invoke(cli, ["import", "carmen", str(raw), "-o", str(out)])
    assert res.exit_code == 0, res.output
    log = load_recorded(out)
    lag = float(log.metadata["odometry_lag_s"])
    assert abs(lag + 0.2) <= 0.02 and log.metadata["odometry_lag_measured_s"] == repr(lag)
    kept = tmp_path / "kept.mcap"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = runner.invoke(cli, ["import", "carmen", str(raw), "--odometry-lag", "off", "-o", str(kept)])
    assert res.exit_code == 0, res.output
    k = load_recorded(kept)
    assert k.metadata["odometry_lag_s"] == "0.0" and "odometry_lag_measured_s" not in k.metadata
    # the odometry is stamped later by the lag; the poses are the same
    np.testing.assert_array_equal(log.odom_t_ns - k.odom_t_ns, np.full(k.odom_t_ns.size, round(-lag * 1e9)))
    np.testing.assert_array_equal(log.odom_pose, k.odom_pose)
    given = tmp_path / "given.mcap"
    res = runner.invoke(cli, ["import", "carmen", str(raw), "--odometry-lag", "-0.1", "-o", str(given)])
    assert res.exit_code == 0, res.output
    np.testing.assert_array_equal(load_recorded(given).odom_t_ns - k.odom_t_ns, 100_000_000)


@pytest.mark.parametrize("value", ["soon", "5", "nan", "inf"])
def test_a_bad_odometry_lag_is_one_line(tmp_path: Path, runner, value: str) -> None:  # type: ignore[no-untyped-def]
    raw = _turning_clf(tmp_path, 0.0)
    out = tmp_path / "run.mcap"
    res = runner.invoke(cli, ["import", "carmen", str(raw), "--odometry-lag", value, "-o", str(out)])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--odometry-lag" in lines[0] and "auto, off or a lag" in lines[0]
    assert not out.exists()


def test_a_lag_before_the_clocks_zero_is_refused(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    raw = _turning_clf(tmp_path, 0.0, t0=0.0)
    out = tmp_path / "run.mcap"
    res = runner.invoke(cli, ["import", "carmen", str(raw), "--odometry-lag", "0.5", "-o", str(out)])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--odometry-lag" in lines[0] and "before the clock's zero" in lines[0]
    assert not out.exists()


def _turning_bag(path: Path, lag_s: float) -> None:
    """The turning robot as a ROS 1 bag (LaserScan and Odometry, stamped in their headers)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ty = ts.types
    t0 = 1_600_000_000_000_000_000
    scan_t, ranges, odom_t, odom_yaw = _series(lag_s)

    def header(t: int, frame: str) -> object:
        return ty["std_msgs/msg/Header"](
            seq=0, stamp=ty["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id=frame
        )

    vec = ty["geometry_msgs/msg/Vector3"]
    events = []
    for t, yaw in zip(odom_t, odom_yaw, strict=True):
        stamp = t0 + int(round(t * 1e9))
        q = ty["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        point = ty["geometry_msgs/msg/Point"](x=ROBOT_XY[0], y=ROBOT_XY[1], z=0.0)
        pose = ty["geometry_msgs/msg/Pose"](position=point, orientation=q)
        zero = vec(x=0.0, y=0.0, z=0.0)
        msg = ty["nav_msgs/msg/Odometry"](
            header=header(stamp, "odom"), child_frame_id="base_link",
            pose=ty["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=ty["geometry_msgs/msg/TwistWithCovariance"](
                twist=ty["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                covariance=np.zeros(36)))  # fmt: skip
        events.append((stamp, "odom", ts.serialize_ros1(msg, "nav_msgs/msg/Odometry")))
    for t, r in zip(scan_t, ranges, strict=True):
        stamp = t0 + int(round(t * 1e9))
        msg = ty["sensor_msgs/msg/LaserScan"](
            header=header(stamp, "base_link"), angle_min=float(BEAMS[0]), angle_max=float(BEAMS[-1]),
            angle_increment=math.radians(1.0), time_increment=0.0, scan_time=0.2, range_min=0.02,
            range_max=40.0, ranges=r.astype(np.float32),
            intensities=np.zeros(0, dtype=np.float32))  # fmt: skip
        events.append((stamp, "scan", ts.serialize_ros1(msg, "sensor_msgs/msg/LaserScan")))
    events.sort(key=lambda e: e[0])
    with Writer(path) as w:
        conns = {"odom": w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts),
                 "scan": w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)}  # fmt: skip
        for stamp, kind, raw in events:
            w.write(conns[kind], stamp, raw)


def test_rosbag1_import_corrects_the_odometry_clock(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    bag = tmp_path / "turning.bag"
    _turning_bag(bag, 0.2)
    out = tmp_path / "run.mcap"
    with pytest.warns(UserWarning, match=r"turning\.bag: the odometry's clock runs 0\.2. s behind the laser"):
        res = runner.invoke(cli, ["import", "rosbag1", str(bag), "-o", str(out)])
    assert res.exit_code == 0, res.output
    lag = float(load_recorded(out).metadata["odometry_lag_s"])
    assert abs(lag - 0.2) <= 0.02
    kept = tmp_path / "kept.mcap"
    res = runner.invoke(cli, ["import", "rosbag1", str(bag), "--odometry-lag", "off", "-o", str(kept)])
    assert res.exit_code == 0, res.output
    np.testing.assert_array_equal(load_recorded(out).odom_t_ns - load_recorded(kept).odom_t_ns,
                                  -int(round(lag * 1e9)))  # fmt: skip
