"""The simulation: a scenario in, a :class:`~histloc_cli.log.records.SimulationRecord` out.

Stages, all randomness drawn first from one ``numpy.random.Generator(PCG64(seed))`` in a fixed order
(odometry slip ``(N, 2)``, sonar range noise ``(K,)``, sonar uniforms ``(K, 4)``, compass ``(C, 2)``; no
compass: ``C = 0``), so the same scenario and seed give the same record, and switching an effect off
changes nothing else. A random odometry frame offset comes from a generator of its own
(:func:`odometry_frame_offset`), so it leaves those draws as they are:

0. *world*: the map with the scenario's ``world_changes`` applied (:mod:`~histloc_cli.simulate.changes`)
   is what the sonar, the collisions and the navigation use; the record keeps the original map (``/map``);
1. *check* the scenario against the world: start, goals and kidnap targets must be places the robot's body
   fits, with the navigation's clearance, and reachable from the start; no box may cover them, and every
   person's path must lie inside the map, clear of walls, with nobody standing on the start
   (:func:`check_scenario`);
2. *drive* (:func:`_drive`, numba): physics steps of ``1 / rates.physics_hz``; each step applies the
   kidnaps due; every control period (:data:`~histloc_cli.simulate.motion.CONTROL_PERIOD_S`) and after a
   kidnap or a new goal the driver (re)plans if needed, takes a carrot from the navigation function and
   steers; then the step limits the velocity, refuses moves into walls, integrates the true pose and the
   odometry, and writes every requested sample time inside the step (ground truth, odometry, sonar
   firings, compass readings; one merged, sorted schedule) with the exact pose at that time. Moves toward
   a person in the way are refused too (:mod:`~histloc_cli.simulate.people`). The odometry is integrated
   in frame ``odom``, starting at the start pose seen from that frame. It runs in chunks so ``progress``
   can be reported;
3. *sonar* (:mod:`~histloc_cli.simulate.sonar`): every firing from the true pose at its own time, with the
   people where they are then;
4. *compass* (:mod:`~histloc_cli.simulate.compass`);
5. *events*: messages of failed sensors are dropped; kidnaps are listed in the record.

Times: step ``i`` starts at ``i * dt_ns``; a sample stamped exactly at a step's start (or at a kidnap)
sees the state after that step's kidnaps. Stamps in the record are ``EPOCH_NS + t``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from histloc_cli.errors import ScenarioError
from histloc_cli.jit import njit
from histloc_cli.log.records import EPOCH_NS, KidnapMark, SimulationRecord, SonarSetup
from histloc_cli.maps import GridMap, load_map
from histloc_cli.scenario import (
    ODOM_FRAME_RANDOM_XY_M,
    BoxChange,
    CompassBiasEvent,
    KidnapEvent,
    LoadedScenario,
    Pose2D,
    Scenario,
    SensorFailureEvent,
)
from histloc_cli.simulate.changes import apply_world_changes, change_cells
from histloc_cli.simulate.compass import CompassModel, compass_headings
from histloc_cli.simulate.motion import (
    CONTROL_PERIOD_S,
    HEADING_GAIN_PER_S,
    _advance_pose,
    _limit_velocity,
    _steer,
    _wrap_angle,
)
from histloc_cli.simulate.navigation import (
    STATUS_LOST,
    NavigationGrid,
    _carrot,
    _navigation_function,
    build_navigation_grid,
)
from histloc_cli.simulate.odometry import WheelModel, _odometry_increment
from histloc_cli.simulate.people import PeopleTracks, _people_block, people_positions
from histloc_cli.simulate.raycast import cast_rays
from histloc_cli.simulate.sonar import N_UNIFORMS, SonarModel, fire_sonars
from histloc_cli.simulate.world import World, _body_overlaps, body_overlaps, build_world

# Replanning settles every cell with N <= N(robot) + margin; margin in cost units (cells of free path).
# Measured on the office test run (300 s, 9 goals, 4 seeds): margins from 2 to 50 all kept the robot inside
# the settled region (no "lost" replan); the run took 35 ms at 2, 36 ms at 10, 39 ms at 50, 55 ms for a full
# Dijkstra per replan. 10 (1 m of path at 0.1 m cells) is the safety margin.
REPLAN_MARGIN_CELLS = 10.0
PROGRESS_CHUNKS = 24  # the drive loop reports progress this many times
#: ``spawn_key`` of the seed sequence (from the run's seed) that draws a random odometry frame offset: a
#: stream of its own, apart from the one generator of slip, sonar and compass draws.
ODOM_FRAME_SPAWN_KEY = 1

# drive state: float slots
_X, _Y, _TH, _V, _W, _OX, _OY, _OTH, _OV, _OW, _DIST, _V_CMD, _W_CMD = range(13)
_N_FLOAT_STATE = 13
# drive state: integer slots
(
    _GOAL,
    _SAMPLE,
    _KIDNAP,
    _NAV_VALID,
    _STALLS,
    _REPLANS,
    _GOALS_REACHED,
    _LOST_STEPS,
    _N_TOUCHED,
    _PEOPLE_STOPS,
) = range(10)
_N_INT_STATE = 10


@njit
def _replan(
    nav_cost: np.ndarray,
    nav_width: int,
    nav_resolution_m: float,
    nav_origin_x_m: float,
    nav_origin_y_m: float,
    max_move_cost: float,
    margin: float,
    goal_x_m: float,
    goal_y_m: float,
    x_m: float,
    y_m: float,
    nav: np.ndarray,
    nav_state: np.ndarray,
    touched: np.ndarray,
    n_touched: int,
) -> int:
    """Navigation function toward the goal, settled up to ``N(robot) + margin``, in the persistent buffers
    of :func:`histloc_cli.simulate.navigation._navigation_function`; returns the new ``n_touched``."""
    nav_height = nav_cost.shape[0] // nav_width
    gr = int(math.floor((goal_y_m - nav_origin_y_m) / nav_resolution_m))
    gc = int(math.floor((goal_x_m - nav_origin_x_m) / nav_resolution_m))
    sr = int(math.floor((y_m - nav_origin_y_m) / nav_resolution_m))
    sc = int(math.floor((x_m - nav_origin_x_m) / nav_resolution_m))
    stop = sr * nav_width + sc if (0 <= sr < nav_height and 0 <= sc < nav_width) else -1
    _, n_touched = _navigation_function(
        nav_cost,
        nav_width,
        gr * nav_width + gc,
        stop,
        margin,
        max_move_cost,
        nav,
        nav_state,
        touched,
        n_touched,
    )
    return n_touched


@njit
def _drive(
    step_begin: int,
    step_end: int,
    n_steps: int,
    dt_ns: int,
    max_speed_mps: float,
    max_turn_rps: float,
    max_accel_mps2: float,
    max_turn_accel_rps2: float,
    heading_gain_per_s: float,
    control_steps: int,
    radius_m: float,
    occupied: np.ndarray,
    clearance_m: np.ndarray,
    map_resolution_m: float,
    map_origin_x_m: float,
    map_origin_y_m: float,
    nav_cost: np.ndarray,
    nav_width: int,
    nav_resolution_m: float,
    nav_origin_x_m: float,
    nav_origin_y_m: float,
    max_move_cost: float,
    replan_margin: float,
    lookahead_cells: int,
    goal_tolerance_m: float,
    goals: np.ndarray,
    loop_goals: bool,
    track_actual_m: float,
    radius_right_actual_m: float,
    radius_left_actual_m: float,
    track_calibrated_m: float,
    radius_right_calibrated_m: float,
    radius_left_calibrated_m: float,
    slip_sigma_per_sqrt_m: float,
    slip_sigma_rad_per_sqrt_rad: float,
    slip_z: np.ndarray,
    kidnap_step: np.ndarray,
    kidnap_pose: np.ndarray,
    sample_t_ns: np.ndarray,
    out_pose: np.ndarray,
    out_odom_pose: np.ndarray,
    out_odom_twist: np.ndarray,
    out_speed_mps: np.ndarray,
    state: np.ndarray,
    istate: np.ndarray,
    nav: np.ndarray,
    nav_state: np.ndarray,
    nav_touched: np.ndarray,
    people_xy: np.ndarray,
    people_radius_m: np.ndarray,
    people_reach_m: float,
) -> None:
    """Physics steps ``step_begin .. step_end - 1`` of ``n_steps`` (module docstring, stage 2).

    Arrays: ``occupied`` uint8 (H, W) and ``clearance_m`` float64 (H, W) of the map; ``nav_cost`` float64
    (Hn * Wn,) of the navigation grid; ``goals`` float64 (G, 2) [m]; ``slip_z`` float64 (n_steps, 2);
    ``kidnap_step`` int64 (J,) sorted, ``kidnap_pose`` float64 (J, 3); ``sample_t_ns`` int64 (S,) sorted,
    relative to t = 0; outputs per sample: ``out_pose`` (S, 3) frame map, ``out_odom_pose`` (S, 3) frame
    odom, ``out_odom_twist`` (S, 2) [m/s, rad/s], ``out_speed_mps`` (S,); ``state`` float64 (13,),
    ``istate`` int64 (10,) and the navigation buffers ``nav`` float64, ``nav_state`` uint8 and
    ``nav_touched`` int64 (Hn * Wn,) carry the drive from one chunk to the next. ``people_xy`` float64
    (n_steps + 1, P, 2): the people's centres at each step boundary; a step that would bring the robot
    closer than ``people_reach_m + people_radius_m[p]`` to person ``p`` (at the step's end) keeps only its
    turn (:func:`histloc_cli.simulate.people._people_block`).
    When ``step_end == n_steps`` the samples stamped at the end of the last step are written too.
    """
    dt_s = dt_ns * 1e-9
    n_goals = goals.shape[0]
    n_samples = sample_t_ns.shape[0]
    x = state[_X]
    y = state[_Y]
    th = state[_TH]
    v = state[_V]
    w = state[_W]
    ox = state[_OX]
    oy = state[_OY]
    oth = state[_OTH]
    ov = state[_OV]
    ow = state[_OW]
    dist = state[_DIST]
    v_cmd = state[_V_CMD]
    w_cmd = state[_W_CMD]
    goal = istate[_GOAL]
    s = istate[_SAMPLE]
    kid = istate[_KIDNAP]
    nav_valid = istate[_NAV_VALID]
    for i in range(step_begin, step_end + (1 if step_end == n_steps else 0)):
        t_ns = i * dt_ns
        while kid < kidnap_step.shape[0] and kidnap_step[kid] <= i:
            x = kidnap_pose[kid, 0]
            y = kidnap_pose[kid, 1]
            th = kidnap_pose[kid, 2]
            v = 0.0
            w = 0.0
            nav_valid = 0
            kid += 1
        if i == n_steps:
            # the end of the run: samples stamped here see the final state
            while s < n_samples:
                tau = (sample_t_ns[s] - t_ns) * 1e-9
                px, py, pth = _advance_pose(x, y, th, v, w, tau)
                qx, qy, qth = _advance_pose(ox, oy, oth, ov, ow, tau)
                out_pose[s, 0] = px
                out_pose[s, 1] = py
                out_pose[s, 2] = pth
                out_odom_pose[s, 0] = qx
                out_odom_pose[s, 1] = qy
                out_odom_pose[s, 2] = qth
                out_odom_twist[s, 0] = ov
                out_odom_twist[s, 1] = ow
                out_speed_mps[s] = v
                s += 1
            break
        # --- command (every control_steps steps, and at once after a kidnap or a new goal)
        if not nav_valid or i % control_steps == 0:
            v_cmd = 0.0
            w_cmd = 0.0
            if goal >= 0:
                gx = goals[goal, 0]
                gy = goals[goal, 1]
                if not nav_valid:
                    istate[_N_TOUCHED] = _replan(
                        nav_cost,
                        nav_width,
                        nav_resolution_m,
                        nav_origin_x_m,
                        nav_origin_y_m,
                        max_move_cost,
                        replan_margin,
                        gx,
                        gy,
                        x,
                        y,
                        nav,
                        nav_state,
                        nav_touched,
                        istate[_N_TOUCHED],
                    )
                    nav_valid = 1
                    istate[_REPLANS] += 1
                cx, cy, status = _carrot(
                    nav,
                    nav_cost,
                    nav_width,
                    nav_resolution_m,
                    nav_origin_x_m,
                    nav_origin_y_m,
                    x,
                    y,
                    gx,
                    gy,
                    lookahead_cells,
                )
                if status == STATUS_LOST:
                    istate[_N_TOUCHED] = _replan(
                        nav_cost,
                        nav_width,
                        nav_resolution_m,
                        nav_origin_x_m,
                        nav_origin_y_m,
                        max_move_cost,
                        replan_margin,
                        gx,
                        gy,
                        x,
                        y,
                        nav,
                        nav_state,
                        nav_touched,
                        istate[_N_TOUCHED],
                    )
                    istate[_REPLANS] += 1
                    cx, cy, status = _carrot(
                        nav,
                        nav_cost,
                        nav_width,
                        nav_resolution_m,
                        nav_origin_x_m,
                        nav_origin_y_m,
                        x,
                        y,
                        gx,
                        gy,
                        lookahead_cells,
                    )
                if status == STATUS_LOST:
                    istate[_LOST_STEPS] += 1
                else:
                    final = math.inf
                    if not loop_goals and goal == n_goals - 1:
                        final = math.hypot(gx - x, gy - y) - 0.5 * goal_tolerance_m
                    v_cmd, w_cmd = _steer(
                        x, y, th, cx, cy, final, max_speed_mps, max_accel_mps2, heading_gain_per_s
                    )
        v, w = _limit_velocity(
            v_cmd, w_cmd, v, w, dt_s, max_speed_mps, max_turn_rps, max_accel_mps2, max_turn_accel_rps2
        )
        # --- physics: no move into a wall
        nx, ny, nth = _advance_pose(x, y, th, v, w, dt_s)
        if v != 0.0 and _body_overlaps(
            occupied, clearance_m, map_resolution_m, map_origin_x_m, map_origin_y_m, nx, ny, radius_m
        ):
            v = 0.0
            istate[_STALLS] += 1
            nx, ny, nth = _advance_pose(x, y, th, 0.0, w, dt_s)
        # --- no move towards a person in the way (people the navigation does not know)
        if (
            v != 0.0
            and people_xy.shape[1] > 0
            and _people_block(people_xy[i + 1], people_radius_m, people_reach_m, x, y, nx, ny)
        ):
            v = 0.0
            istate[_PEOPLE_STOPS] += 1
            nx, ny, nth = _advance_pose(x, y, th, 0.0, w, dt_s)
        # --- odometry of this step
        ds, dth = _odometry_increment(
            v,
            w,
            dt_s,
            track_actual_m,
            radius_right_actual_m,
            radius_left_actual_m,
            track_calibrated_m,
            radius_right_calibrated_m,
            radius_left_calibrated_m,
            slip_sigma_per_sqrt_m,
            slip_sigma_rad_per_sqrt_rad,
            slip_z[i, 0],
            slip_z[i, 1],
        )
        ov = ds / dt_s
        ow = dth / dt_s
        # --- samples inside [t, t + dt)
        while s < n_samples and sample_t_ns[s] < t_ns + dt_ns:
            tau = (sample_t_ns[s] - t_ns) * 1e-9
            px, py, pth = _advance_pose(x, y, th, v, w, tau)
            qx, qy, qth = _advance_pose(ox, oy, oth, ov, ow, tau)
            out_pose[s, 0] = px
            out_pose[s, 1] = py
            out_pose[s, 2] = pth
            out_odom_pose[s, 0] = qx
            out_odom_pose[s, 1] = qy
            out_odom_pose[s, 2] = qth
            out_odom_twist[s, 0] = ov
            out_odom_twist[s, 1] = ow
            out_speed_mps[s] = v
            s += 1
        # --- advance
        x = nx
        y = ny
        th = nth
        ox, oy, oth = _advance_pose(ox, oy, oth, ov, ow, dt_s)
        dist += abs(v) * dt_s
        # goals reached: move on; goals already within reach of here count as reached at once, and if every
        # goal is (a loop over one place) the robot has nothing left to do
        passed = 0
        while goal >= 0 and math.hypot(goals[goal, 0] - x, goals[goal, 1] - y) <= goal_tolerance_m:
            istate[_GOALS_REACHED] += 1
            nav_valid = 0
            passed += 1
            if goal + 1 < n_goals:
                goal += 1
            elif loop_goals:
                goal = 0
            else:
                goal = -1
            if passed >= n_goals:
                goal = -1
    state[_X] = x
    state[_Y] = y
    state[_TH] = th
    state[_V] = v
    state[_W] = w
    state[_OX] = ox
    state[_OY] = oy
    state[_OTH] = oth
    state[_OV] = ov
    state[_OW] = ow
    state[_DIST] = dist
    state[_V_CMD] = v_cmd
    state[_W_CMD] = w_cmd
    istate[_GOAL] = goal
    istate[_SAMPLE] = s
    istate[_KIDNAP] = kid
    istate[_NAV_VALID] = nav_valid


# ------------------------------------------------------------------------------------------ the Python side


@dataclass(frozen=True)
class Schedule:
    """When things happen, in ns relative to t = 0 (int64 arrays)."""

    dt_ns: int  # physics step
    n_steps: int
    gt_t_ns: np.ndarray
    odom_t_ns: np.ndarray
    firing_t_ns: np.ndarray
    firing_transducer: np.ndarray  # int64 (K,)
    compass_t_ns: np.ndarray


def sample_times_ns(duration_ns: int, rate_hz: float) -> np.ndarray:
    """int64: ``round(j * 1e9 / rate_hz)`` for j = 0, 1, ... up to ``duration_ns`` inclusive."""
    n = int(math.floor(duration_ns * 1e-9 * rate_hz + 1e-9)) + 1
    t = np.round(np.arange(n, dtype=np.float64) * (1e9 / rate_hz)).astype(np.int64)
    return t[t <= duration_ns]


def make_schedule(scenario: Scenario) -> Schedule:
    duration_ns = int(round(scenario.duration_s * 1e9))
    dt_ns = max(1, int(round(1e9 / scenario.rates.physics_hz)))
    n_steps = max(1, -(-duration_ns // dt_ns))
    sonar = scenario.robot.sonar
    order = np.array(
        sonar.firing_order if sonar.firing_order is not None else range(len(sonar.transducers)),
        dtype=np.int64,
    )
    firing_t = sample_times_ns(duration_ns, 1.0 / sonar.firing_period_s)
    return Schedule(
        dt_ns=dt_ns,
        n_steps=int(n_steps),
        gt_t_ns=sample_times_ns(duration_ns, scenario.rates.ground_truth_hz),
        odom_t_ns=sample_times_ns(duration_ns, scenario.rates.odom_hz),
        firing_t_ns=firing_t,
        firing_transducer=order[np.arange(firing_t.shape[0]) % order.shape[0]],
        compass_t_ns=(
            sample_times_ns(duration_ns, scenario.robot.compass.rate_hz)
            if scenario.robot.compass is not None
            else np.zeros(0, dtype=np.int64)
        ),
    )


_PREPARED: dict[tuple[object, ...], tuple[World, NavigationGrid]] = {}
_MAPS: dict[tuple[str, int, int], GridMap] = {}


def load_map_cached(path: Path) -> GridMap:
    """:func:`histloc_cli.maps.load_map`, remembered per file (path, size, modification time) so batch runs of
    one scenario over many seeds parse the map once per process (a 90 x 110 m text world takes 0.3 s)."""
    if not path.is_file():
        return load_map(path)  # raises the MapError naming the file
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    grid = _MAPS.get(key)
    if grid is None:
        grid = load_map(path)
        if len(_MAPS) >= 4:
            _MAPS.pop(next(iter(_MAPS)))
        _MAPS[key] = grid
    return replace(grid, occupancy=grid.occupancy.copy())  # each record owns its map


def prepare(grid: GridMap, scenario: Scenario) -> tuple[World, NavigationGrid]:
    """The world and navigation grid for ``grid`` (cached per map and navigation settings, so batch runs over
    many seeds build them once per process)."""
    nav = scenario.navigation
    key = (
        grid.digest(),
        scenario.robot.radius_m,
        nav.resolution_m,
        nav.clearance_m,
        nav.obstacle_cost_distance_m,
        nav.obstacle_cost_weight,
    )
    hit = _PREPARED.get(key)
    if hit is None:
        world = build_world(grid)
        nav_grid = build_navigation_grid(
            grid,
            resolution_m=nav.resolution_m,
            robot_radius_m=scenario.robot.radius_m,
            clearance_m=nav.clearance_m,
            obstacle_cost_distance_m=nav.obstacle_cost_distance_m,
            obstacle_cost_weight=nav.obstacle_cost_weight,
        )
        if len(_PREPARED) >= 4:
            _PREPARED.pop(next(iter(_PREPARED)))
        hit = _PREPARED[key] = (world, nav_grid)
    return hit


def prepare_world(grid: GridMap, scenario: Scenario) -> tuple[World, NavigationGrid]:
    """:func:`prepare` for the simulated world: ``grid`` (the map, ``/map``) with the scenario's
    ``world_changes`` applied (:func:`histloc_cli.simulate.changes.apply_world_changes`). What
    :func:`simulate` and ``histloc validate`` check the scenario against."""
    return prepare(apply_world_changes(grid, scenario.world_changes), scenario)


def _place_problem(
    world: World, nav_grid: NavigationGrid, x_m: float, y_m: float, radius_m: float
) -> str | None:
    """Why the robot cannot stand at (x, y), as the end of a sentence; None if it can."""
    g = world.grid
    x0, y0 = g.origin_x_m, g.origin_y_m
    x1, y1 = x0 + g.width * g.resolution_m, y0 + g.height * g.resolution_m
    if not (x0 <= x_m < x1 and y0 <= y_m < y1):
        return f"lies outside the map, which spans x {x0:g}..{x1:g} m and y {y0:g}..{y1:g} m"
    if body_overlaps(world, x_m, y_m, radius_m):
        return f"puts the robot body (radius {radius_m:g} m) inside a wall or off the map"
    if not nav_grid.allowed(x_m, y_m):
        return (
            "is closer than robot.radius_m + navigation.clearance_m = "
            f"{nav_grid.min_clearance_m:g} m to a wall, "
            "where the navigation may not drive"
        )
    return None


def check_scenario(loaded: LoadedScenario, world: World, nav_grid: NavigationGrid) -> None:
    """Raise :class:`ScenarioError` (naming ``start``, ``goals[i]``, ``events[i]...``, ``world_changes[i]``
    or ``people[i].path[j]``) unless the start, every goal and every kidnap target are free places reachable
    from the start in the changed world and no box covers them, events lie in the run (and a failing
    compass exists), and the people walk inside the map, clear of walls, none on the robot at t = 0.
    ``world``/``nav_grid``: built from the map with ``world_changes`` applied."""
    sc = loaded.scenario
    radius = sc.robot.radius_m

    def fail(field: str, message: str) -> ScenarioError:
        line, column = _position(loaded.text, field)
        return ScenarioError(message, file=loaded.path, field=field, line=line, column=column)

    where = f"({sc.start.x_m:g}, {sc.start.y_m:g})"
    targets: list[tuple[str, str, float, float]] = [
        (f"goals[{i}]", "goal", g.x_m, g.y_m) for i, g in enumerate(sc.goals)
    ]
    targets += [
        (f"events[{i}].to", "kidnap target", ev.to.x_m, ev.to.y_m)
        for i, ev in enumerate(sc.events)
        if isinstance(ev, KidnapEvent)
    ]
    _check_world_changes(sc, world, [("start", "start", sc.start.x_m, sc.start.y_m), *targets], fail)
    problem = _place_problem(world, nav_grid, sc.start.x_m, sc.start.y_m, radius)
    if problem is not None:
        raise fail("start", f"the start {where} {problem}")
    _check_people(sc, world, fail)
    start_cell = nav_grid.cell_of(sc.start.x_m, sc.start.y_m)
    start_component = nav_grid.components[start_cell]
    for i, ev in enumerate(sc.events):
        if ev.time_s > sc.duration_s:
            raise fail(
                f"events[{i}].time_s",
                f"the event at {ev.time_s:g} s lies after the end of the run "
                f"(duration_s = {sc.duration_s:g})",
            )
        if isinstance(ev, SensorFailureEvent) and ev.sensor == "compass" and sc.robot.compass is None:
            raise fail(f"events[{i}].sensor", "the robot has no compass (robot.compass is null) to fail")
        if isinstance(ev, CompassBiasEvent) and sc.robot.compass is None:
            raise fail(f"events[{i}].type", "the robot has no compass (robot.compass is null) to bias")
        if isinstance(ev, SensorFailureEvent) and ev.sensor.startswith("sonar_"):
            n = len(sc.robot.sonar.transducers)
            if int(ev.sensor[6:]) >= n:
                raise fail(
                    f"events[{i}].sensor",
                    f"there is no {ev.sensor}: the ring has transducers sonar_00..sonar_{n - 1:02d}",
                )
    for field, what, x, y in targets:
        problem = _place_problem(world, nav_grid, x, y, radius)
        if problem is not None:
            raise fail(field, f"the {what} ({x:g}, {y:g}) {problem}")
        if nav_grid.components[nav_grid.cell_of(x, y)] != start_component:
            raise fail(
                field,
                f"the {what} ({x:g}, {y:g}) cannot be reached from the start {where}: no path keeps "
                f"{nav_grid.min_clearance_m:g} m (robot.radius_m + navigation.clearance_m) from walls",
            )


def _disc_meets_cells(
    grid: GridMap, rows: np.ndarray, cols: np.ndarray, x_m: float, y_m: float, radius_m: float
) -> bool:
    """True if a disc of ``radius_m`` at ``(x, y)`` [m, frame map] overlaps one of the cells ``(rows[i],
    cols[i])`` (int arrays) of ``grid`` (distance from the centre to the cell's square below the radius)."""
    if rows.size == 0:
        return False
    res = grid.resolution_m
    x_lo = grid.origin_x_m + cols * res
    y_lo = grid.origin_y_m + rows * res
    dx = np.maximum(np.maximum(x_lo - x_m, 0.0), x_m - (x_lo + res))
    dy = np.maximum(np.maximum(y_lo - y_m, 0.0), y_m - (y_lo + res))
    return bool((dx * dx + dy * dy < radius_m * radius_m).any())


def _check_world_changes(
    sc: Scenario,
    world: World,
    places: list[tuple[str, str, float, float]],
    fail: Callable[[str, str], ScenarioError],
) -> None:
    """Every box covers at least one cell and none of ``places`` (field, what, x, y): the start, goals and
    kidnap targets, with the robot's body radius."""
    g = world.grid
    for i, change in enumerate(sc.world_changes):
        if not isinstance(change, BoxChange):
            continue
        rows, cols = change_cells(g, change)
        field = f"world_changes[{i}]"
        if rows.size == 0:
            raise fail(
                field,
                f"the box at ({change.x_m:g}, {change.y_m:g}) covers no cell centre of the map (it lies "
                f"outside the map or is smaller than its {g.resolution_m:g} m cells)",
            )
        for _, what, x, y in places:
            if _disc_meets_cells(g, rows, cols, x, y, sc.robot.radius_m):
                raise fail(
                    field,
                    f"the box at ({change.x_m:g}, {change.y_m:g}) covers the {what} ({x:g}, {y:g}) "
                    f"(robot.radius_m = {sc.robot.radius_m:g} m)",
                )


def _check_people(sc: Scenario, world: World, fail: Callable[[str, str], ScenarioError]) -> None:
    """Every person's waypoints lie inside the map and outside walls, each leg of the path (and the closing
    leg of a loop) crosses no wall, and nobody stands on the robot at the start."""
    g = world.grid
    x0, y0 = g.origin_x_m, g.origin_y_m
    x1, y1 = x0 + g.width * g.resolution_m, y0 + g.height * g.resolution_m
    for i, person in enumerate(sc.people):
        path = [(w.x_m, w.y_m) for w in person.path]
        for j, (x, y) in enumerate(path):
            field = f"people[{i}].path[{j}]"
            if not (x0 <= x < x1 and y0 <= y < y1):
                raise fail(
                    field,
                    f"the waypoint ({x:g}, {y:g}) lies outside the map, which spans x {x0:g}..{x1:g} m "
                    f"and y {y0:g}..{y1:g} m",
                )
            col = int(math.floor((x - x0) / g.resolution_m))
            row = int(math.floor((y - y0) / g.resolution_m))
            if world.occupied[row, col]:
                raise fail(field, f"the waypoint ({x:g}, {y:g}) lies inside a wall")
        legs = list(range(len(path) - 1))
        if person.loop and len(path) > 2:
            legs.append(len(path) - 1)  # the closing leg back to the first waypoint
        for j in legs:
            (ax, ay), (bx, by) = path[j], path[(j + 1) % len(path)]
            length = math.hypot(bx - ax, by - ay)
            if not length > 0.0:
                continue
            r, _ = cast_rays(
                g,
                np.array([ax]),
                np.array([ay]),
                np.array([math.atan2(by - ay, bx - ax)]),
                max_range_m=length,
                parallel=False,
                padded=world.padded,
            )
            if r[0] < length:
                hx = ax + float(r[0]) * (bx - ax) / length
                hy = ay + float(r[0]) * (by - ay) / length
                raise fail(
                    f"people[{i}].path[{(j + 1) % len(path)}]",
                    f"the walk from ({ax:g}, {ay:g}) to ({bx:g}, {by:g}) crosses a wall at "
                    f"({hx:.2f}, {hy:.2f})",
                )
        gap = math.hypot(path[0][0] - sc.start.x_m, path[0][1] - sc.start.y_m)
        if gap < person.radius_m + sc.robot.radius_m:
            raise fail(
                f"people[{i}].path[0]",
                f"the person (radius {person.radius_m:g} m) stands at ({path[0][0]:g}, {path[0][1]:g}) at "
                f"t = 0, on the robot at the start ({sc.start.x_m:g}, {sc.start.y_m:g}; robot.radius_m = "
                f"{sc.robot.radius_m:g} m)",
            )


def odometry_frame_offset(scenario: Scenario, seed: int) -> tuple[float, float, float]:
    """The pose ``(x [m], y [m], yaw [rad])`` of frame ``odom`` in frame ``map`` for this run
    (:class:`histloc_cli.scenario.OdometryFrame`): ``random`` draws x, y uniform in
    ``+-ODOM_FRAME_RANDOM_XY_M`` and yaw uniform in [-pi, pi) from
    ``PCG64(SeedSequence(seed, spawn_key=(ODOM_FRAME_SPAWN_KEY,)))``, a stream of its own."""
    offset = scenario.robot.odometry.frame_offset
    if offset == "start":
        return scenario.start.x_m, scenario.start.y_m, _wrap(scenario.start.yaw_rad)
    if isinstance(offset, Pose2D):
        return offset.x_m, offset.y_m, _wrap(offset.yaw_rad)
    rng = np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(ODOM_FRAME_SPAWN_KEY,)))
    )
    x, y = rng.uniform(-ODOM_FRAME_RANDOM_XY_M, ODOM_FRAME_RANDOM_XY_M, 2)
    yaw = rng.uniform(-math.pi, math.pi)
    return float(x), float(y), float(yaw)


def pose_in_frame(
    pose: tuple[float, float, float], frame: tuple[float, float, float]
) -> tuple[float, float, float]:
    """``pose`` (x, y, yaw [rad], frame map) seen from ``frame`` (its pose in map): ``frame^-1 * pose``,
    yaw wrapped into (-pi, pi]. ``pose_in_frame(p, p) == (0, 0, 0)`` exactly."""
    dx = pose[0] - frame[0]
    dy = pose[1] - frame[1]
    c = math.cos(frame[2])
    s = math.sin(frame[2])
    return c * dx + s * dy, -s * dx + c * dy, _wrap(pose[2] - frame[2])


def _position(text: str, field: str) -> tuple[int | None, int | None]:
    """Line and column of ``field`` (e.g. ``goals[2]``, ``events[0].to``) in the scenario YAML, if found."""
    from histloc_cli.yamlio import position_of

    loc: list[int | str] = []
    for part in field.split("."):
        name, _, rest = part.partition("[")
        loc.append(name)
        if rest:
            loc.append(int(rest.rstrip("]")))
    return position_of(text, tuple(loc))


def _failure_mask(t_ns: np.ndarray, events: Sequence[SensorFailureEvent | CompassBiasEvent]) -> np.ndarray:
    """bool: True where a message stamped ``t_ns`` (relative) falls inside one of the events' stretches."""
    mask = np.zeros(t_ns.shape, dtype=bool)
    for ev in events:
        start = int(round(ev.time_s * 1e9))
        end = int(round((ev.time_s + ev.duration_s) * 1e9))
        mask |= (t_ns >= start) & (t_ns < end)
    return mask


def simulate(
    loaded: LoadedScenario,
    *,
    seed: int | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimulationRecord:
    """Run ``loaded`` and return everything the log holds (module docstring). ``seed`` overrides the
    scenario's; ``progress(fraction)`` is called a few dozen times with fractions rising to 1.0."""
    sc = loaded.scenario
    if sc.recorded is not None:  # nothing to simulate: histloc regress replays it (histloc_cli.recorded)
        raise ScenarioError(
            "this scenario replays a recorded log; run it with histloc regress, or import the log with "
            "histloc import carmen and localize that",
            file=loaded.path,
            field="recorded",
        )
    run_seed = int(seed if seed is not None else sc.seed)
    if run_seed < 0:
        raise ScenarioError(f"the seed must be >= 0, got {run_seed}", file=loaded.path, field="seed")
    report = progress if progress is not None else (lambda fraction: None)
    grid = load_map_cached(loaded.map_path())
    world, nav_grid = prepare_world(grid, sc)
    check_scenario(loaded, world, nav_grid)
    report(0.02)

    schedule = make_schedule(sc)
    rng = np.random.Generator(np.random.PCG64(run_seed))
    slip_z = rng.standard_normal((schedule.n_steps, 2))
    n_fire = schedule.firing_t_ns.shape[0]
    sonar_z = rng.standard_normal((n_fire,))
    sonar_u = rng.random((n_fire, N_UNIFORMS))
    compass_z = rng.standard_normal((schedule.compass_t_ns.shape[0], 2))

    streams = (schedule.gt_t_ns, schedule.odom_t_ns, schedule.firing_t_ns, schedule.compass_t_ns)
    sample_t, inverse = np.unique(np.concatenate(streams), return_inverse=True)
    bounds = np.cumsum([0] + [len(st) for st in streams])
    idx_gt, idx_odom, idx_fire, idx_compass = (inverse[bounds[j] : bounds[j + 1]] for j in range(4))

    robot = sc.robot
    odo = sc.noise.odometry
    if odo.enabled:
        wheels = WheelModel.from_umbmark(
            wheel_diameter_m=robot.wheel_diameter_m,
            track_m=robot.track_m,
            ed_actual=odo.actual.ed,
            eb_actual=odo.actual.eb,
            ed_calibrated=odo.calibration.ed,
            eb_calibrated=odo.calibration.eb,
            slip_sigma_per_sqrt_m=odo.slip_sigma_per_sqrt_m,
            slip_sigma_rad_per_sqrt_rad=odo.slip_sigma_rad_per_sqrt_rad,
        )
    else:
        wheels = WheelModel.exact(wheel_diameter_m=robot.wheel_diameter_m, track_m=robot.track_m)

    kidnaps = [ev for ev in sc.events if isinstance(ev, KidnapEvent)]
    kidnap_step = np.array(
        [-(-int(round(ev.time_s * 1e9)) // schedule.dt_ns) for ev in kidnaps], dtype=np.int64
    )
    kidnap_pose = np.array(
        [(ev.to.x_m, ev.to.y_m, ev.to.yaw_rad) for ev in kidnaps], dtype=np.float64
    ).reshape(-1, 3)

    n_samples = sample_t.shape[0]
    out_pose = np.zeros((n_samples, 3))
    out_odom = np.zeros((n_samples, 3))
    out_twist = np.zeros((n_samples, 2))
    out_speed = np.zeros(n_samples)
    start = (sc.start.x_m, sc.start.y_m, _wrap(sc.start.yaw_rad))
    odom_frame = odometry_frame_offset(sc, run_seed)
    state = np.zeros(_N_FLOAT_STATE)
    state[_X], state[_Y], state[_TH] = start
    state[_OX], state[_OY], state[_OTH] = pose_in_frame(start, odom_frame)
    people = PeopleTracks.from_config(sc.people)
    people_step = people_positions(people, np.arange(schedule.n_steps + 1) * (schedule.dt_ns * 1e-9))
    people_fire = people_positions(people, schedule.firing_t_ns * 1e-9)
    istate = np.zeros(_N_INT_STATE, dtype=np.int64)
    nav = np.full(nav_grid.cost.size, np.inf)
    nav_state = np.zeros(nav_grid.cost.size, dtype=np.uint8)
    nav_touched = np.empty(nav_grid.cost.size, dtype=np.int64)
    goals = np.array([(g.x_m, g.y_m) for g in sc.goals], dtype=np.float64)
    g = world.grid
    max_turn_accel = 2.0 * robot.max_accel_mps2 / robot.track_m
    lookahead_cells = max(1, int(math.ceil(sc.navigation.lookahead_m / nav_grid.resolution_m)))
    margin = REPLAN_MARGIN_CELLS
    control_steps = max(1, int(round(CONTROL_PERIOD_S * 1e9 / schedule.dt_ns)))
    chunk_ends = np.unique(np.linspace(0, schedule.n_steps, PROGRESS_CHUNKS + 1).round().astype(np.int64))
    for begin, end in zip(chunk_ends[:-1], chunk_ends[1:], strict=True):
        _drive(
            int(begin),
            int(end),
            schedule.n_steps,
            schedule.dt_ns,
            robot.max_speed_mps,
            math.radians(robot.max_turn_rate_dps),
            robot.max_accel_mps2,
            max_turn_accel,
            HEADING_GAIN_PER_S,
            control_steps,
            robot.radius_m,
            world.occupied,
            world.clearance_m,
            g.resolution_m,
            g.origin_x_m,
            g.origin_y_m,
            nav_grid.cost.reshape(-1),
            nav_grid.shape[1],
            nav_grid.resolution_m,
            nav_grid.origin_x_m,
            nav_grid.origin_y_m,
            nav_grid.max_move_cost,
            margin,
            lookahead_cells,
            sc.navigation.goal_tolerance_m,
            goals,
            sc.loop_goals,
            *wheels.kernel_args(),
            slip_z,
            kidnap_step,
            kidnap_pose,
            sample_t,
            out_pose,
            out_odom,
            out_twist,
            out_speed,
            state,
            istate,
            nav,
            nav_state,
            nav_touched,
            people_step,
            people.radius_m,
            robot.radius_m + sc.navigation.clearance_m,
        )
        report(0.02 + 0.78 * float(end) / schedule.n_steps)

    # serial: 7500 firings (300 s) take about 6 ms; the prange driver measured 8 ms on the 2-core machine
    # (thread start-up), and batch runs already use one process per core
    sonar_model = SonarModel.from_config(robot.sonar, sc.noise.sonar)
    ranges = fire_sonars(
        sonar_model,
        world.padded,
        resolution_m=g.resolution_m,
        origin_x_m=g.origin_x_m,
        origin_y_m=g.origin_y_m,
        pose=out_pose[idx_fire],
        transducer=schedule.firing_transducer,
        z_range=sonar_z,
        u=sonar_u,
        parallel=False,
        people_xy=people_fire,
        people_radius_m=people.radius_m,
    )
    report(0.92)
    mount = robot.compass
    compass_model = CompassModel.from_config(
        sc.noise.compass,
        mount_x_m=mount.x_m if mount is not None else 0.0,
        mount_y_m=mount.y_m if mount is not None else 0.0,
    )
    heading = compass_headings(compass_model, out_pose[idx_compass], out_speed[idx_compass], z=compass_z)
    for ev in sc.events:
        if isinstance(ev, CompassBiasEvent):  # a stretch of biased readings
            on = _failure_mask(schedule.compass_t_ns, [ev])
            heading[on] = np.mod(heading[on] + math.radians(ev.bias_deg) + math.pi, 2.0 * math.pi) - math.pi
    report(0.96)

    failures = [ev for ev in sc.events if isinstance(ev, SensorFailureEvent)]
    sonar_keep = np.ones(n_fire, dtype=bool)
    for ev in failures:
        if ev.sensor == "compass":
            continue
        hit = _failure_mask(schedule.firing_t_ns, [ev])
        if ev.sensor != "sonar":
            hit &= schedule.firing_transducer == int(ev.sensor[6:])
        sonar_keep &= ~hit
    compass_keep = ~_failure_mask(schedule.compass_t_ns, [ev for ev in failures if ev.sensor == "compass"])

    marks = [
        KidnapMark(
            t_ns=EPOCH_NS + int(step) * schedule.dt_ns, to_pose=(ev.to.x_m, ev.to.y_m, _wrap(ev.to.yaw_rad))
        )
        for ev, step in zip(kidnaps, kidnap_step, strict=True)
    ]
    record = SimulationRecord(
        scenario_name=sc.name,
        scenario_yaml=loaded.text,
        seed=run_seed,
        duration_s=float(sc.duration_s),
        grid=grid,
        sonar=SonarSetup(
            mounts=sonar_model.mounts.copy(),
            beam_width_rad=sonar_model.beam_width_rad,
            range_min_m=sonar_model.range_min_m,
            range_max_m=sonar_model.range_max_m,
        ),
        compass_mount=(float(mount.x_m), float(mount.y_m)) if mount is not None else None,
        gt_t_ns=EPOCH_NS + schedule.gt_t_ns,
        gt_pose=np.ascontiguousarray(out_pose[idx_gt]),
        odom_t_ns=EPOCH_NS + schedule.odom_t_ns + int(round(sc.robot.odometry.clock_offset_s * 1e9)),
        odom_pose=np.ascontiguousarray(out_odom[idx_odom]),
        odom_twist=np.ascontiguousarray(out_twist[idx_odom]),
        sonar_t_ns=EPOCH_NS + schedule.firing_t_ns[sonar_keep],
        sonar_id=schedule.firing_transducer[sonar_keep].astype(np.int16),
        sonar_range_m=ranges[sonar_keep].astype(np.float32),
        compass_t_ns=EPOCH_NS + schedule.compass_t_ns[compass_keep],
        compass_heading_rad=np.ascontiguousarray(heading[compass_keep]),
        kidnaps=marks,
        metadata={
            "sim_distance_m": f"{state[_DIST]:.3f}",
            "sim_goals_reached": str(int(istate[_GOALS_REACHED])),
            "sim_replans": str(int(istate[_REPLANS])),
            "sim_stall_steps": str(int(istate[_STALLS])),
            "sim_lost_steps": str(int(istate[_LOST_STEPS])),
            "sim_people_stop_steps": str(int(istate[_PEOPLE_STOPS])),
            # pose of frame odom in frame map [x m, y m, yaw rad]: for debugging; nothing reads it
            "odom_frame_offset": json.dumps([float(v) for v in odom_frame], separators=(",", ":")),
        },
    )
    report(1.0)
    return record


def _wrap(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (-pi, pi] (as the kernels do)."""
    return float(_wrap_angle(angle_rad))
