"""People the map does not have: walking positions, the ray-circle kernel, sonar readings and the robot
waiting for them, each against its plain-Python twin (``tests/naive_sim.py``) or a direct check."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import naive_sim as naive
import numpy as np
import pytest
from test_sim_engine import QUIET
from test_sim_sonar import room
from test_sim_worlds import SMALL_WORLD, write_scenario

from histloc_cli.maps import GridMap
from histloc_cli.scenario import Person, Point2D, SonarConfig, SonarNoise, Transducer
from histloc_cli.simulate import simulate
from histloc_cli.simulate.people import PeopleTracks, _cast_people, _people_block, people_positions
from histloc_cli.simulate.raycast import padded_occupancy
from histloc_cli.simulate.sonar import SonarModel, fire_sonars


def random_person(rng: np.random.Generator) -> Person:
    n = int(rng.integers(1, 6))
    path = [Point2D(x_m=float(x), y_m=float(y)) for x, y in rng.uniform(-5, 5, (n, 2))]
    if n > 2 and rng.random() < 0.3:
        path[1] = path[0]  # a zero-length leg
    return Person(
        radius_m=float(rng.uniform(0.1, 0.5)),
        speed_mps=float(rng.choice([0.0, rng.uniform(0.1, 2.0)])),
        path=path,
        loop=bool(rng.integers(0, 2)),
        start_time_s=float(rng.uniform(0, 5)),
    )


def test_people_positions_equal_walk_twin() -> None:
    """200 random people (1..5 waypoints, loops, zero-length legs, standing still) at 300 random times:
    the vectorised positions equal the leg-by-leg walk to 1e-9 m."""
    rng = np.random.default_rng(61)
    people = [random_person(rng) for _ in range(200)]
    tracks = PeopleTracks.from_config(people)
    t = np.concatenate([rng.uniform(0, 120, 300), [0.0, 1e-9, 5.0]])
    got = people_positions(tracks, t)
    assert got.shape == (t.size, 200, 2)
    for p, person in enumerate(people):
        path = [(w.x_m, w.y_m) for w in person.path]
        want = [
            naive.person_position_walk(path, person.speed_mps, person.loop, person.start_time_s, float(ti))
            for ti in t
        ]
        np.testing.assert_allclose(got[:, p, :], np.array(want), atol=1e-9, err_msg=f"person {p}")
    # at t = 0 everybody is at the first waypoint; a walker moves at its speed
    np.testing.assert_array_equal(got[-3, :, :], np.array([[q.path[0].x_m, q.path[0].y_m] for q in people]))
    line = [Point2D(x_m=0, y_m=0), Point2D(x_m=10, y_m=0)]
    walker = PeopleTracks.from_config([Person(speed_mps=0.8, path=line)])
    np.testing.assert_allclose(people_positions(walker, np.array([2.5]))[0, 0], (2.0, 0.0))
    assert people_positions(PeopleTracks.from_config([]), t).shape == (t.size, 0, 2)


def test_cast_people_kernel_equals_twins() -> None:
    """20 000 random rays against 0..6 random circles: the kernel equals the same-algorithm twin exactly
    and the geometric twin (projection onto the ray) to 1e-9 in range and cosine of incidence."""
    rng = np.random.default_rng(62)
    hits = 0
    for _ in range(20000):
        p = int(rng.integers(0, 7))
        xy = rng.uniform(-3, 3, (p, 2))
        radius = rng.uniform(0.05, 0.8, p)
        x, y = (float(v) for v in rng.uniform(-3, 3, 2))
        angle = float(rng.uniform(-math.pi, math.pi))
        dx, dy = math.cos(angle), math.sin(angle)
        max_range = float(rng.uniform(0.5, 6.0))
        got = _cast_people(xy, radius, x, y, dx, dy, max_range)
        assert got == naive.cast_people_same(xy, radius, x, y, dx, dy, max_range)
        want_r, want_cos = naive.ray_circle_geometric(xy, radius, x, y, angle, max_range)
        if math.isinf(want_r):
            assert math.isinf(got[0])
            continue
        hits += 1
        assert got[0] == pytest.approx(want_r, abs=1e-9) and got[1] == pytest.approx(want_cos, abs=1e-9)
        assert math.hypot(got[2], got[3]) == pytest.approx(1.0, abs=1e-12)  # a unit normal
        assert got[0] <= max_range
    assert hits > 2000


def test_sonar_with_people_equals_plain_python_twin() -> None:
    """300 random maps with random settings and 0..4 people near each of 6 firings: the sonar kernel's
    readings equal the twin's exactly (people hits, specular rule on circles, multipath off a tangent); and
    the people do change a good share of the readings."""
    rng = np.random.default_rng(63)
    changed = 0
    total = 0
    for _ in range(300):
        h, w = (int(v) for v in rng.integers(10, 50, 2))
        occ = np.where(rng.random((h, w)) < rng.uniform(0.0, 0.1), 100, 0).astype(np.int8)
        grid = GridMap(
            occ, float(rng.uniform(0.03, 0.15)), float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2))
        )
        n_tr = int(rng.integers(1, 17))
        sonar = SonarConfig(
            transducers=[
                Transducer(
                    x_m=float(rng.uniform(-0.3, 0.3)),
                    y_m=float(rng.uniform(-0.3, 0.3)),
                    yaw_deg=float(rng.uniform(-180, 180)),
                )
                for _ in range(n_tr)
            ],
            beam_width_deg=float(rng.uniform(1, 60)),
            rays_per_beam=int(rng.integers(1, 10)),
            range_min_m=float(rng.uniform(0, 0.2)),
            range_max_m=float(rng.uniform(0.5, 4.0)),
        )
        noise = SonarNoise.model_validate(
            {
                "range": {"enabled": bool(rng.random() < 0.5), "sigma_m": float(rng.uniform(0, 0.05))},
                "specular": {
                    "enabled": bool(rng.random() < 0.8),
                    "critical_angle_deg": float(rng.uniform(10, 90)),
                    "multipath_probability": float(rng.uniform(0, 1)),
                },
                "dropout": {"enabled": bool(rng.random() < 0.5), "probability": float(rng.uniform(0, 0.2))},
                "crosstalk": {"enabled": bool(rng.random() < 0.5), "probability": float(rng.uniform(0, 0.3))},
            }
        )
        model = SonarModel.from_config(sonar, noise)
        k = 6
        n_people = int(rng.integers(0, 5))
        pose = np.column_stack(
            [
                grid.origin_x_m + rng.uniform(0, 1, k) * grid.size_m[0],
                grid.origin_y_m + rng.uniform(0, 1, k) * grid.size_m[1],
                rng.uniform(-4, 4, k),
            ]
        )
        # people within 2 m of each firing's robot (some right on it)
        people_xy = pose[:, None, :2] + rng.uniform(-2, 2, (k, n_people, 2))
        radius = rng.uniform(0.1, 0.5, n_people)
        ids = rng.integers(0, n_tr, k)
        z = rng.standard_normal(k)
        u = rng.random((k, 4))
        padded = padded_occupancy(grid)
        args: dict[str, Any] = {
            "resolution_m": grid.resolution_m,
            "origin_x_m": grid.origin_x_m,
            "origin_y_m": grid.origin_y_m,
            "pose": pose,
            "transducer": ids,
            "z_range": z,
            "u": u,
            "parallel": False,
        }
        got = fire_sonars(model, padded, people_xy=people_xy, people_radius_m=radius, **args)
        without = fire_sonars(model, padded, **args)
        for j in range(k):
            want = naive.sonar_reading_same(
                padded,
                grid.resolution_m,
                grid.origin_x_m,
                grid.origin_y_m,
                tuple(pose[j]),
                int(ids[j]),
                model.mounts,
                model.ray_offsets_rad,
                range_min_m=model.range_min_m,
                range_max_m=model.range_max_m,
                specular=model.specular_enabled,
                cos_critical=model.cos_critical,
                p_multipath=model.multipath_probability,
                sigma_m=model.sigma_m,
                sigma_fraction=model.sigma_fraction,
                p_dropout=model.dropout_probability,
                p_crosstalk=model.crosstalk_probability,
                z=float(z[j]),
                u=u[j],
                people_xy=people_xy[j],
                people_radius=radius,
            )
            assert got[j] == want or (math.isinf(got[j]) and math.isinf(want)), (got[j], want)
        both = np.isfinite(got) | np.isfinite(without)
        changed += int((got[both] != without[both]).sum())
        total += k
    assert changed > 0.05 * total
    np.testing.assert_array_equal(
        fire_sonars(model, padded, people_xy=people_xy, people_radius_m=radius, **args),
        fire_sonars(model, padded, people_xy=people_xy, people_radius_m=radius, **{**args, "parallel": True}),
    )


def test_noise_free_sonar_reads_the_distance_to_a_person() -> None:
    """One ray straight at a person 2 m ahead in an empty 6 x 4 m room reads 2 m - radius; the person
    behind the robot is not seen; past the critical angle a grazing hit is lost."""
    grid = room()
    sonar = SonarConfig(transducers=[Transducer(x_m=0.0, y_m=0.0, yaw_deg=0.0)], rays_per_beam=1)
    quiet = SonarNoise.model_validate({k: {"enabled": False} for k in ("range", "dropout", "crosstalk")})
    model = SonarModel.from_config(sonar, quiet)
    pose = np.array([[1.0, 2.0, 0.0], [1.0, 2.0, math.pi], [1.0, 2.0, 0.0]])
    people = np.array([[[3.0, 2.0]], [[3.0, 2.0]], [[3.0, 2.29]]])  # last: offset so the hit grazes
    out = fire_sonars(
        model,
        padded_occupancy(grid),
        resolution_m=grid.resolution_m,
        origin_x_m=0.0,
        origin_y_m=0.0,
        pose=pose,
        transducer=np.zeros(3, dtype=np.int64),
        z_range=np.zeros(3),
        u=np.ones((3, 4)),
        people_xy=people,
        people_radius_m=np.array([0.3]),
    )
    assert out[0] == pytest.approx(1.7, abs=1e-12)
    assert out[1] == pytest.approx(0.9, abs=1e-9)  # the west wall (x = 0.1) behind it, not the person
    assert math.isinf(out[2])  # incidence asin(0.29 / 0.3) = 75 deg > 65 deg: specular, no echo


def corridor_case(tmp_path: Path, person: dict[str, Any], **fields: Any) -> Any:
    """The small world, robot driving east along y = 4 through the door at x = 5."""
    args: dict[str, Any] = {
        "duration_s": 25.0,
        "start": (1.5, 4.0, 0.0),
        "goals": [(8.5, 4.0)],
        "seed": 3,
        "people": [person],
        "noise": QUIET,
        "rates": {"ground_truth_hz": 100.0},
    }
    args.update(fields)
    return write_scenario(tmp_path, SMALL_WORLD, **args)


def test_robot_waits_for_a_person_in_its_way_and_never_walks_into_one(tmp_path: Path) -> None:
    """A person standing in the door until t = 12 s and then walking off north: the robot stops short of
    them (never closer than reach + radius while it moves), waits, and drives on to its goal afterwards.
    The same person standing for good: the goal is never reached."""
    person = {
        "radius_m": 0.3,
        "speed_mps": 1.0,
        "path": [{"x_m": 5.0, "y_m": 4.0}, {"x_m": 7.5, "y_m": 6.5}],
        "loop": False,
        "start_time_s": 12.0,
    }
    rec = simulate(corridor_case(tmp_path, person))
    assert int(rec.metadata["sim_people_stop_steps"]) > 100
    assert rec.metadata["sim_goals_reached"] == "1"
    tracks = PeopleTracks.from_config([Person.model_validate(person)])
    where = people_positions(tracks, (rec.gt_t_ns - rec.gt_t_ns[0]) * 1e-9)[:, 0, :]
    gap = np.hypot(*(rec.gt_pose[:, :2] - where).T)
    reach = 0.25 + 0.1 + 0.3
    moving = np.hypot(*np.diff(rec.gt_pose[:, :2], axis=0).T) > 0
    closer = np.diff(gap) < 0
    assert not (moving & closer & (gap[1:] < reach - 1e-9)).any()
    assert gap[rec.gt_t_ns - rec.gt_t_ns[0] < 12e9].min() >= reach - 0.01
    stands = simulate(corridor_case(tmp_path, {**person, "path": person["path"][:1]}))
    assert stands.metadata["sim_goals_reached"] == "0"
    assert int(stands.metadata["sim_people_stop_steps"]) > int(rec.metadata["sim_people_stop_steps"])
    alone = simulate(corridor_case(tmp_path, person, people=[]))
    assert alone.metadata["sim_people_stop_steps"] == "0"


def test_people_are_seen_by_the_simulated_sonar(tmp_path: Path) -> None:
    """The robot waiting in front of the person: its front sonars read the person, the same firings in a
    run without the person read farther."""
    person = {"radius_m": 0.3, "path": [{"x_m": 5.0, "y_m": 4.0}]}
    rec = simulate(corridor_case(tmp_path, person, duration_s=15.0))
    alone = simulate(corridor_case(tmp_path, person, people=[], duration_s=15.0))
    front = (rec.sonar_id == 3) | (rec.sonar_id == 4)
    late = (rec.sonar_t_ns - rec.sonar_t_ns[0]) > 10e9
    sel = front & late
    assert sel.sum() > 5
    # the robot stands about reach away from the person's centre: readings about reach - radius - mount
    assert np.nanmax(np.where(np.isfinite(rec.sonar_range_m[sel]), rec.sonar_range_m[sel], np.nan)) < 0.6
    assert (alone.sonar_range_m[sel] > rec.sonar_range_m[sel] + 0.5).mean() > 0.8


def test_people_block_kernel_equals_twin() -> None:
    rng = np.random.default_rng(64)
    blocked = 0
    for _ in range(5000):
        p = int(rng.integers(0, 4))
        xy = rng.uniform(-1, 1, (p, 2))
        radius = rng.uniform(0.1, 0.4, p)
        x, y, nx, ny = (float(v) for v in rng.uniform(-1, 1, 4))
        got = _people_block(xy, radius, 0.35, x, y, nx, ny)
        assert got == naive.people_block_loop(xy, radius, 0.35, x, y, nx, ny)
        blocked += got
    assert 200 < blocked < 4800
