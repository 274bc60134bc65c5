"""The scenario format (YAML, ``schema_version: 1``): what ``histloc simulate`` runs.

Every field carries its unit in its name (``_m``, ``_deg``, ``_s``, ``_hz``, ``_mps``, ``_dps``) or in its
description. Unknown keys are errors. Paths (``map.file``) are relative to the scenario file.
``histloc_cli.scenario.scenario_json_schema()`` publishes the JSON Schema (``docs/scenario.schema.json``)
so editors can check scenarios as they are typed.

Angles in the file are degrees, ENU (counter-clockwise from +x, frame ``map``); the simulator converts to
radians at the boundary.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from histloc_cli.errors import ScenarioError
from histloc_cli.yamlio import load_yaml_model, parse_yaml_model, position_of

PosFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
# A rate [Hz] at least once per 1000 s (a rate of 1e-300 made its sample period non-finite, issue 11; the
# memory estimate caps the high end) and a period [s] at most 1000 s.
RateHz = Annotated[float, Field(ge=1e-3)]
PeriodS = Annotated[float, Field(gt=0, le=1000)]
Prob = Annotated[float, Field(ge=0, le=1)]


class _Model(BaseModel):
    # allow_inf_nan=False: every float of a scenario must be finite (a NaN yaw or rate reached the compiled
    # simulator unchecked and crashed it, issue 11); NaN / .inf are refused with file, line and field
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="after")
    @classmethod
    def _sane_magnitude(cls, value: Any) -> Any:
        """Every float is at most :data:`MAX_MAGNITUDE` in size (a lookahead of 1e300 m overflowed an
        integer cell count, issue 11); fields with a tighter physical range say so."""
        for v in value if isinstance(value, list | tuple) else (value,):
            if isinstance(v, float) and abs(v) > MAX_MAGNITUDE:
                raise ValueError(f"must be within +-{MAX_MAGNITUDE:g}, got {v!r}")
        return value


#: Largest magnitude of any float in a scenario (metres, seconds, degrees, hertz alike).
MAX_MAGNITUDE = 1e9


# ------------------------------------------------------------------------------------------- geometry


class Pose2D(_Model):
    """A pose in frame ``map``."""

    x_m: float
    y_m: float
    yaw_deg: float = 0.0

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)


class Point2D(_Model):
    x_m: float
    y_m: float


class Transducer(_Model):
    """One sonar transducer in frame ``base_link``."""

    x_m: float
    y_m: float
    yaw_deg: float


def pioneer_2dx_sonars() -> list[Transducer]:
    """The 16-sonar ring of ARIA's ``p2dx.p``: 8 front, 8 rear (DESIGN.md), index order 0..15."""
    front = [(69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10)]
    rear = [(-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170)]

    def ring(half: list[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
        return half + [(x, -y, -h) for (x, y, h) in reversed(half)]

    mm = 1000.0
    return [Transducer(x_m=x / mm, y_m=y / mm, yaw_deg=float(h)) for x, y, h in ring(front) + ring(rear)]


# ---------------------------------------------------------------------------------------------- robot


class SonarConfig(_Model):
    transducers: list[Transducer] = Field(default_factory=pioneer_2dx_sonars, min_length=1, max_length=64)
    beam_width_deg: Annotated[float, Field(gt=0, lt=180)] = 30.0  # full cone angle (MobileSim: 30, Stage: 15)
    rays_per_beam: Annotated[int, Field(ge=1, le=64)] = 7  # rays sampling the cone
    range_min_m: NonNegFloat = 0.1
    range_max_m: PosFloat = 5.0
    firing_period_s: PeriodS = 0.04  # one transducer fires every firing_period_s, in index order
    firing_order: list[int] | None = None  # default: 0, 1, ..., n-1

    @model_validator(mode="after")
    def _check(self) -> SonarConfig:
        if self.range_min_m >= self.range_max_m:
            raise ValueError(f"range_min_m ({self.range_min_m}) must be < range_max_m ({self.range_max_m})")
        if self.firing_order is not None:
            n = len(self.transducers)
            if sorted(self.firing_order) != list(range(n)):
                raise ValueError(f"firing_order must be a permutation of 0..{n - 1}")
        return self


class CompassMount(_Model):
    """Where the compass sits on the robot and how often it reads; ``robot.compass: null``: no compass."""

    x_m: float = 0.0
    y_m: float = 0.0
    rate_hz: RateHz = 10.0


#: Half-width of the uniform draw of a random odometry frame offset, x and y [m]; the yaw is uniform in
#: [-180, 180) deg (:class:`OdometryFrame`).
ODOM_FRAME_RANDOM_XY_M = 50.0


class OdometryFrame(_Model):
    """Where the odometry frame ``odom`` lies in frame ``map`` (REP-105): the pose of ``odom``'s origin in
    ``map``, i.e. the transform map -> odom that a localizer would estimate. ``/odom`` and ``/tf`` (odom ->
    base_link) are written in this frame; map -> odom itself is not published (a real robot does not know
    it).

    ``frame_offset``: ``random`` (default) draws it per seed, x and y uniform in +-50 m
    (:data:`ODOM_FRAME_RANDOM_XY_M`) and yaw uniform in [-180, 180) deg, from a generator of its own, so
    the other random streams are the same as with any other offset; ``start``: odometry reads (0, 0, 0)
    at the true start pose (the frame of a robot that zeroes its odometry at power-on where it stands);
    ``{x_m, y_m, yaw_deg}``: this pose (``{x_m: 0, y_m: 0}``: the odometry frame is the map frame).

    ``clock_offset_s``: added to the stamp of every ``/odom`` message and ``odom -> base_link`` transform,
    so that the odometry stamped t describes the robot at t - offset of the other sensors' clock. Freiburg
    079's odometry stamped t describes the robot at about t + 0.15 s (docs/localizer.md, "Freiburg 079's
    odometry clock"): ``-0.15`` reproduces it. 0 (default): one clock.
    """

    frame_offset: Literal["random", "start"] | Pose2D = "random"
    clock_offset_s: Annotated[float, Field(ge=-1.0, le=1.0)] = 0.0


class RobotConfig(_Model):
    """Pioneer 2DX defaults (DESIGN.md)."""

    model: str = "pioneer_2dx"
    radius_m: PosFloat = 0.25  # body radius, for collision checks and the navigation's clearance
    wheel_diameter_m: PosFloat = 0.195
    track_m: PosFloat = 0.33  # wheelbase b: distance between the wheels' contact points
    max_speed_mps: PosFloat = 0.6
    max_turn_rate_dps: PosFloat = 100.0
    max_accel_mps2: PosFloat = 0.5
    sonar: SonarConfig = Field(default_factory=SonarConfig)
    compass: CompassMount | None = Field(default_factory=CompassMount)  # null: the robot has no compass
    odometry: OdometryFrame = Field(default_factory=OdometryFrame)


# ---------------------------------------------------------------------------------------------- noise


class RangeNoise(_Model):
    enabled: bool = True
    sigma_m: NonNegFloat = 0.01  # additive Gaussian [m]
    sigma_fraction: NonNegFloat = 0.01  # plus this fraction of the range [-]


class SpecularNoise(_Model):
    """Past the critical incidence angle the echo is lost, or returns by a longer (multipath) route."""

    enabled: bool = True
    critical_angle_deg: Annotated[float, Field(gt=0, le=90)] = 65.0
    multipath_probability: Prob = 0.3  # of a reading past the critical angle: a longer path, else lost


class DropoutNoise(_Model):
    enabled: bool = True
    probability: Prob = 0.02  # a firing returns no echo (reads +inf, REP 117)


class CrosstalkNoise(_Model):
    enabled: bool = True
    probability: Prob = 0.01  # a firing reads the echo of another transducer's ping


class SonarNoise(_Model):
    range: RangeNoise = Field(default_factory=RangeNoise)
    specular: SpecularNoise = Field(default_factory=SpecularNoise)
    dropout: DropoutNoise = Field(default_factory=DropoutNoise)
    crosstalk: CrosstalkNoise = Field(default_factory=CrosstalkNoise)


class UMBmarkErrors(_Model):
    """Borenstein's systematic odometry errors.

    ``ed`` = D_R / D_L, the ratio of the actual right and left wheel diameters; ``eb`` = b_actual / b_nominal.
    """

    ed: PosFloat = 1.0
    eb: PosFloat = 1.0


class OdometryNoise(_Model):
    enabled: bool = True
    actual: UMBmarkErrors = Field(default_factory=lambda: UMBmarkErrors(ed=1.004, eb=1.02))
    calibration: UMBmarkErrors = Field(default_factory=lambda: UMBmarkErrors(ed=1.003, eb=1.015))
    slip_sigma_per_sqrt_m: NonNegFloat = 0.01  # random wheel slip: std of distance error per sqrt(metre)
    slip_sigma_rad_per_sqrt_rad: NonNegFloat = 0.02  # std of heading error per sqrt(radian turned)


class IronModel(_Model):
    """Hard/soft iron deviation a*sin(th) + b*cos(th) + c*sin(2th) + d*cos(2th), all [deg]."""

    a_deg: float = 0.0
    b_deg: float = 0.0
    c_deg: float = 0.0
    d_deg: float = 0.0


class MagneticDisturbance(_Model):
    """A ferromagnetic structure deflecting the field near it; deflection falls off as a Gaussian."""

    x_m: float
    y_m: float
    radius_m: PosFloat  # 1-sigma radius of the deflection
    deflection_deg: float  # heading error at the centre
    name: str = ""


class CompassNoise(_Model):
    enabled: bool = True
    sigma_deg: NonNegFloat = 1.0  # white noise
    bias_deg: float = 1.5
    iron: IronModel = Field(default_factory=lambda: IronModel(a_deg=2.0, b_deg=-1.0, c_deg=0.5, d_deg=0.5))
    drive_sigma_deg_per_mps: NonNegFloat = 3.0  # extra white noise per m/s of speed (motor fields)
    disturbances: list[MagneticDisturbance] = Field(default_factory=list)


class NoiseConfig(_Model):
    sonar: SonarNoise = Field(default_factory=SonarNoise)
    odometry: OdometryNoise = Field(default_factory=OdometryNoise)
    compass: CompassNoise = Field(default_factory=CompassNoise)


# ------------------------------------------------------------------------------------------ behaviour


class NavigationConfig(_Model):
    """Gradient navigation (Konolige): a navigation function over the grid, followed downhill."""

    resolution_m: Annotated[float, Field(ge=0.01)] = 0.1  # grid of the navigation function
    clearance_m: NonNegFloat = 0.1  # extra margin beyond robot.radius_m that is forbidden
    obstacle_cost_distance_m: NonNegFloat = 0.8  # cost falls from high near walls to 0 at this distance
    obstacle_cost_weight: NonNegFloat = 4.0  # cost per cell at the wall, relative to 1 per cell of path
    goal_tolerance_m: PosFloat = 0.3
    lookahead_m: Annotated[float, Field(gt=0, le=100)] = 0.5


class RatesConfig(_Model):
    ground_truth_hz: RateHz = 50.0
    odom_hz: RateHz = 50.0
    physics_hz: RateHz = 100.0  # integration step of the kinematics


class KidnapEvent(_Model):
    type: Literal["kidnap"]
    time_s: NonNegFloat
    to: Pose2D


class SensorFailureEvent(_Model):
    type: Literal["sensor_failure"]
    time_s: NonNegFloat
    duration_s: PosFloat
    sensor: str  # "sonar" (all), "sonar_NN", or "compass"

    @field_validator("sensor")
    @classmethod
    def _sensor(cls, v: str) -> str:
        if v in ("sonar", "compass"):
            return v
        if v.startswith("sonar_") and v[6:].isdigit() and len(v) == 8:
            return v
        raise ValueError(f"expected 'sonar', 'sonar_NN' or 'compass', got {v!r}")


class CompassBiasEvent(_Model):
    """The compass reads ``bias_deg`` off for a stretch (a steel-framed wing, a machine hall, a magnet on the
    robot): added to every reading from ``time_s`` for ``duration_s``."""

    type: Literal["compass_bias"]
    time_s: NonNegFloat
    duration_s: PosFloat
    bias_deg: Annotated[float, Field(ge=-180.0, le=180.0)]


Event = Annotated[KidnapEvent | SensorFailureEvent | CompassBiasEvent, Field(discriminator="type")]


# ------------------------------------------------------------------ things the map does not have


class _Rectangle(_Model):
    """A rectangle in frame ``map``: centre ``(x_m, y_m)``, sides ``size_x_m`` along its own x axis (turned
    ``yaw_deg`` from the map's +x) and ``size_y_m`` along its own y axis. It covers the grid cells whose
    centres lie inside it."""

    x_m: float
    y_m: float
    size_x_m: Annotated[float, Field(gt=0, le=1000)]
    size_y_m: Annotated[float, Field(gt=0, le=1000)]
    yaw_deg: float = 0.0
    name: str = ""


class BoxChange(_Rectangle):
    """Furniture (or anything solid) where the map shows free space: occupied in the simulated world only;
    the sonar sees it, the robot drives round it; ``/map`` and the localizer do not know it."""

    type: Literal["box"]


class ClearChange(_Rectangle):
    """Something the map shows that is gone (moved furniture): free in the simulated world only; the sonar
    sees through it, ``/map`` still shows it."""

    type: Literal["clear"]


WorldChange = Annotated[BoxChange | ClearChange, Field(discriminator="type")]


class Person(_Model):
    """A person the map does not have: a disc walking a fixed path at a constant speed.

    The person stands at the first waypoint until ``start_time_s``, then walks the waypoints in order at
    ``speed_mps``; with ``loop`` from the last back to the first and on, else it stays at the last. People
    are seen by the sonar (an exact ray-circle hit, with the same critical-angle rule as walls, the surface
    normal pointing from the centre); they do not avoid the robot, and the robot's navigation does not know
    them, but the robot never moves closer to a person nearer than ``robot.radius_m +
    navigation.clearance_m + radius_m``: it stops and waits (``sim_people_stop_steps`` in the log).
    """

    radius_m: Annotated[float, Field(gt=0, le=1.0)] = 0.25
    speed_mps: Annotated[float, Field(ge=0, le=3.0)] = 1.0  # walking speed along the path
    path: list[Point2D] = Field(min_length=1, max_length=1000)
    loop: bool = True  # after the last waypoint walk back to the first, and on; false: stay at the last
    start_time_s: NonNegFloat = 0.0  # stands at the first waypoint until then
    name: str = ""


class MapRef(_Model):
    file: str  # map_server .yaml or text .world, relative to the scenario file


class Bound(_Model):
    """A bound on one metric: ``{max: 0.15}``, ``{min: 0.98}``, or ``{equals: true}``."""

    min: float | None = None
    max: float | None = None
    equals: bool | float | None = None

    @model_validator(mode="after")
    def _one(self) -> Bound:
        if self.min is None and self.max is None and self.equals is None:
            raise ValueError("a bound needs min, max or equals")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"min ({self.min}) > max ({self.max})")
        return self


class RecordedSource(_Model):
    """A recorded log replayed instead of a simulation (a *recorded case* of ``histloc regress``).

    Name either a raw CARMEN log (``carmen``, imported as ``histloc import carmen`` does, with ``truth``
    its corrected log) or an already imported MCAP (``log``); paths are relative to the scenario file. The
    scenario's ``map`` is what the localizer localizes against, ``duration_s`` the length of the replayed
    window. Each seed replays the window starting ``start_offsets_s[seed % len]`` seconds after the first
    ground-truth pose, or, without that list, at an offset drawn from the seed (uniform over the span of the
    truth that leaves a whole window); the localizer is told nothing of the start.
    """

    carmen: str | None = None  # raw CARMEN log (.clf, .gz, .bz2)
    truth: str | None = None  # its corrected log (ground truth); only with carmen
    log: str | None = None  # an imported MCAP (histloc import ...) with /ground_truth/pose
    sonar_from_laser: bool = False  # replay the pseudo-sonar ring instead of the laser (carmen only)
    start_offsets_s: list[NonNegFloat] | None = Field(  # seed s: start [s % len] after the first truth pose
        default=None, min_length=1, max_length=10000
    )

    @model_validator(mode="after")
    def _one_source(self) -> RecordedSource:
        if (self.carmen is None) == (self.log is None):
            raise ValueError("name exactly one of carmen (a raw CARMEN log) or log (an imported MCAP)")
        if self.log is not None and (self.truth is not None or self.sonar_from_laser):
            raise ValueError(
                "truth and sonar_from_laser belong to an import (carmen:); an imported log has them already"
            )
        return self


#: Fields of a scenario that only a simulation uses (refused in a recorded scenario, where they would do
#: nothing).
SIMULATION_ONLY_FIELDS = (
    "start", "goals", "loop_goals", "robot", "noise", "navigation", "rates", "events", "world_changes",
    "people",
)


class Scenario(_Model):
    schema_version: Literal[1]
    name: str
    description: str = ""
    map: MapRef
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0
    duration_s: Annotated[float, Field(gt=0, le=86400)]
    # start and goals: required (at least one goal) unless the scenario replays a recorded log
    start: Pose2D = Field(default_factory=lambda: Pose2D(x_m=0.0, y_m=0.0))
    goals: list[Point2D] = Field(default_factory=list)
    loop_goals: bool = False  # start over at the first goal after the last
    robot: RobotConfig = Field(default_factory=RobotConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    navigation: NavigationConfig = Field(default_factory=NavigationConfig)
    rates: RatesConfig = Field(default_factory=RatesConfig)
    events: list[Event] = Field(default_factory=list)
    world_changes: list[WorldChange] = Field(default_factory=list, max_length=10000)
    people: list[Person] = Field(default_factory=list, max_length=1000)
    # Regression expectations: metric -> bound, e.g. {"histloc.position_rmse_converged_m": {"max": 0.15}}.
    # Checked by ``histloc regress`` (batch.expectations validates the metric names).
    expect: dict[str, Bound | bool] = Field(default_factory=dict)
    # Localization methods ``histloc run`` and ``histloc regress`` run on this scenario when no --method is
    # given: ``histloc`` (the paper's histogram method) and/or ``mcl`` (Monte Carlo localization as AMCL).
    methods: list[Literal["histloc", "mcl"]] = Field(default=["histloc"], min_length=1)
    # A recorded log replayed instead of simulating (RecordedSource); then map is the localizer's map and
    # duration_s the replayed window.
    recorded: RecordedSource | None = None

    @model_validator(mode="after")
    def _simulated_or_recorded(self) -> Scenario:
        if self.recorded is None:
            missing = [k for k in ("start", "goals") if k not in self.model_fields_set]
            if missing:
                raise ValueError(
                    f"missing {' and '.join(missing)} (a simulated scenario needs a start and goals)"
                )
            if not self.goals:
                raise ValueError("goals: a simulated scenario needs at least one goal")
        else:
            extra = [k for k in SIMULATION_ONLY_FIELDS if k in self.model_fields_set]
            if extra:
                raise ValueError(
                    f"{', '.join(extra)}: only a simulation uses these; a recorded scenario (recorded:) "
                    "replays the log as it is"
                )
        return self

    @field_validator("events")
    @classmethod
    def _sorted_events(cls, v: list[Any]) -> list[Any]:
        times = [e.time_s for e in v]
        if times != sorted(times):
            raise ValueError("events must be listed in time order")
        return v


#: Memory a simulation may need at most, by the estimate of :func:`simulation_memory_bytes` [bytes].
SIMULATION_MEMORY_CAP_BYTES = 4 * 2**30
#: Estimated bytes per physics step (slip draws, state) and per timestamped sample (ground truth, odometry,
#: compass reading or sonar firing: its arrays in the simulation record, its random draws, and its encoded
#: MCAP message, about 150 bytes with header and chunk index).
BYTES_PER_PHYSICS_STEP = 32
BYTES_PER_SAMPLE = 256


def simulation_memory_bytes(scenario: Scenario) -> tuple[float, str]:
    """Estimated memory [bytes] of simulating ``scenario``, and the field that costs the most.

    Counts the samples the rates and periods ask for over ``duration_s`` (sonar firings
    ``duration_s / firing_period_s``, compass readings ``duration_s * compass.rate_hz``, ground truth and
    odometry at their rates) times :data:`BYTES_PER_SAMPLE`, plus the physics steps times
    :data:`BYTES_PER_PHYSICS_STEP`. Checked before anything is allocated (issue 11: ``firing_period_s:
    1e-9`` asked numpy for hundreds of GiB and died with a traceback).
    """
    d = scenario.duration_s
    costs = {
        "robot.sonar.firing_period_s": d / scenario.robot.sonar.firing_period_s * BYTES_PER_SAMPLE,
        "robot.compass.rate_hz": d * (c.rate_hz if (c := scenario.robot.compass) else 0.0) * BYTES_PER_SAMPLE,
        "rates.ground_truth_hz": d * scenario.rates.ground_truth_hz * BYTES_PER_SAMPLE,
        "rates.odom_hz": d * scenario.rates.odom_hz * BYTES_PER_SAMPLE,
        "rates.physics_hz": d * scenario.rates.physics_hz * BYTES_PER_PHYSICS_STEP,
    }
    worst = max(costs, key=lambda k: costs[k])
    return float(sum(costs.values())), worst


def check_memory_estimate(scenario: Scenario, *, text: str = "", file: str | Path = "<scenario>") -> None:
    """Refuse with one :class:`ScenarioError` (naming the costliest field and its line in ``text``) a
    scenario whose memory estimate exceeds :data:`SIMULATION_MEMORY_CAP_BYTES`."""
    total, worst = simulation_memory_bytes(scenario)
    if total > SIMULATION_MEMORY_CAP_BYTES:
        line, column = position_of(text, tuple(worst.split("."))) if text else (None, None)
        if line is None and text:
            line, column = position_of(text, ("duration_s",))
        raise ScenarioError(
            f"with duration_s = {scenario.duration_s:g} s the rates and periods need an estimated "
            f"{total / 2**30:.3g} GiB of memory, more than the cap of "
            f"{SIMULATION_MEMORY_CAP_BYTES / 2**30:g} GiB; lower this rate (or raise this period) or "
            "the duration",
            file=file, field=worst, line=line, column=column,
        )


class LoadedScenario(BaseModel):
    """A validated scenario with where it came from."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    scenario: Scenario
    path: Path
    text: str  # the YAML as written (stored in the log)

    def map_path(self) -> Path:
        p = Path(self.scenario.map.file)
        return p if p.is_absolute() else (self.path.parent / p)


def load_scenario(path: str | Path) -> LoadedScenario:
    """Read and validate a scenario file (raises :class:`ScenarioError` with file:line:col)."""
    model, text = load_yaml_model(path, Scenario, error_cls=ScenarioError, what="scenario")
    check_memory_estimate(model, text=text, file=path)
    loaded = LoadedScenario(scenario=model, path=Path(path), text=text)
    if not loaded.map_path().is_file():
        line, column = position_of(text, ("map", "file"))
        raise ScenarioError(f"map file {loaded.map_path()} not found", file=path, field="map.file",
                            line=line, column=column)
    rec = model.recorded
    for key, name in (("carmen", rec.carmen), ("truth", rec.truth), ("log", rec.log)) if rec else ():
        if name is None:
            continue
        if not (Path(name) if Path(name).is_absolute() else loaded.path.parent / name).is_file():
            line, column = position_of(text, ("recorded", key))
            raise ScenarioError(f"file {name} not found (relative to the scenario)", file=path,
                                field=f"recorded.{key}", line=line, column=column)
    return loaded


def parse_scenario(text: str, *, file: str = "<scenario>") -> Scenario:
    scenario = parse_yaml_model(text, Scenario, file=file, error_cls=ScenarioError)
    check_memory_estimate(scenario, text=text, file=file)
    return scenario


def scenario_json_schema() -> dict[str, Any]:
    """JSON Schema of the scenario format (for editors; written to ``docs/scenario.schema.json``)."""
    schema = Scenario.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "histloc scenario"
    return schema
