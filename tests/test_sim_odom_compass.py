"""The simulator stops hiding what real logs do: ``/odom`` in a frame of its own (a rigid offset from frame
``map``, random per seed unless the scenario sets it), and a robot without a compass; byte-identical logs
per seed with every new feature on."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_sim_engine import small

from histloc_cli.log import topics as T
from histloc_cli.log.reader import LogReader, load_simulation
from histloc_cli.log.writer import write_simulation
from histloc_cli.scenario import ODOM_FRAME_RANDOM_XY_M
from histloc_cli.simulate import simulate
from histloc_cli.simulate.engine import odometry_frame_offset, pose_in_frame

SAME_STREAMS = ("gt_t_ns", "gt_pose", "odom_t_ns", "odom_twist", "sonar_t_ns", "sonar_id", "sonar_range_m")


def to_map(odom_pose: np.ndarray, frame: tuple[float, float, float]) -> np.ndarray:
    """(N, 3) odometry poses put into frame map with ``frame`` (the pose of odom in map)."""
    c, s = math.cos(frame[2]), math.sin(frame[2])
    return np.column_stack(
        [
            frame[0] + c * odom_pose[:, 0] - s * odom_pose[:, 1],
            frame[1] + s * odom_pose[:, 0] + c * odom_pose[:, 1],
            odom_pose[:, 2] + frame[2],
        ]
    )


def test_random_offset_per_seed_leaves_every_other_stream_alone(tmp_path: Path) -> None:
    """Default ``random``: the offset differs between seeds and is the same for one seed; the odometry is the
    ``start`` run's odometry moved rigidly by it; truth, twist, sonar and compass are bit-identical."""
    rnd = simulate(small(tmp_path, name="rnd"))
    again = simulate(small(tmp_path, name="rnd"))
    start = simulate(small(tmp_path, name="start", robot={"odometry": {"frame_offset": "start"}}))
    for name in (*SAME_STREAMS, "compass_t_ns", "compass_heading_rad"):
        np.testing.assert_array_equal(getattr(rnd, name), getattr(start, name), err_msg=name)
    assert tuple(start.odom_pose[0]) == (0.0, 0.0, 0.0)  # the frame of a robot that zeroes at power-on
    frame = tuple(json.loads(rnd.metadata["odom_frame_offset"]))
    assert frame == tuple(json.loads(again.metadata["odom_frame_offset"]))
    assert tuple(json.loads(start.metadata["odom_frame_offset"])) == pytest.approx((2.0, 4.0, 0.0))
    np.testing.assert_array_equal(rnd.odom_pose, again.odom_pose)
    # the same odometry, seen from another frame: put both into map, they agree
    a = to_map(rnd.odom_pose, frame)
    b = to_map(start.odom_pose, (2.0, 4.0, 0.0))
    np.testing.assert_allclose(a[:, :2], b[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.cos(a[:, 2] - b[:, 2]), 1.0, atol=1e-12)
    assert np.abs(rnd.odom_pose[:, 2]).max() <= math.pi
    # offsets of many seeds cover the documented ranges
    sc = small(tmp_path, name="draws").scenario
    draws = np.array([odometry_frame_offset(sc, seed) for seed in range(400)])
    assert np.abs(draws[:, :2]).max() <= ODOM_FRAME_RANDOM_XY_M and np.abs(draws[:, :2]).max() > 45.0
    assert draws[:, 2].min() >= -math.pi and draws[:, 2].max() < math.pi
    assert draws[:, 2].min() < -3.0 and draws[:, 2].max() > 3.0
    assert len({tuple(d) for d in draws}) == 400
    other = simulate(small(tmp_path, name="rnd"), seed=8)
    assert json.loads(other.metadata["odom_frame_offset"]) != list(frame)


def test_given_offset_is_used(tmp_path: Path) -> None:
    rec = simulate(
        small(tmp_path, robot={"odometry": {"frame_offset": {"x_m": 10.0, "y_m": -20.0, "yaw_deg": 90.0}}})
    )
    frame = (10.0, -20.0, math.pi / 2)
    assert json.loads(rec.metadata["odom_frame_offset"]) == pytest.approx(list(frame))
    assert tuple(rec.odom_pose[0]) == pose_in_frame((2.0, 4.0, 0.0), frame)
    assert rec.odom_pose[0] == pytest.approx((24.0, 8.0, -math.pi / 2))  # odom's x axis is map's +y
    identity = simulate(small(tmp_path, robot={"odometry": {"frame_offset": {"x_m": 0.0, "y_m": 0.0}}}))
    assert identity.odom_pose[0] == pytest.approx((2.0, 4.0, 0.0))


def test_pose_in_frame_inverts_the_frame() -> None:
    rng = np.random.default_rng(81)
    for _ in range(200):
        x, y, yaw = (float(v) for v in rng.uniform(-60, 60, 3))
        fx, fy, fyaw = (float(v) for v in rng.uniform(-60, 60, 3))
        pose = (x, y, math.remainder(yaw, 2 * math.pi))
        frame = (fx, fy, math.remainder(fyaw, 2 * math.pi))
        local = pose_in_frame(pose, frame)
        back = to_map(np.array([local]), frame)[0]
        assert back[:2] == pytest.approx(pose[:2], abs=1e-9)
        assert math.cos(back[2] - pose[2]) == pytest.approx(1.0, abs=1e-12)
        assert pose_in_frame(pose, pose) == (0.0, 0.0, 0.0)


def test_no_compass_no_topic_and_nothing_else_changes(tmp_path: Path) -> None:
    """``robot.compass: null``: no readings, no compass mount, no ``/compass/heading`` channel and no
    ``compass_link`` in ``/tf_static``; every other stream is bit-identical to the run with a compass; the
    log reads back."""
    with_compass = simulate(small(tmp_path, name="with"))
    rec = simulate(small(tmp_path, name="without", robot={"compass": None}))
    assert rec.compass_mount is None and rec.compass_t_ns.size == 0 and rec.compass_heading_rad.size == 0
    for name in (*SAME_STREAMS, "odom_pose"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(with_compass, name), err_msg=name)
    path = tmp_path / "run.mcap"
    write_simulation(rec, path)
    with LogReader(path) as r:
        assert T.COMPASS_HEADING not in r.topics()
        assert set(r.topics()) == set(T.SIMULATION_TOPICS) - {T.COMPASS_HEADING}
        tf = next(r.iter_messages([T.TF_STATIC])).msg
        assert [t.child_frame_id for t in tf.transforms] == [f"sonar_{i:02d}" for i in range(16)]
        assert r.metadata()[T.METADATA_NAME]["compass_mount"] == "null"
        # no map -> odom anywhere: the robot does not know it
        frames = {(t.header.frame_id, t.child_frame_id) for m in r.iter_messages([T.TF])
                  for t in m.msg.transforms}
        assert frames == {("odom", "base_link")}
    back = load_simulation(path)
    assert back.compass_mount is None and back.compass_t_ns.size == 0
    np.testing.assert_allclose(back.odom_pose, rec.odom_pose, atol=1e-12)  # yaw via quaternions
    assert back.metadata["odom_frame_offset"] == rec.metadata["odom_frame_offset"]
    with_path = tmp_path / "with.mcap"
    write_simulation(with_compass, with_path)
    assert load_simulation(with_path).compass_mount == (0.0, 0.0)


def test_everything_new_at_once_gives_the_same_bytes_per_seed(tmp_path: Path) -> None:
    """Random odometry frame, no compass, a box and two people: the same scenario and seed give the same MCAP
    bytes; another seed gives other bytes (and another odometry frame)."""
    fields: dict[str, Any] = {
        "robot": {"compass": None},
        "world_changes": [{"type": "box", "x_m": 3.5, "y_m": 2.5, "size_x_m": 0.6, "size_y_m": 0.4}],
        "people": [
            {"path": [{"x_m": 3.0, "y_m": 4.0}, {"x_m": 8.0, "y_m": 4.0}], "speed_mps": 0.7},
            {
                "path": [{"x_m": 8.0, "y_m": 1.0}, {"x_m": 8.0, "y_m": 7.0}],
                "loop": False,
                "start_time_s": 4.0,
            },
        ],
    }
    loaded = small(tmp_path, **fields)
    paths = [tmp_path / f"run{i}.mcap" for i in range(3)]
    write_simulation(simulate(loaded), paths[0])
    write_simulation(simulate(loaded), paths[1])
    write_simulation(simulate(loaded, seed=99), paths[2])
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert paths[0].read_bytes() != paths[2].read_bytes()
    a, c = load_simulation(paths[0]), load_simulation(paths[2])
    assert a.metadata["odom_frame_offset"] != c.metadata["odom_frame_offset"]
    assert int(a.metadata["sim_people_stop_steps"]) >= 0 and a.compass_mount is None


def test_compass_bias_event_offsets_exactly_its_stretch(tmp_path: Path) -> None:
    """``{type: compass_bias}``: every compass reading stamped inside [time_s, time_s + duration_s) reads
    ``bias_deg`` more (wrapped), every other reading and stream is bit-identical; without a compass it is
    an error naming the event."""
    from histloc_cli.errors import ScenarioError
    from histloc_cli.log.records import EPOCH_NS

    plain = simulate(small(tmp_path, name="plain"))
    ev = {"type": "compass_bias", "time_s": 10.0, "duration_s": 8.0, "bias_deg": 170.0}
    biased = simulate(small(tmp_path, name="biased", events=[ev]))
    for name in (*SAME_STREAMS, "odom_pose", "compass_t_ns"):
        np.testing.assert_array_equal(getattr(biased, name), getattr(plain, name), err_msg=name)
    t = (biased.compass_t_ns - EPOCH_NS) / 1e9  # the simulated time since the start
    inside = (t >= 10.0) & (t < 18.0)
    assert 0 < inside.sum() < inside.size
    d = np.degrees(np.angle(np.exp(1j * (biased.compass_heading_rad - plain.compass_heading_rad))))
    np.testing.assert_allclose(d[inside], 170.0, atol=1e-9)
    np.testing.assert_array_equal(biased.compass_heading_rad[~inside], plain.compass_heading_rad[~inside])
    assert np.all(np.abs(biased.compass_heading_rad) <= math.pi)
    with pytest.raises(ScenarioError, match=r"events\[0\]\.type.*no compass"):
        simulate(small(tmp_path, name="nocompass", robot={"compass": None}, events=[ev]))
