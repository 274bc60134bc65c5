"""CARMEN parser (histloc_cli.recorded.carmen): every line type, compression, malformed lines, stamps."""

from __future__ import annotations

import bz2
import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from naive_recorded import flaser_line, odom_line, rawlaser_line, robotlaser_line

from histloc_cli.cli.main import cli
from histloc_cli.errors import InputError
from histloc_cli.recorded import carmen

RANGES = np.round(np.linspace(1.0, 3.0, 180), 2)


def _snippet() -> str:
    lines = [
        "# CARMEN Logfile",
        "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp",
        "PARAM robot_frontlaser_offset -0.04 100.000100 host 0.0",
        "PARAM robot_front_laser_max 30.5 nohost 0",
        "SYNC start 100.000200 host 0.0",
        odom_line(0.0, 0.0, 0.0, "100.100001", tv=0.2, rv=0.1),
        flaser_line(RANGES, (0.96, 0.0, 0.0), (1.0, 0.0, 0.0), "100.150001"),
        flaser_line(RANGES[::-1], (0.0, 0.0, math.pi), (0.04, 0.0, math.pi), "100.160001", kind="RLASER"),
        robotlaser_line(RANGES[:90], (1.0, 2.0, 0.5), (1.1, 2.0, 0.5), "100.200001"),
        rawlaser_line(RANGES[:45], "100.250001"),
        "TRUEPOS 5.0 6.0 0.7 1.0 0.0 0.0 100.300001 host 0.0",
        odom_line(0.1, 0.0, 0.01, "100.400001"),
        "NMEA-GGA 1 2 3 100.5 host 0.0",
        "",
    ]
    return "\n".join(lines)


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    data = text.encode()
    if name.endswith(".bz2"):
        data = bz2.compress(data)
    elif name.endswith(".gz"):
        data = gzip.compress(data, mtime=0)
    p.write_bytes(data)
    return p


def test_every_line_type_is_read(tmp_path: Path) -> None:
    log = carmen.read_carmen(_write(tmp_path, "run.clf", _snippet()))
    assert log.params["robot_frontlaser_offset"] == "-0.04"
    assert log.laser_mount() == (-0.04, 0.0, 0.0)
    assert log.odom_t_ns.tolist() == [100_100_001_000, 100_400_001_000]
    np.testing.assert_allclose(log.odom_pose[1], [0.1, 0.0, 0.01])
    np.testing.assert_allclose(log.odom_twist[0], [0.2, 0.1])
    fl = log.lasers["FLASER"]
    assert fl.n_beams == 180 and fl.angle_min_rad == -math.pi / 2
    assert fl.angle_increment_rad == pytest.approx(math.pi / 180)
    assert fl.max_range_m == 30.5  # PARAM robot_front_laser_max
    np.testing.assert_allclose(fl.ranges_m[0], RANGES, atol=1e-6)
    np.testing.assert_allclose(fl.laser_pose[0], [0.96, 0.0, 0.0])
    np.testing.assert_allclose(fl.robot_pose[0], [1.0, 0.0, 0.0])
    assert log.lasers["RLASER"].max_range_m == carmen.DEFAULT_MAX_RANGE_M
    rl = log.lasers["ROBOTLASER1"]
    assert rl.n_beams == 90 and rl.max_range_m == 50.0
    np.testing.assert_allclose(rl.robot_pose[0], [1.1, 2.0, 0.5])
    raw = log.lasers["RAWLASER1"]
    assert raw.n_beams == 45 and np.isnan(raw.laser_pose).all()
    np.testing.assert_allclose(log.truepos_pose[0], [5.0, 6.0, 0.7])
    assert log.skipped == {"NMEA-GGA": 1, "SYNC": 1}
    # the preferred front laser is the new layout
    assert log.laser("front") is rl and log.laser("rear") is log.lasers["RLASER"]


@pytest.mark.parametrize("name", ["run.clf", "run.clf.gz", "run.clf.bz2"])
def test_plain_gzip_bzip2_read_the_same(tmp_path: Path, name: str) -> None:
    ref = carmen.read_carmen(_write(tmp_path, "ref.clf", _snippet()))
    log = carmen.read_carmen(_write(tmp_path, name, _snippet()))
    assert log.odom_t_ns.tolist() == ref.odom_t_ns.tolist()
    assert np.array_equal(log.lasers["FLASER"].ranges_m, ref.lasers["FLASER"].ranges_m)
    assert log.skipped == ref.skipped


@pytest.mark.parametrize(
    ("line", "expect"),
    [
        ("ODOM 1 2 3 4 5 100.1 host 0", "ODOM: expected x y theta tv rv accel then ipc_timestamp"),
        ("ODOM 1 2 abc 4 5 6 100.1 host 0", "x y theta tv rv accel: expected numbers, got 'abc'"),
        ("ODOM 1 2 nan 4 5 6 100.1 host 0", "expected finite numbers, got 'nan'"),
        ("FLASER 3 1.0 2.0 0 0 0 0 0 0 100.1 host 0", "FLASER: expected"),
        ("FLASER x 1.0 2.0 100.1 host 0", "num_readings: expected a whole number, got 'x'"),
        ("ODOM 1 2 3 4 5 6 yesterday host 0", "ipc_timestamp: expected seconds"),
        ("ROBOTLASER1 0 -1.57 3.14 0.0174 50 0.01 0 2 1.0 1.0 0 1 2 3", "ROBOTLASER1: expected"),
    ],
)
def test_malformed_line_names_file_and_line(tmp_path: Path, line: str, expect: str) -> None:
    text = "# header\n" + odom_line(0, 0, 0, "100.000001") + "\n" + line + "\n"
    path = _write(tmp_path, "bad.clf", text)
    with pytest.raises(InputError) as err:
        carmen.read_carmen(path)
    assert str(err.value).startswith(f"{path}:3: ")
    assert expect in str(err.value)


def test_malformed_line_cli_exit_2(tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    path = _write(tmp_path, "bad.clf.bz2", odom_line(0, 0, 0, "100.000001") + "\nFLASER 2 1.0\n")
    res = runner.invoke(cli, ["import", "carmen", str(path), "-o", str(tmp_path / "out.mcap")])
    assert res.exit_code == 2
    assert res.output.startswith(f"error: {path}:2: FLASER: expected")
    assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "out.mcap").exists()


def test_beam_count_change_is_an_error(tmp_path: Path) -> None:
    text = "\n".join(
        [
            flaser_line(RANGES, (0, 0, 0), (0, 0, 0), "1.000001"),
            flaser_line(RANGES[:10], (0, 0, 0), (0, 0, 0), "1.100001"),
        ]
    )
    with pytest.raises(InputError, match=r":2: FLASER: expected 180 beams"):
        carmen.read_carmen(_write(tmp_path, "x.clf", text))


def test_flaser_increment_guess() -> None:
    assert carmen.flaser_angle_increment_rad(180) == pytest.approx(math.radians(1.0))
    assert carmen.flaser_angle_increment_rad(361) == pytest.approx(math.radians(0.5))
    assert carmen.flaser_angle_increment_rad(401) == pytest.approx(math.radians(0.25))
    assert carmen.flaser_angle_increment_rad(91) == pytest.approx(math.pi / 90)


# --------------------------------------------------------------------------------------------- stamps


def test_stamp_candidates() -> None:
    assert carmen.parse_stamp_ns("976052858.404130") == 976052858_404130000
    assert carmen.parse_stamp_ns("32.9068") == 32_906800000
    assert carmen.parse_stamp_ns("1.5e-05") == 15000
    assert carmen.stamp_candidates_ns("858.404130") == [858_404130000, 858_040413000]
    assert carmen.stamp_candidates_ns("858.400000")[-1] == 858_000004000
    assert carmen.stamp_candidates_ns("858.404131") == [858_404131000]
    with pytest.raises(ValueError):
        carmen.parse_stamp_ns("12:00")


def _unpadded(t_s: float) -> str:
    """How the buggy logger printed t: ``sec.usec`` without zero padding, reprinted with 6 decimals."""
    sec = int(t_s)
    usec = int(round((t_s - sec) * 1e6))
    return f"{float(f'{sec}.{usec}'):.6f}"


def test_intel_like_unpadded_stamps_are_repaired() -> None:
    rng = np.random.default_rng(4)
    t = 976052857.3 + np.cumsum(rng.uniform(0.08, 0.12, size=400))
    texts = [_unpadded(v) for v in t]
    assert sum(a != f"{b:.6f}" for a, b in zip(texts, t, strict=True)) > 20  # the misprint happens
    got, repaired = carmen.repair_unpadded_stamps(texts)
    truth_ns = np.array([carmen.parse_stamp_ns(f"{v:.6f}") for v in t])
    assert np.array_equal(got, truth_ns)
    assert repaired.sum() == sum(a != f"{b:.6f}" for a, b in zip(texts, t, strict=True))


def test_stamps_in_order_are_kept() -> None:
    # stamps ending in 0 that are already in order (no sign of the misprint): kept as written
    texts = ["1211.520320", "1211.640330", "1211.750860", "1211.868610", "1212.003700", "1212.110010"]
    got, repaired = carmen.repair_unpadded_stamps(texts)
    assert not repaired.any()
    assert got.tolist() == [carmen.parse_stamp_ns(x) for x in texts]


def test_real_intel_stamps_repaired_and_in_order(tmp_path: Path) -> None:
    """The first 2000 lines of the shipped Intel log: the documented misprint is there and gets fixed."""
    src = Path(__file__).resolve().parent.parent / "data" / "datasets" / "intel" / "intel.clf.bz2"
    with bz2.open(src, "rt") as fh:
        head = "".join(next(fh) for _ in range(2000))
    log = carmen.read_carmen(_write(tmp_path, "intel_head.clf", head))
    assert log.repaired_stamps > 50
    assert int((np.diff(log.odom_t_ns) < 0).sum()) <= 2
    assert int((np.diff(log.lasers["FLASER"].t_ns) < 0).sum()) == 0
    # the line the data set's README names: 976052858.404130 is 976052858.040413
    assert 976052858_040413000 in log.odom_t_ns.tolist()
