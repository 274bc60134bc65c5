"""The whole simulation: the drive kernel against its plain-Python twin, determinism, timing, events."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import naive_sim as naive
import numpy as np
import pytest
from test_sim_worlds import SMALL_GOALS, SMALL_WORLD, write_scenario

from histloc_cli.errors import ScenarioError
from histloc_cli.log.records import EPOCH_NS
from histloc_cli.simulate import simulate
from histloc_cli.simulate.engine import (
    REPLAN_MARGIN_CELLS,
    make_schedule,
    odometry_frame_offset,
    pose_in_frame,
    prepare,
    sample_times_ns,
)
from histloc_cli.simulate.motion import CONTROL_PERIOD_S, HEADING_GAIN_PER_S
from histloc_cli.simulate.odometry import WheelModel
from histloc_cli.simulate.people import PeopleTracks, people_positions
from histloc_cli.simulate.sonar import SonarModel, fire_sonars

QUIET: dict[str, Any] = {  # every noise source off
    "sonar": {k: {"enabled": False} for k in ("range", "specular", "dropout", "crosstalk")},
    "odometry": {"enabled": False},
    "compass": {"enabled": False},
}


def test_drive_kernel_equals_plain_python_twin(tmp_path: Path) -> None:
    """12 random short runs on the small world (random start, goals, kidnaps, rates, odometry frame
    offsets, people walking across the route): the kernel's ground truth, odometry, twist and speed at every
    sample equal the twin's to 1e-9, and so do its counters."""
    rng = np.random.default_rng(51)
    people_stops = 0
    free = [(1.0, 1.0), (2.0, 4.0), (3.5, 2.0), (7.5, 6.0), (8.5, 1.2), (6.5, 4.0), (3.8, 5.0), (9.0, 7.0)]
    for case in range(12):
        pick = rng.permutation(len(free))
        start = free[pick[0]]
        goals = [free[j] for j in pick[1 : int(rng.integers(2, 5))]]
        events = []
        if case % 3 == 0:
            to = free[pick[-1]]
            events.append(
                {
                    "type": "kidnap",
                    "time_s": float(rng.uniform(2, 8)),
                    "to": {"x_m": to[0], "y_m": to[1], "yaw_deg": float(rng.uniform(-180, 180))},
                }
            )
        offset: Any = ["random", "start", {"x_m": -3.0, "y_m": 40.0, "yaw_deg": 135.0}][case % 3]
        people = []
        if case % 4 != 1:  # people walking along free lines of the small world, across the robot's way
            for _ in range(int(rng.integers(1, 4))):
                lo, hi = (float(v) for v in np.sort(rng.uniform(1.0, 7.0, 2)))
                a, b = [((lo, 4.0), (hi + 2.0, 4.0)), ((3.0, lo), (3.0, hi)), ((8.0, lo), (8.0, hi))][
                    int(rng.integers(0, 3))
                ]
                people.append(
                    {
                        "radius_m": float(rng.uniform(0.15, 0.4)),
                        "speed_mps": float(rng.uniform(0.2, 1.2)),
                        "path": [{"x_m": a[0], "y_m": a[1]}, {"x_m": b[0], "y_m": b[1]}],
                        "loop": bool(rng.integers(0, 2)),
                        "start_time_s": float(rng.uniform(0, 3)),
                    }
                )
            people = [
                q
                for q in people
                if math.dist((q["path"][0]["x_m"], q["path"][0]["y_m"]), start) > q["radius_m"] + 0.3
            ]
        loaded = write_scenario(
            tmp_path,
            SMALL_WORLD,
            name=f"c{case}",
            duration_s=float(rng.uniform(6, 14)),
            start=(start[0], start[1], float(rng.uniform(-180, 180))),
            goals=goals,
            loop_goals=bool(case % 2),
            seed=int(rng.integers(0, 1000)),
            events=events,
            rates={
                "ground_truth_hz": float(rng.choice([7.0, 50.0, 100.0])),
                "odom_hz": 30.0,
                "physics_hz": float(rng.choice([50.0, 100.0])),
            },
            robot={"odometry": {"frame_offset": offset}},
            people=people,
        )
        record = simulate(loaded)
        sc = loaded.scenario
        world, nav_grid = prepare(record.grid, sc)
        schedule = make_schedule(sc)
        draws = np.random.Generator(np.random.PCG64(sc.seed))
        slip_z = draws.standard_normal((schedule.n_steps, 2))
        streams = (schedule.gt_t_ns, schedule.odom_t_ns, schedule.firing_t_ns, schedule.compass_t_ns)
        sample_t, inverse = np.unique(np.concatenate(streams), return_inverse=True)
        kidnaps = [e for e in sc.events if e.type == "kidnap"]
        r = sc.robot
        wheels = WheelModel.from_umbmark(
            wheel_diameter_m=r.wheel_diameter_m,
            track_m=r.track_m,
            ed_actual=sc.noise.odometry.actual.ed,
            eb_actual=sc.noise.odometry.actual.eb,
            ed_calibrated=sc.noise.odometry.calibration.ed,
            eb_calibrated=sc.noise.odometry.calibration.eb,
            slip_sigma_per_sqrt_m=sc.noise.odometry.slip_sigma_per_sqrt_m,
            slip_sigma_rad_per_sqrt_rad=sc.noise.odometry.slip_sigma_rad_per_sqrt_rad,
        )
        twin = naive.drive_loop(
            n_steps=schedule.n_steps,
            dt_ns=schedule.dt_ns,
            limits=(
                r.max_speed_mps,
                math.radians(r.max_turn_rate_dps),
                r.max_accel_mps2,
                2 * r.max_accel_mps2 / r.track_m,
            ),
            heading_gain=HEADING_GAIN_PER_S,
            control_steps=max(1, round(CONTROL_PERIOD_S * 1e9 / schedule.dt_ns)),
            radius_m=r.radius_m,
            occupied=world.occupied,
            map_geometry=(record.grid.resolution_m, record.grid.origin_x_m, record.grid.origin_y_m),
            nav_cost=nav_grid.cost,
            nav_geometry=(nav_grid.resolution_m, nav_grid.origin_x_m, nav_grid.origin_y_m),
            margin=REPLAN_MARGIN_CELLS,
            lookahead_cells=max(1, math.ceil(sc.navigation.lookahead_m / nav_grid.resolution_m)),
            goal_tolerance_m=sc.navigation.goal_tolerance_m,
            goals=np.array([(g.x_m, g.y_m) for g in sc.goals]),
            loop_goals=sc.loop_goals,
            wheels=wheels.kernel_args(),
            slip_z=slip_z,
            kidnap_step=np.array(
                [-(-round(e.time_s * 1e9) // schedule.dt_ns) for e in kidnaps], dtype=np.int64
            ),
            kidnap_pose=np.array([(e.to.x_m, e.to.y_m, e.to.yaw_rad) for e in kidnaps]).reshape(-1, 3),
            sample_t_ns=sample_t,
            start=(sc.start.x_m, sc.start.y_m, naive.kernel_wrap(sc.start.yaw_rad)),
            odom_start=pose_in_frame(
                (sc.start.x_m, sc.start.y_m, naive.kernel_wrap(sc.start.yaw_rad)),
                odometry_frame_offset(sc, sc.seed),
            ),
            people_xy=people_positions(
                PeopleTracks.from_config(sc.people),
                np.arange(schedule.n_steps + 1) * (schedule.dt_ns * 1e-9),
            ),
            people_radius=np.array([q.radius_m for q in sc.people]),
            people_reach_m=r.radius_m + sc.navigation.clearance_m,
        )
        idx_gt = inverse[: len(schedule.gt_t_ns)]
        idx_odom = inverse[len(schedule.gt_t_ns) : len(schedule.gt_t_ns) + len(schedule.odom_t_ns)]
        np.testing.assert_allclose(record.gt_pose, twin["pose"][idx_gt], atol=1e-9)
        np.testing.assert_allclose(record.odom_pose, twin["odom"][idx_odom], atol=1e-9)
        np.testing.assert_allclose(record.odom_twist, twin["twist"][idx_odom], atol=1e-9)
        counters = {
            "sim_replans": "replans",
            "sim_stall_steps": "stalls",
            "sim_goals_reached": "goals_reached",
            "sim_lost_steps": "lost",
            "sim_people_stop_steps": "people_stops",
        }
        for meta_key, twin_key in counters.items():
            assert record.metadata[meta_key] == str(twin[twin_key]), meta_key
        people_stops += twin["people_stops"]
    assert people_stops > 0  # the people did get in the way


def small(tmp_path: Path, **fields: Any) -> Any:
    args: dict[str, Any] = {"duration_s": 30.0, "start": (2.0, 4.0, 0.0), "goals": SMALL_GOALS, "seed": 7}
    args.update(fields)
    return write_scenario(tmp_path, SMALL_WORLD, **args)


def test_same_seed_same_record_other_seed_other_noise(tmp_path: Path) -> None:
    loaded = small(tmp_path)
    a, b = simulate(loaded), simulate(loaded)
    for name in (
        "gt_t_ns",
        "gt_pose",
        "odom_pose",
        "odom_twist",
        "sonar_t_ns",
        "sonar_id",
        "sonar_range_m",
        "compass_t_ns",
        "compass_heading_rad",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    assert a.metadata == b.metadata
    c = simulate(loaded, seed=8)
    assert c.seed == 8 and a.seed == 7
    assert not np.array_equal(a.sonar_range_m, c.sonar_range_m)
    assert not np.array_equal(a.compass_heading_rad, c.compass_heading_rad)


def test_progress_is_reported_a_few_dozen_times(tmp_path: Path) -> None:
    seen: list[float] = []
    simulate(small(tmp_path), progress=seen.append)
    assert 20 <= len(seen) <= 60
    assert seen == sorted(seen) and seen[-1] == 1.0 and 0.0 < seen[0] < 0.1


def test_streams_rates_and_stamps(tmp_path: Path) -> None:
    order = [0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15]
    loaded = small(
        tmp_path,
        robot={"sonar": {"firing_order": order}, "compass": {"rate_hz": 10.0}},
        rates={"ground_truth_hz": 50.0, "odom_hz": 20.0},
    )
    rec = simulate(loaded)
    assert rec.gt_t_ns[0] == EPOCH_NS and rec.gt_t_ns[-1] == EPOCH_NS + 30_000_000_000
    assert set(np.diff(rec.gt_t_ns)) == {20_000_000} and rec.gt_pose.shape == (1501, 3)
    assert set(np.diff(rec.odom_t_ns)) == {50_000_000} and rec.odom_pose.shape == (601, 3)
    assert set(np.diff(rec.sonar_t_ns)) == {40_000_000}
    np.testing.assert_array_equal(rec.sonar_id[:32], order + order)
    assert rec.sonar_id.dtype == np.int16 and rec.sonar_range_m.dtype == np.float32
    assert set(np.diff(rec.compass_t_ns)) == {100_000_000}
    offset = tuple(json.loads(rec.metadata["odom_frame_offset"]))
    assert tuple(rec.odom_pose[0]) == pose_in_frame((2.0, 4.0, 0.0), offset)
    assert tuple(rec.gt_pose[0]) == pytest.approx((2.0, 4.0, 0.0))
    assert (np.abs(rec.gt_pose[:, 2]) <= math.pi).all() and (np.abs(rec.odom_pose[:, 2]) <= math.pi).all()
    finite = rec.sonar_range_m[np.isfinite(rec.sonar_range_m)]
    assert finite.min() >= 0.1 and finite.max() <= 5.0 and 0.5 < finite.size / rec.sonar_range_m.size < 1.0
    assert rec.sonar.mounts.shape == (16, 3) and rec.sonar.beam_width_rad == pytest.approx(math.radians(30.0))
    assert float(rec.metadata["sim_distance_m"]) > 5.0
    assert sample_times_ns(1_000_000_000, 3.0).tolist() == [0, 333333333, 666666667, 1000000000]


def test_noise_free_odometry_and_compass_follow_the_truth(tmp_path: Path) -> None:
    """Noise-free odometry, put into frame map with the logged odometry frame offset, is the truth."""
    rec = simulate(small(tmp_path, noise=QUIET, rates={"ground_truth_hz": 50.0, "odom_hz": 50.0}))
    x0, y0, th0 = json.loads(rec.metadata["odom_frame_offset"])
    c, s = math.cos(th0), math.sin(th0)
    odom_in_map = np.column_stack(
        [
            x0 + c * rec.odom_pose[:, 0] - s * rec.odom_pose[:, 1],
            y0 + s * rec.odom_pose[:, 0] + c * rec.odom_pose[:, 1],
        ]
    )
    np.testing.assert_allclose(odom_in_map, rec.gt_pose[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.cos(rec.odom_pose[:, 2] + th0 - rec.gt_pose[:, 2]), 1.0, atol=1e-12)
    gt_at_compass = rec.gt_pose[np.searchsorted(rec.gt_t_ns, rec.compass_t_ns), 2]
    np.testing.assert_allclose(np.cos(rec.compass_heading_rad - gt_at_compass), 1.0, atol=1e-12)


def test_odometry_clock_offset_moves_only_the_odometry_stamps(tmp_path: Path) -> None:
    """``robot.odometry.clock_offset_s``: the same run, every /odom stamp moved by exactly the offset, so
    the odometry stamped t is the robot at t - offset; the other streams, the odometry's values and the
    bytes of a rerun are unchanged. Through the MCAP writer and reader too (the odometry of a log starts
    before its other streams), and out-of-range values are refused with the field named."""
    plain = simulate(small(tmp_path))
    lagged_sc = small(tmp_path, robot={"odometry": {"clock_offset_s": -0.15}})
    lagged = simulate(lagged_sc)
    np.testing.assert_array_equal(lagged.odom_t_ns, plain.odom_t_ns - 150_000_000)
    same = ("gt_t_ns", "gt_pose", "odom_pose", "odom_twist", "sonar_t_ns", "sonar_range_m", "compass_t_ns")
    for name in same:
        assert getattr(lagged, name).tobytes() == getattr(plain, name).tobytes(), name
    from histloc_cli.log.reader import load_simulation
    from histloc_cli.log.writer import write_simulation

    path = tmp_path / "lagged.mcap"
    write_simulation(lagged, path)
    back = load_simulation(path)
    np.testing.assert_array_equal(back.odom_t_ns, lagged.odom_t_ns)
    np.testing.assert_allclose(back.odom_pose, lagged.odom_pose, atol=1e-12)  # yaw via a quaternion
    with pytest.raises(ScenarioError, match=r"robot\.odometry\.clock_offset_s"):
        small(tmp_path, robot={"odometry": {"clock_offset_s": 2.0}})


def test_each_sonar_firing_uses_the_pose_at_its_own_time(tmp_path: Path) -> None:
    """Ground truth at 25 Hz falls on every firing (40 ms): each noise-free reading equals a cast from the
    ground-truth pose at that firing, not from the pose at the start of the ring's cycle."""
    loaded = small(tmp_path, noise=QUIET, rates={"ground_truth_hz": 25.0})
    rec = simulate(loaded)
    model = SonarModel.from_config(loaded.scenario.robot.sonar, loaded.scenario.noise.sonar)
    world, _ = prepare(rec.grid, loaded.scenario)
    pose = rec.gt_pose[np.searchsorted(rec.gt_t_ns, rec.sonar_t_ns)]
    k = pose.shape[0]
    args: dict[str, Any] = {
        "resolution_m": 0.05,
        "origin_x_m": 0.0,
        "origin_y_m": 0.0,
        "transducer": rec.sonar_id.astype(np.int64),
        "z_range": np.zeros(k),
        "u": np.ones((k, 4)),
    }
    own = fire_sonars(model, world.padded, pose=pose, **args)
    np.testing.assert_array_equal(rec.sonar_range_m, own.astype(np.float32))
    cycle_start = pose[(np.arange(k) // 16) * 16]
    stale = fire_sonars(model, world.padded, pose=cycle_start, **args)
    both = np.isfinite(own) & np.isfinite(stale)
    assert (np.abs(own[both] - stale[both]) > 0.01).mean() > 0.2


def test_kidnap_moves_the_truth_not_the_odometry(tmp_path: Path) -> None:
    loaded = small(
        tmp_path,
        rates={"ground_truth_hz": 100.0, "odom_hz": 100.0},
        events=[{"type": "kidnap", "time_s": 10.005, "to": {"x_m": 8.5, "y_m": 6.5, "yaw_deg": 180.0}}],
    )
    rec = simulate(loaded)
    assert len(rec.kidnaps) == 1
    mark = rec.kidnaps[0]
    assert mark.t_ns == EPOCH_NS + 10_010_000_000  # the next physics step boundary
    assert mark.to_pose == pytest.approx((8.5, 6.5, math.pi))
    i = int(np.searchsorted(rec.gt_t_ns, mark.t_ns))
    assert tuple(rec.gt_pose[i]) == pytest.approx((8.5, 6.5, math.pi))
    assert math.hypot(*(rec.gt_pose[i, :2] - rec.gt_pose[i - 1, :2])) > 1.0
    step = np.hypot(*np.diff(rec.odom_pose[:, :2], axis=0).T)
    assert step.max() < 0.02  # odometry never jumps (10 ms at 0.6 m/s is 6 mm, plus slip)
    assert int(rec.metadata["sim_replans"]) >= 2


def test_sensor_failures_silence_only_their_sensor(tmp_path: Path) -> None:
    loaded = small(
        tmp_path,
        events=[
            {"type": "sensor_failure", "time_s": 5.0, "duration_s": 2.0, "sensor": "sonar_03"},
            {"type": "sensor_failure", "time_s": 8.0, "duration_s": 1.0, "sensor": "compass"},
            {"type": "sensor_failure", "time_s": 20.0, "duration_s": 3.0, "sensor": "sonar"},
        ],
    )
    rec = simulate(loaded)
    t = (rec.sonar_t_ns - EPOCH_NS) / 1e9
    in5 = (t >= 5.0) & (t < 7.0)
    assert in5.any() and not (rec.sonar_id[in5] == 3).any() and (rec.sonar_id[in5] == 4).any()
    assert not ((t >= 20.0) & (t < 23.0)).any() and (t >= 23.0).any()
    tc = (rec.compass_t_ns - EPOCH_NS) / 1e9
    assert not ((tc >= 8.0) & (tc < 9.0)).any() and (tc == 9.0).any()
    full = simulate(small(tmp_path))
    np.testing.assert_array_equal(rec.gt_pose, full.gt_pose)


def test_switching_one_effect_off_changes_nothing_else(tmp_path: Path) -> None:
    base = simulate(small(tmp_path))
    no_dropout = simulate(small(tmp_path, noise={"sonar": {"dropout": {"enabled": False}}}))
    np.testing.assert_array_equal(base.gt_pose, no_dropout.gt_pose)
    np.testing.assert_array_equal(base.compass_heading_rad, no_dropout.compass_heading_rad)
    changed = base.sonar_range_m != no_dropout.sonar_range_m
    assert changed.any()
    assert np.isinf(base.sonar_range_m[changed]).all()  # only the dropped firings differ
    no_compass = simulate(small(tmp_path, noise={"compass": {"enabled": False}}))
    np.testing.assert_array_equal(base.sonar_range_m, no_compass.sonar_range_m)
    np.testing.assert_array_equal(base.odom_pose, no_compass.odom_pose)


def test_loop_over_one_goal_stops_there(tmp_path: Path) -> None:
    """A loop over a single place (or repeated goals) must not replan every step once the robot is there."""
    rec = simulate(small(tmp_path, goals=[(3.5, 2.0)], loop_goals=True, duration_s=20.0))
    assert rec.metadata["sim_goals_reached"] == "1"
    assert int(rec.metadata["sim_replans"]) == 1
    assert math.hypot(rec.gt_pose[-1, 0] - 3.5, rec.gt_pose[-1, 1] - 2.0) <= 0.3
    rec = simulate(small(tmp_path, goals=[(3.5, 2.0), (3.5, 2.1), (7.5, 6.0)], duration_s=40.0))
    assert rec.metadata["sim_goals_reached"] == "3"
