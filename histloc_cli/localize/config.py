"""The localizer's settings: every parameter the paper leaves open, with its unit and default.

Loaded from YAML with :func:`load_localizer_config` (unknown keys are errors, messages name file, line and
field); :meth:`LocalizerConfig.model_dump` round-trips to the same YAML, which ``localize`` stores in its
output log. How each default was chosen (measured on the shipped scenarios) is recorded in
``docs/localizer.md``; the short reason is given next to each field here.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from histloc_cli.errors import ConfigError
from histloc_cli.yamlio import dump_yaml, load_yaml_model, parse_yaml_model

# Every setting is a finite number of a sane magnitude, at most MAX_SETTING (a std of 1e300 m overflowed
# the covariance to inf, issue 11); fields with a tighter physical range say so.
MAX_SETTING = 1e6
PosFloat = Annotated[float, Field(gt=0, le=MAX_SETTING)]
# a duration of log time [s], at most an hour (kept as int64 nanoseconds: 1e300 overflowed, issue 11)
PeriodS = Annotated[float, Field(gt=0, le=3600)]
NonNegFloat = Annotated[float, Field(ge=0, le=MAX_SETTING)]
# a standard deviation that a covariance is built from: its square must stay a positive float64 (1e-300
# squared is 0, a singular covariance, and every estimate NaN: issue 11)
Sigma = Annotated[float, Field(ge=1e-6, le=MAX_SETTING)]
Prob = Annotated[float, Field(ge=0, le=1)]
OpenProb = Annotated[float, Field(gt=0, lt=1)]


class _Model(BaseModel):
    # allow_inf_nan=False: every float setting must be finite (issue 11)
    model_config = ConfigDict(extra="forbid", frozen=True, use_enum_values=False, allow_inf_nan=False)


class HeadingSource(StrEnum):
    """What aligns the local grid with the map axes (§1: "the compass is used to ensure that the xy
    histograms are always constructed with the same mobile robot orientation")."""

    compass = "compass"
    estimate = "estimate"
    # the compass where it agrees with eq. 7's prediction theta_bar within ``compass_gate_deg`` (innovation
    # gating: a detector of magnetic disturbance, §1, §6), the estimate theta_bar where it does not
    auto = "auto"


class OrientationMethod(StrEnum):
    """How the orientation estimate theta_hat is formed."""

    ovt = "ovt"  # eq. 3-8: OVT polar histograms + chi^2 + eq. 8 blend
    odometry = "odometry"  # eq. 7 only (dead reckoning), for ablations
    compass = "compass"  # the compass reading, for ablations


class PolarReference(StrEnum):
    """Against which polar histogram the current one is compared (eq. 6)."""

    previous = "previous"  # the paper: the previous scan's polar histogram H(k-1)
    # switchable change: the polar histogram of the local grid the map predicts for the same readings
    # (each cone ray cast from the estimated pose), so both histograms carry the same sonar distortion
    map = "map"


class TrackingReference(StrEnum):
    """Which expected histograms a tracked hypothesis is matched against."""

    node = "node"  # the nearest node of the hybrid map (§2, §4)
    raycast = "raycast"  # visibility ray cast from the predicted position (switchable change)


class TopicsConfig(_Model):
    """Input topic names (defaults from DESIGN.md)."""

    sonar: str = "/sonar/range"
    laser: str = "/scan"
    odom: str = "/odom"
    compass: str = "/compass/heading"
    tf_static: str = "/tf_static"
    map: str = "/map"


class SensorConfig(_Model):
    """Sensor geometry used when the log has no ``/tf_static`` (or to override it)."""

    use_tf_static: bool = True
    # Pioneer 2DX ring (ARIA p2dx.p) as x [m], y [m], yaw [deg] in base_link, index = sonar_NN
    sonar_mounts: list[tuple[float, float, float]] = Field(
        default_factory=lambda: [
            (0.069, 0.136, 90.0),
            (0.114, 0.119, 50.0),
            (0.148, 0.078, 30.0),
            (0.166, 0.027, 10.0),
            (0.166, -0.027, -10.0),
            (0.148, -0.078, -30.0),
            (0.114, -0.119, -50.0),
            (0.069, -0.136, -90.0),
            (-0.157, -0.136, -90.0),
            (-0.203, -0.119, -130.0),
            (-0.237, -0.078, -150.0),
            (-0.255, -0.027, -170.0),
            (-0.255, 0.027, 170.0),
            (-0.237, 0.078, 150.0),
            (-0.203, 0.119, 130.0),
            (-0.157, 0.136, 90.0),
        ]
    )
    # used when a Range message carries field_of_view <= 0 / max_range <= 0
    sonar_beam_width_deg: Annotated[float, Field(gt=0, lt=180)] = 30.0
    sonar_range_max_m: PosFloat = 5.0
    laser_mount: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x [m], y [m], yaw [deg] in base_link
    laser_beam_width_deg: Annotated[float, Field(gt=0, lt=30)] = 1.0  # each laser beam is a narrow cone


class LocalGridConfig(_Model):
    """§2: the local occupancy grid (60 x 60 cells of 10 cm in the paper)."""

    size_cells: Annotated[int, Field(ge=10, le=400)] = 60
    resolution_m: PosFloat = 0.1
    # readings accumulated (with odometry) into one local grid; 24 = 1.5 ring cycles of 16 sonars
    # (paper_office, 20 seeds: 16 / 24 / 32 / 48 / 64 swept, docs/localizer.md)
    window_readings: Annotated[int, Field(ge=1, le=4096)] = 24
    # sonar: and every reading of the last window_s seconds, for a ring that fires faster than the simulated
    # Pioneer's 25 readings/s (24 readings span about 1 s there; the 8 pseudo-sonars of a 5 Hz laser give 40
    # readings/s); 0: window_readings alone. Held lock within 30 m on 20 windows of each recorded log
    # (Intel / Freiburg 079): 12 / 15 of 20 with 24 readings, 16 / 19 with 1.0 s; simulated, seeds 11-30:
    # paper_office_nocompass within 15 m 3 -> 10 of 20, intel_lab 15 -> 18, kidnapping recovered within
    # 25 m 8 -> 10 (docs/localizer.md, "Real logs")
    window_s: Annotated[float, Field(ge=0, le=60)] = 1.0
    # laser beams: 360 = 2 Intel scans of 180 (with the true heading about the same ranking of the true node
    # as 720 beams, measured with a loader of our own in development; half the cost)
    window_readings_laser: Annotated[int, Field(ge=1, le=100000)] = 360
    window_max_age_s: PeriodS = 4.0  # readings older than this are dropped from the window
    # auto (compass where it passes the innovation gate, the estimate where not) beat both others on the
    # real simulator (docs/localizer.md): within 15 m paper_office 20/20 (estimate 16/20, compass 20/20),
    # magnetic_disturbance 20/20 (16/20, 0/20), kidnapping 20/20 (18/20, 20/20), recovered 20/20.
    heading_source: HeadingSource = HeadingSource.auto
    # heading_source auto: the compass is used while |wrap(compass - theta_bar)| <= this [deg] (the
    # innovation gate against eq. 7's prediction). Swept 4 / 6 / 8 / 10 deg: 4 lost paper_office seeds
    # (19/20 within 15 m), 10 lost magnetic_disturbance (9/10); 6 and 8 met every scenario, 6 has margin
    # to both sides.
    compass_gate_deg: PosFloat = 6.0
    arc_thickness_m: PosFloat = 0.1  # the occupied arc of the inverse sonar model spans range +- half this
    logodds_occupied: PosFloat = 1.0  # evidence added to a cell on the arc
    logodds_free: PosFloat = 0.4  # evidence removed from a cell inside the cone
    occupied_threshold: PosFloat = 0.5  # cell state O if log-odds >= this
    free_threshold: PosFloat = 0.3  # cell state E if log-odds <= -this; otherwise (or unseen) U
    # A reading without echo (>= range max or +inf) marks its cone free up to this range [m]; 0 ignores it.
    no_echo_free_m: NonNegFloat = 0.0


class HybridMapConfig(_Model):
    """§2/§4: topological nodes over free space, each with the x/y histograms expected there."""

    node_spacing_m: PosFloat = 0.5
    node_clearance_m: NonNegFloat = 0.25  # nodes only where the robot body fits (Pioneer radius)
    visibility_rays: Annotated[int, Field(ge=16, le=8192)] = 720  # rays cast from each node
    # range of the visibility model [m]; None = the sonar's maximum range from the log / sensor config
    range_max_m: PosFloat | None = None
    # histogram padding [cells]: the largest translation any match may use (global or tracking)
    pad_cells: Annotated[int, Field(ge=1, le=100)] = 30
    # O (occupied) and E (free) counted for each cell the map does not know but the visibility model
    # reaches (through a door into a room the map never saw): 0, 0 = the paper's (nothing to match
    # there); p, 1 - p = the expected count of a cell occupied with probability p; 1, 1 = whatever the
    # sensor saw (hybrid_map.py)
    unknown_credit_occupied: Prob = 0.0
    unknown_credit_free: Prob = 0.0
    # visibility rays pass through cells the map does not know (counted as unknown within reach, W) and
    # see the known cells beyond; false = an unknown cell stops a ray (hybrid_map.py)
    through_unknown: bool = False
    cache: bool = True  # cache the built map under $HISTLOC_CACHE (default ~/.cache/histloc)

    @model_validator(mode="after")
    def _check(self) -> HybridMapConfig:
        if (self.unknown_credit_occupied or self.unknown_credit_free) and not self.through_unknown:
            # without it no ray reaches an unknown cell, and a credit would silently do nothing
            raise ValueError("hybrid_map.unknown_credit_* need hybrid_map.through_unknown: true")
        return self


class MatchConfig(_Model):
    """Eq. 1-2: histogram matching."""

    # SCALE of eq. 1; None = 1 / (max channel weight x size_cells^2), so that a perfect match scores <= 1
    scale: PosFloat | None = None
    # translations searched around every node in the global step [cells]; 0.5 m spacing -> +-2.5 cells
    # to the Voronoi border plus margin for the approximation of the x/y split
    global_shift_cells: Annotated[int, Field(ge=0, le=100)] = 5
    # Integer weights of the O, E, U terms of eq. 1 (the paper: 1, 1, 1). Switchable change: U counted
    # with 0, because the unknown cells outnumber the rest and flatten the score over shifts (measured).
    channel_weights: tuple[int, int, int] = (1, 1, 0)
    # The same for a laser log. With the true heading (bench/sweep_recorded.py rank), the node nearest the
    # truth scored best of all nodes farther than 2 m in 44 % (Intel) / 17 % (Freiburg 079) of the updates
    # with (1, 1, 0), 59 % / 29 % with (1, 0, 0): a laser's free cells, dense out to the grid's edge, agree
    # with the visibility model less well than its end points do.
    channel_weights_laser: tuple[int, int, int] = (1, 0, 0)
    # L = (M_x* M_y*)^exponent: exponent 1 is eq. 2 as written
    likelihood_exponent: PosFloat = 8.0
    subcell: bool = True  # parabolic interpolation of the best shift (sub-cell offset)
    # Tracking compares against the histograms of the nearest node (the paper's hybrid map), or
    # (switchable change) against histograms ray cast from the predicted position itself, which removes
    # the viewpoint error of the node lattice (docs/localizer.md has the measurement).
    tracking_reference: TrackingReference = TrackingReference.node


class ImmModelConfig(_Model):
    """One motion model of the IMM: odometry displacement plus white noise growing with travel."""

    name: str
    sigma_floor_m: NonNegFloat  # per update, even standing still
    sigma_per_m: NonNegFloat  # per metre travelled


class ImmConfig(_Model):
    """Bar-Shalom's IMM per hypothesis (§1, §4)."""

    models: list[ImmModelConfig] = Field(
        default_factory=lambda: [
            ImmModelConfig(name="odometry", sigma_floor_m=0.005, sigma_per_m=0.03),
            ImmModelConfig(name="slip", sigma_floor_m=0.05, sigma_per_m=0.25),
        ],
        min_length=2,
    )
    p_stay: OpenProb = 0.95  # Markov chain: probability of staying in the same model per update
    measurement_sigma_m: Sigma = 0.08  # smallest std of the position a histogram match gives
    # per axis, the std is widened to the Laplace approximation of the likelihood around the best shift
    # (flat score curve = ambiguous along that axis, e.g. along a corridor); capped here
    laplace_noise: bool = True
    # ... and to the spread of the likelihood over the validation window about the best shift, up to this
    # std [m] (0 = off): a curve with a sharp local peak among shifts nearly as good is as unsure as it is
    # wide (a corridor seen along its length, a wall at a slant to the map's axes); for sonar logs, and for
    # laser logs (whose 2-D fit tracks) separately. docs/localizer.md, "The match's spread as its noise".
    spread_sigma_max_m: NonNegFloat = 0.0
    spread_sigma_max_m_laser: NonNegFloat = 0.0
    # ... only for a track once it has been reported sure (level OK); a new track's matches move it as before
    spread_sure_only: bool = False
    # With the spread on: level WARN while the matches' pull on the tracked position (match minus estimate,
    # smoothed with weight 0.3 per update) is longer than this [m]: the estimate keeps its odometry, but it
    # does not claim to be sure while the evidence puts the robot elsewhere. None = off.
    spread_pull_unsure_m: PosFloat | None = None
    measurement_sigma_max_m: Sigma = 1.0
    initial_sigma_m: Sigma = 0.3  # std of a new hypothesis drawn from a node match


class HypothesesConfig(_Model):
    """§4: probabilities over hypotheses, pruning, uniqueness."""

    max_hypotheses: Annotated[int, Field(ge=1, le=1000)] = 30
    candidates_per_global_step: Annotated[int, Field(ge=1, le=1000)] = 20  # new ones drawn per global step
    candidate_separation_m: PosFloat = 1.0  # non-maximum suppression among new candidates
    init_prior_weight: OpenProb = 0.05  # mixture weight of the initialization prior (vs. temporal prior)
    gamma_factor: Annotated[float, Field(gt=0, lt=1)] = 0.05  # gamma = gamma_factor * mean P(h_j)
    merge_distance_m: PosFloat = 0.4
    # Robust likelihood: per update, a hypothesis's log-likelihood is floored at the best one's minus this
    # [nats] (an outlier mixture; the windows of consecutive updates share 2/3 of their readings, so one
    # bad window counts three times). None = eq. 2 unbounded. Chosen by the sweep (docs/localizer.md).
    max_loglik_drop: PosFloat | None = 2.0
    unique_probability: OpenProb = 0.9  # the pose is "uniquely determined" once max P exceeds this ...
    unique_updates: Annotated[int, Field(ge=1)] = 10  # ... for this many updates in a row
    unique_min_travel_m: NonNegFloat = 5.0  # and the robot has travelled this far since the global start
    # "Unique" must mean the best hypothesis beat the alternatives a fresh global search offers, not that
    # the others were pruned. While only one hypothesis is alive, an update counts towards
    # ``unique_updates`` only if its eq. 2 log-likelihood is at least that of the best node of the same
    # update's global step farther than ``challenger_distance_m`` from it, plus this margin [nats]
    # (None = the old rule: a lone hypothesis counts like any other). Measured (docs/localizer.md).
    lone_challenger_margin_nats: float | None = -0.3
    challenger_distance_m: PosFloat = 2.0
    # Nodes the initialization prior spreads its mass over (eq. of the mixture: eps L / N). None = all
    # nodes of the hybrid map (a uniform prior over the map); a smaller N lets the fresh candidates of a
    # global step compete with an incumbent that has no evidence over them. Swept (docs/localizer.md).
    init_prior_nodes: Annotated[int, Field(ge=1)] | None = None
    # Re-entering the global search after the tracked hypothesis failed its gate (kidnapping): the old
    # hypothesis keeps no prior advantage; it competes with the fresh candidates on its likelihood only.
    restart_on_fail: bool = False


class GatingConfig(_Model):
    """Soft gating (§1, §4)."""

    gate_chi2: PosFloat = 9.21  # validation region: Mahalanobis d^2 <= this (99 % for 2 dof)
    max_gate_cells: Annotated[int, Field(ge=1, le=100)] = 8  # half-size cap of the search cube P [cells]
    min_gate_cells: Annotated[int, Field(ge=1, le=100)] = 2
    # A tracked match is infeasible when its score falls below feasible_ratio x its running mean ...
    feasible_ratio: OpenProb = 0.6
    feasible_mean_updates: Annotated[int, Field(ge=1)] = 20  # running-mean length [updates]
    fail_updates: Annotated[int, Field(ge=1)] = 8  # ... this many updates in a row -> global search again
    redraw_attempts: Annotated[int, Field(ge=0, le=100)] = 3  # soft-gating redraws per update
    # A missed gate (histogram or 2-D fit) does not count toward fail_updates while the odometry has moved
    # less than this since the last feasible update [m]: standing or creeping (a person in the way, a turn
    # on the spot) the tracked position cannot have become wrong by much. 0 = every miss counts (the
    # paper's rule; the default). Opt-in: 0.3 m removed 77 of paper_office_changes' 89 false alarms (seeds
    # 1-40) but cost the no-compass office convergence and honesty on the Intel pseudo-sonar windows
    # (docs/localizer.md, "Misses while the robot hardly moves").
    fail_travel_m: NonNegFloat = 0.0
    # Leaving the track needs evidence that the robot is elsewhere: when the gate has failed fail_updates
    # times, a global step is run, and the track is kept (a false alarm; the monitor restarts) while the
    # tracked position's eq. 2 log-likelihood is at least the best node's farther than
    # hypotheses.challenger_distance_m plus this margin [nats]. None = the paper's rule (leave at once).
    # paper_office / kidnapping seeds 1-10 (bench/sweep_localize.py): -3 nats instead of 0 kept the
    # convergence and RMSE figures and made paper_office's replay 17 % faster (fewer needless global
    # searches in the twin-office corridor), but kept wrong tracks longer (kidnapping's worst time
    # confidently wrong 23 -> 28 s; a kidnap test and the no-compass smoke tests failed with it); -6 nats
    # lost a kidnap recovery (9/10, 109 s confidently wrong). Honest confidence first: 0.
    exit_challenger_margin_nats: float | None = 0.0
    # While tracking, every challenge_every updates the tracked position's eq. 2 log-likelihood is compared
    # with the best node of a global step farther than hypotheses.challenger_distance_m; the margins are
    # smoothed (exponential, weight challenge_alpha for the newest). Below challenge_unsure_nats the level
    # is WARN (the localizer does not claim to be sure); below challenge_exit_nats challenge_exit_checks
    # times in a row the track is left. Measured on the Intel log with the true heading
    # (bench/sweep_recorded.py margin): smoothed margin (every 8th update) at the true pose median -0.2,
    # 5th percentile -6.7 nats; 1 m off median -5.1 (95th percentile -1.0), 2 m off -11.0 (-5.3). Every 8th
    # update with a weight of 0.7: on 150 s Intel windows from 10 start times (bench/sweep_recorded.py
    # windows) the longest time at level OK while > 1 m off was 34 s (every 3rd update, weight 0.5: 33 s;
    # off: 42 s), the other figures equal, at a third of every-3rd's cost (a global step costs 2-5
    # tracking updates on a 1000-3000-node map). 0 = off.
    challenge_every: Annotated[int, Field(ge=0)] = 8
    challenge_alpha: OpenProb = 0.7
    challenge_unsure_nats: float = -3.0
    challenge_exit_nats: float = -10.0
    challenge_exit_checks: Annotated[int, Field(ge=1)] = 3


class OrientationConfig(_Model):
    """§3: OVT, polar threshold, chi^2 comparison and eq. 7-8."""

    method: OrientationMethod = OrientationMethod.ovt
    reference: PolarReference = PolarReference.map
    # alpha = 360 / sectors degrees (paper: 1 deg). Only 360 for now: the log's polar-histogram topic carries
    # 360 sectors, and any other count failed when the estimates were written (issue 11, found by the fuzz
    # suite); widen this again together with the writer.
    sectors: Annotated[int, Field(ge=360, le=360)] = 360
    mean_threshold: bool = True  # §3.2: remove vectors shorter than the per-scan mean
    max_shift_deg: Annotated[float, Field(gt=0, le=180)] = 10.0  # circular shifts searched around 0
    tie_tolerance: NonNegFloat = 1e-9  # chi^2 values within this (relative) count as equal minima
    k: OpenProb = 0.95  # K of eq. 8 (0.5 / 0.7 / 0.9 / 0.95 measured: docs/localizer.md)
    cone_rays: Annotated[int, Field(ge=1, le=64)] = 5  # rays per cone when the map predicts a reading
    cone_rays_laser: Annotated[int, Field(ge=1, le=64)] = 1  # the same for a laser beam (narrow)
    min_occupied_cells: Annotated[int, Field(ge=1)] = 20  # fewer occupied cells -> no correction
    # on re-entering the global search, the compass re-initializes theta_hat if they differ by more than
    # this (a kidnap turns the robot too; a false alarm should not cost the OVT's accuracy)
    reinit_deg: NonNegFloat = 20.0
    # While searching globally, a compass that differs from theta_hat by more than reinit_deg with an offset
    # steady (each within reinit_spread_deg of the stretch's running mean) over reinit_travel_m of travel
    # re-initializes theta_hat to theta_hat + that mean (a kidnap
    # during the global search turns the robot without any gate failure). None = off. Longer than the
    # > 20 deg stretch of the strongest disturbance in magnetic_disturbance.yaml (60 deg, sigma 2 m:
    # about 6 m across, over which its deflection changes by far more than the spread). Swept in
    # docs/localizer.md.
    reinit_travel_m: PosFloat | None = 6.0
    reinit_spread_deg: PosFloat = 10.0  # about 3.5 sigma of the compass noise (2.5-3 deg RMSE measured)
    # A compass refused by its gate over this much travel of a holding track is biased for a stretch (the
    # track's heading is right, the compass is not: a kidnap loses the track within a few updates): until it
    # agrees again neither re-initialization above uses it (scenarios/compass_bias.yaml). None = off.
    distrust_travel_m: PosFloat | None = 3.0
    rebuild_grid_deg: NonNegFloat = 0.5  # rebuild the local grid with theta_hat when it moved this much
    # Odometry's systematic heading drift per metre of travel (unequal wheel diameters: a real log's raw
    # odometry drifts 1-3 deg/m, `bench/sweep_recorded.py drift`), learnt and added to eq. 7 (None: off, the
    # paper's eq. 7). Each heading correction (theta_hat after eq. 8 minus eq. 7's prediction) moves the
    # drift by correction / L, an integral term: a constant drift leaves no steady heading error (with eq. 8's
    # K = 0.95 alone the heading lags drift x K / (1 - K), 19 updates' worth: 5-6 deg on the Intel sonar
    # windows even with the true heading as the compass). L starts at drift_travel_m and grows with the
    # travel learnt from up to drift_travel_max_m (None: fixed), so the estimate settles to a long average.
    # Learnt only from a track at level OK (the update before) and, with drift_from_compass, from an
    # accepted compass while searching; from updates that travel at least drift_min_step_m and correct by
    # at most drift_max_correction_deg (not a re-initialization); bounded by drift_max_deg_per_m.
    # docs/localizer.md "Odometry drift" has the measurements behind the defaults. drift_with_fit: learn it
    # also where the 2-D fit of the end points measures the tracked heading every update (fit.mode on, or
    # auto on a laser log); off, as the fit needs no drift term and a stretch that fits poorly carried the
    # learnt drift, and with it the heading, off (docs/localizer.md "Drift learning and the laser fit").
    drift_travel_m: PosFloat | None = 10.0
    drift_with_fit: bool = False
    drift_travel_max_m: PosFloat | None = 50.0
    drift_from_compass: bool = True
    drift_min_step_m: NonNegFloat = 0.02
    drift_max_correction_deg: PosFloat = 5.0
    drift_max_deg_per_m: NonNegFloat = 5.0
    # orientation uncertainty (for the output covariance): odometry drift and the spread of Theta_M
    sigma_per_rad: NonNegFloat = 0.03  # std of the heading increment per radian turned
    sigma_per_m: NonNegFloat = 0.005  # std [rad] per metre travelled
    theta_m_sigma_deg: Sigma = 2.0  # std of one Theta_M


class StructureMode(StrEnum):
    """When the heading comes from the building's structure (:mod:`histloc_cli.localize.structure`)."""

    auto = "auto"  # when the log has no compass topic (or it carries no message)
    on = "on"  # always, instead of the compass
    off = "off"  # never: without a compass the heading starts from the odometry yaw (the paper's setting)


class StructureConfig(_Model):
    """Heading without a compass: wall directions of the recent readings against the map's (angle
    histograms), and heading hypotheses for what the map's symmetry leaves open (docs/localizer.md,
    "Heading without a compass")."""

    mode: StructureMode = StructureMode.auto
    # echo end points of the last window_s seconds (at most max_points, evenly thinned) within max_range_m of
    # the sensor; point pairs pair_min_m..pair_max_m apart give the directions
    window_s: PosFloat = 2.0
    max_points: Annotated[int, Field(ge=10, le=5000)] = 400  # the pair count grows with its square
    max_range_m: PosFloat = 8.0
    pair_min_m: PosFloat = 0.3
    pair_max_m: PosFloat = 1.5
    smooth_deg: NonNegFloat = 1.0  # Gaussian smoothing of both angle histograms
    min_pairs: Annotated[int, Field(ge=1)] = 100  # fewer pairs: no structural reading this update
    # correlation peaks kept as candidate rotations (relative to the strongest); each gives two headings
    peak_ratio: Annotated[float, Field(gt=0, le=1)] = 0.5
    max_peaks: Annotated[int, Field(ge=1, le=8)] = 4
    # the structural heading nearest theta_bar is used (like a compass) only within this gate [deg]
    gate_deg: PosFloat = 8.0
    # while searching globally a heading hypothesis follows its nearest structural heading within this wider
    # gate (an early reading from few walls may be off by 10-20 deg; a tracked heading must not jump)
    search_gate_deg: PosFloat = 30.0
    # a heading hypothesis whose track was lost searches with this gate instead (None: search_gate_deg): its
    # heading was right a moment ago, and the stretch that made the track fail is often one whose walls give
    # wrong structural headings (Intel pseudo-sonar, log 369-412 s: every candidate 20-55 deg off the truth
    # for 40 s while the robot drove straight; with the wide gate the lost hypothesis followed them 45 deg
    # off within 12 s and the place was lost). The other headings have hypotheses of their own.
    lost_search_gate_deg: PosFloat | None = 8.0
    # the heading hypotheses made when such a track is lost share this weight, and the lost one keeps the
    # rest: eq. 1's initialization prior epsilon, for the heading (None: all at equal weight, so the lost
    # heading starts at 1 / (n + 1), and a far place of another heading often outweighed it for seconds)
    lost_new_weight: OpenProb | None = 0.05
    # the accepted structural heading is the measurement of eq. 8 with this K (theta = reading +
    # K (theta_bar - reading)), in every mode; the OVT then refines it while tracking. paper_office without
    # a compass, seeds 1-6 (bench/sweep_localize.py): K 0.7 converged 4/6 (RMSE after convergence median
    # 0.24 m), K 0.9 5/6 (0.17 m); gate 5 deg instead of 8: 2/6.
    k: OpenProb = 0.9
    # while tracking, a histogram filter over the heading instead of eq. 8 (heading_filter.py): a belief over
    # +-filter_half_deg around theta_bar, blurred each update by eq. 7's variance plus filter_process_deg,
    # times three readings: the likelihood of the window's end points at the tracked position for every
    # heading (filter_evidence_weight x their mean log-likelihood in the field the heading hypotheses are
    # weighed in), every structural candidate (std filter_sigma_deg, weighted by its peak's strength) and
    # the OVT's Theta_M (std filter_ovt_sigma_deg); the last two with the outlier floor filter_floor (None:
    # not used). Pseudo-sonar, 40 windows per log, and paper_office_nocompass seeds 1-20: docs/localizer.md
    # "Heading filter" (false: the paper's eq. 8 with k above)
    filter: bool = True
    filter_half_deg: Annotated[float, Field(ge=2, le=60)] = 20.0
    filter_step_deg: Annotated[float, Field(ge=0.05, le=5)] = 0.5
    filter_evidence_weight: PosFloat = 10.0
    filter_process_deg: NonNegFloat = 0.3
    filter_sigma_deg: PosFloat | None = 4.0
    filter_ovt_sigma_deg: PosFloat | None = 4.0
    filter_floor: OpenProb = 0.1
    # heading hypotheses: one per candidate heading while searching globally; their probabilities are
    # floored at this (a heading the structure offers is never dropped while the search goes on)
    branch_min_probability: OpenProb = 1e-3
    # a candidate heading within branch_separation_deg of an existing heading hypothesis makes none of its
    # own. A window's walls often give two peaks 10-20 deg apart, the stronger one the wrong one (a wing of
    # the building turned against the rest, the sonar cone's bent lines); at 20 deg the simulated Intel lab
    # without a compass kept only the stronger and locked a quarter turn off in 6 of 10 seeds (10 deg: 0 of
    # 10; docs/localizer.md, "Heading hypotheses: close peaks, twins merged")
    branch_separation_deg: Annotated[float, Field(gt=0, le=90)] = 10.0
    # searching, each heading hypothesis follows its nearest structural heading, so two can come to the same
    # one: within branch_merge_deg [deg] they are merged (the more probable stays, with both weights; None:
    # never). Unmerged, copies split one heading's probability and the uniqueness test never passed
    # (Freiburg 079 pseudo-sonar window at 551 s: no lock in 300 s with three copies at 0.35 / 0.22 / 0.42)
    branch_merge_deg: Annotated[float, Field(gt=0, le=10)] | None = 1.0
    # The heading hypotheses are weighed by the end points of the window's echoes placed along each one's
    # heading at its hypotheses (likelihood field, Probabilistic Robotics Table 6.3: z_hit exp(-d^2 / 2
    # sigma^2) + z_rand / z_max, d the distance to the nearest occupied map cell), not by eq. 2: the x/y
    # histograms of a rotated grid are smeared, not worse, so eq. 2 hardly tells headings apart (measured:
    # on paper_office without a compass a 33 deg-off heading outweighed the true one for 100 s). Up to
    # evidence_beams end points per update; their mean log-likelihood counts evidence_weight times (the
    # windows of consecutive updates overlap, so the beams are not independent).
    evidence_beams: Annotated[int, Field(ge=1, le=1000)] = 60
    evidence_weight: PosFloat = 10.0
    evidence_sigma_m: PosFloat = 0.2
    evidence_z_hit: OpenProb = 0.9


class FitMode(StrEnum):
    """When the end points are fitted to the map around each hypothesis (:mod:`scan_fit`)."""

    # on for laser logs, monitor for sonar logs (a sonar's end point is the nearest echo of a wide cone: as
    # evidence and measurement the fit made the simulated sonar scenarios with a compass worse,
    # docs/localizer.md)
    auto = "auto"
    on = "on"
    # the fit judges the tracked estimate only: level WARN while it fits below monitor_unsure_score, and
    # missed histogram gates are a false alarm while it fits above it
    monitor = "monitor"
    off = "off"  # the paper's method: eq. 1-2 alone


#: the most poses one search box of the 2-D fit may hold (FitConfig)
MAX_FIT_POSES = 100_000


class FitConfig(_Model):
    """The 2-D fit of the window's end points to the map around each hypothesis: evidence for the
    hypothesis, a position measurement, and while tracking a heading measurement (a departure from the paper;
    docs/localizer.md "Real logs" has the measurements behind the defaults)."""

    mode: FitMode = FitMode.auto
    beams: Annotated[int, Field(ge=1, le=2000)] = 120  # end points per update, evenly thinned
    # likelihood field: z_hit exp(-d^2 / 2 sigma^2) + z_rand / z_max, d capped at max_dist_m
    sigma_m: PosFloat = 0.1
    max_dist_m: PosFloat = 1.0
    z_hit: OpenProb = 0.9
    # the mean log-likelihood counts weight times in a hypothesis's log-likelihood per update (consecutive
    # windows overlap: the end points are not independent)
    weight: NonNegFloat = 10.0
    # the fitted position is a Kalman update of the IMM with this std per axis [m]
    sigma_xy_m: Sigma = 0.05
    # while tracking, the fitted rotation is Theta_M of eq. 8 with this K (1: the heading is not corrected)
    k_heading: Annotated[float, Field(gt=0, le=1)] = 0.7
    # while tracking: a fit whose geometric-mean likelihood per end point falls below feasible_ratio x its
    # running mean fail_updates times in a row loses the track (as gating.* for the histogram match)
    feasible_ratio: Annotated[float, Field(gt=0, lt=1)] = 0.5
    fail_updates: Annotated[int, Field(ge=1, le=1000)] = 8
    # each radian turned counts this many metres towards hypotheses.unique_min_travel_m (a laser turning on
    # the spot sees new walls as it would driving)
    turn_travel_m_per_rad: NonNegFloat = 2.0
    # level WARN while the tracked pose's fit (geometric-mean likelihood per end point) is below this. On
    # the Intel and Freiburg 079 windows (300 s, 10 starts each) the tracked estimates more than 1 m off
    # scored below 0.3 in 99 % / 64 % of updates, those within 0.5 m in 2.0 % / 0.5 % (docs/localizer.md)
    unsure_score: Prob = 0.3
    # fit.mode monitor (sonar; its end points fit less well even at the true pose): level WARN below
    # monitor_unsure_score; missed histogram gates are a false alarm while the fit is at least
    # monitor_hold_score. Simulated (fr079_sim, paper_office, kidnapping, intel_lab, seeds 1-5, tracks never
    # left): below 0.1 0.2 % of the tracked estimates within 0.5 m and 84 % of those more than 1 m off;
    # below 0.15 8 % and 95 %; below 0.2 32 % and 98 % (docs/localizer.md has the trade-off per threshold)
    monitor_unsure_score: Prob = 0.15
    monitor_hold_score: Prob = 0.2
    # ... lowered, once the log's reference exists (the median fit score of its last
    # monitor_reference_updates tracked estimates at level OK, at least monitor_reference_min of them), to
    # monitor_hold_ratio x the reference (None: monitor_hold_score throughout). The fit of a correct track
    # depends on the sensor: at missed gates its 10th percentile is 0.17 on the simulated ring, 0.36 on the
    # pseudo-sonars, against the reference 0.67-0.79 on both. The bound is never raised: wrong tracks on the
    # pseudo-sonars reach 0.8 of theirs, and raising it there (0.6 x 0.45) put Freiburg 079 more than 1 m
    # off after the lock 14.8 % of the time instead of 10.5 % (40 windows; docs/localizer.md "Fit reference")
    monitor_hold_ratio: Annotated[float, Field(gt=0, le=2)] | None = 0.6
    # below that bound, missed gates are still a false alarm while the tracked pose's fit beats every far
    # place of a fresh global step by at least monitor_hold_margin nats per end point (None: not asked), if
    # its score is at least monitor_hold_margin_ratio x the reference (None: any score; no reference yet:
    # not asked). At missed gates under the bound, simulated correct tracks had margins -0.78..+0.73 and
    # scores 0.5-0.6 x the reference, wrong ones -2.44..-0.37; on the pseudo-sonars wrong ones reached +0.48
    # below 0.4 x the reference (docs/localizer.md, "Fit margin at missed gates")
    monitor_hold_margin: float | None = 0.0
    monitor_hold_margin_ratio: Annotated[float, Field(gt=0, le=2)] | None = 0.5
    monitor_reference_updates: Annotated[int, Field(ge=1, le=100000)] = 1000
    # the reference counts from monitor_reference_min scores: 10 against 20 on seeds 1-20 of six compass
    # scenarios, correct tracks sent back to the search 54 -> 33 (paper_office_changes 55 -> 46), no time
    # at level OK while wrong added; 5 took them to 6, but a drifting track (paper_office_raw_odometry
    # seed 20, 1.7 m off along a corridor) was then held 12.8 s at level OK (docs/localizer.md, "Fit
    # reference")
    monitor_reference_min: Annotated[int, Field(ge=1, le=100000)] = 10
    # the level is also WARN below monitor_unsure_ratio x the reference (None: the absolute bounds only).
    # Pseudo-sonar, 40 windows per log: level OK while more than 1 m off Intel 178 -> 163 s, Freiburg 079
    # 120 -> 71 s in all; the estimates within 0.5 m at level OK 0.79 -> 0.74 and 0.80 -> 0.73 (0.7: 146 /
    # 52 s, 0.67 / 0.66). The odometry drift and the reference learn from the level before this rule
    monitor_unsure_ratio: Annotated[float, Field(gt=0, le=2)] | None = 0.6
    # the level's bound on a sonar log without a compass, where the heading is the weak part: stricter
    monitor_unsure_score_no_compass: Prob = 0.2
    # fit.mode monitor, at each challenge (gating.challenge_every): the tracked pose's mean log-likelihood per
    # end point minus that of the best place farther than hypotheses.challenger_distance_m among the global
    # step's top_nodes (each fitted), smoothed with monitor_margin_alpha (weight of the newest). Level WARN
    # while it is below the bound, and until it was first measured; None: not used. Without a compass the
    # bound is 0 (the tracked place must fit at least as well as any far one): on the pseudo-sonar windows
    # (10 per log, 24-reading window) the time at level OK while more than 1 m off fell from 252 / 110 s
    # to 94 / 32 s in all, the share of the estimates within 0.5 m at level OK from 0.60 / 0.88 to
    # 0.50 / 0.73. With a compass (monitor_margin_unsure) it holds over the first monitor_margin_track_m
    # of each track only (None: all of it): a new lock proves itself against the far places, and an old one
    # is not held to it (in the simulated office, whose rooms are alike, it cut the share of right
    # estimates at level OK from 0.75 to 0.34 held over whole tracks). Seeds 1-10: kidnapping at level OK
    # while more than 1 m off 20 s at most (67 s in all) -> 3.2 s (7.7 s); that share 0.82 -> 0.73 on
    # paper_office, 0.81 -> 0.67 on kidnapping, 0.84 -> 0.75 on magnetic_disturbance (docs/localizer.md)
    monitor_margin_alpha: OpenProb = 0.3
    monitor_margin_unsure: float | None = 0.0
    monitor_margin_track_m: PosFloat | None = 10.0
    # with a compass, the reported level only (the drift and the reference learn from the level before it):
    # over the same first monitor_margin_track_m of a track, WARN also while the smoothed margin is below
    # this (None: no rule): a far place that nearly ties (a twin office along a corridor) keeps a new track
    # WARN. Seeds 1-40: fr079_sim at level OK while more than 1 m off 28.2 s in all (20.2 s longest) ->
    # 6.1 s (3.2 s), kidnapping 29.1 -> 25.6 s; right estimates at level OK 0.73 -> 0.71 (paper_office),
    # 0.62 -> 0.59 (kidnapping), 0.89 (fr079_sim) unchanged; 0.1: 10.6 s; 0.2: 6.1 s, 0.71 / 0.57. As the
    # bound of the learning rule above instead (monitor_margin_unsure 0.1 / 0.15): fr079_sim 2.2 / 0 s, but
    # more correct tracks sent back to the search (paper_office 15 -> 19 / 22) and paper_office_raw_odometry
    # converged 18 -> 17 / 15 of 20 (docs/localizer.md "A new track that a far place nearly ties")
    monitor_margin_unsure_level: float | None = 0.15
    # the same without a compass, over the first monitor_margin_track_m of a track (None: no rule).
    # paper_office_nocompass seeds 1-40: level OK while more than 1 m off 6.7 -> 1.0 s in all (seed 30
    # tracked the office next door, 3 m off), right estimates at level OK 0.36 unchanged; 0.05: 2.9 s; 0.3:
    # 1.0 s. 40 windows per log: pseudo-sonar 0 / 1 s before and after, estimates within 0.5 m at level OK
    # 0.58 -> 0.57 (Intel), 0.69 -> 0.68 (Freiburg 079); laser 0 s, 0.84 and 0.94 unchanged
    monitor_margin_unsure_level_no_compass: float | None = 0.15
    # with a compass, the reported level only: beyond a track's first monitor_margin_track_m, a track never
    # reported sure yet is WARN while its smoothed margin is below this (None: no rule). Seeds 1-40, 0.05:
    # level OK while more than 1 m off kidnapping 25.6 -> 8.3 s, fr079_sim 6.1 -> 0 s; but right estimates
    # at level OK paper_office 0.71 -> 0.64, compass_bias 0.72 -> 0.61, paper_office_changes 0.55 -> 0.45,
    # paper_office_raw_odometry (1-20) 0.72 -> 0.58: an opt-in (docs/localizer.md, "A new track that a far
    # place nearly ties")
    monitor_margin_level_until_sure: float | None = None
    # fit.mode on (a laser log): the same new-track rule, from the fitted top nodes of the challenge's global
    # step: over the first laser_margin_track_m of a track the level is WARN until the smoothed margin per
    # end point over the best far place is at least laser_margin_unsure (None: not used). The level only.
    # 40 laser windows per log: level OK while more than 1 m off Intel 19 -> 12 s in all (longest 6 -> 4
    # s), Freiburg 079 1 -> 0 s; estimates within 0.5 m at level OK 0.91 -> 0.90 and 0.98 -> 0.97; bounds
    # 0.1 and 0.2, or over 20 m, the same 12 s (docs/localizer.md "A new laser track against far places")
    laser_margin_unsure: float | None = 0.0
    laser_margin_track_m: PosFloat | None = 10.0
    # with a compass, after monitor_margin_track_m of a track: the reported level is WARN while the smoothed
    # margin is below this (None: no bound; an old track is not held to beat every far place, only not to
    # lose to one clearly). The level only: the drift and the reference learn from the level before it.
    # Seeds 1-20: kidnapping at level OK while more than 1 m off 38.4 s in all (20.5 s longest) -> 15.0 s
    # (5.4 s), fr079_sim 11.5 -> 8.0 s; right estimates at level OK on the paper's office 0.85 -> 0.74, on
    # intel_lab and fr079_sim 0.90 / 0.89 unchanged; -0.2: 11.8 s, 0.64; -0.4: 27.2 s, 0.82; 0 (the
    # new-track bound over whole tracks) 0.34 (docs/localizer.md "Fit margin of an old track")
    monitor_margin_unsure_after: float | None = -0.3
    monitor_margin_unsure_no_compass: float | None = 0.0
    # without a compass, the reported level only: WARN also while the tracked pose's smoothed margin over the
    # places farther than monitor_margin_near_m (nearer than the far places: a track drifting along a
    # corridor) is below monitor_margin_near_unsure (None: no rule). Pseudo-sonar, 40 windows per log: level
    # OK while more than 1 m off Intel 133 -> 118 s, Freiburg 079 73 -> 42 s in all (longest 12 -> 5 s), right
    # estimates at level OK 0.74 -> 0.72 and 0.74; 1 m: 120 / 59 s, 1.5 m: 129 / 59 s; simulated no change
    monitor_margin_near_m: PosFloat = 0.5
    monitor_margin_near_unsure: float | None = 0.0
    # fit.mode monitor without a compass, the reported level only: WARN until the robot has travelled this far
    # since the global search that found the track began (None: no rule). Pseudo-sonar, 40 windows per log:
    # level OK while more than 1 m off Intel 118 -> 79 s in all, Freiburg 079 14 -> 14 s; estimates within
    # 0.5 m at level OK 0.72 -> 0.63 and 0.74 -> 0.72 (15 m: 64 s / 14 s, 0.52 / 0.69); simulated without a
    # compass (seeds 1-20) none at level OK while wrong either way, that share 0.75 -> 0.74 (intel_lab) and
    # 0.38 -> 0.37 (paper_office) (docs/localizer.md "Travel before a sure track without a compass")
    monitor_ok_travel_m_no_compass: PosFloat | None = 10.0
    # without a compass (laser or sonar), the reported level only: WARN also until the robot has travelled
    # this far since the switch to tracking or the track's last jump (below) (None: no rule); the travel
    # above counts the search as well. 40 windows per log, level OK while more than 1 m off in all, with
    # jump_m 0.5: pseudo-sonar Intel 79 -> 11 s, Freiburg 079 14 -> 2 s (estimates within 0.5 m at level OK
    # 0.63 -> 0.60, 0.72 -> 0.70); laser Intel 12 -> 0 s (0.90 -> 0.84); 3 m without the jump rule: 69 s,
    # 10 s, 3 s; 6 m 61 s (0.57); simulated (seeds 1-20) no change but kidnapping 15.0 -> 9.9 s
    # (docs/localizer.md "A track's own travel, and jumps against the odometry"). The second holds where the
    # 2-D fit measures (fit.mode on: laser logs in auto), the first otherwise: 4 m instead of 3 m, over the
    # same 40 windows, pseudo-sonar Intel 3 -> 0 s, Freiburg 079 3 -> 1 s (0.59 -> 0.59, 0.70 -> 0.69),
    # laser 0 -> 0 s but 0.84 -> 0.81 on Intel
    ok_track_travel_m_no_compass: PosFloat | None = 4.0
    ok_track_travel_m_no_compass_laser: PosFloat | None = 3.0
    # a tracked position corrected against the odometry by more than jump_m within jump_window_s seconds
    # (their vector sum) jumped: the track counts as new again for the level rules (its travel restarts, so
    # the new-track margin rules and the travel above apply again; the estimates are unchanged). None: no
    # rule. 0.8 m: pseudo-sonar Intel 34 s, Freiburg 079 3 s (0.5 m: 11 s, 2 s)
    jump_m: PosFloat | None = 0.5
    jump_window_s: PosFloat = 3.0
    # after such a jump, the reported level only: WARN until the track has travelled this far since it (with
    # or without a compass; None: only the rules above). 40 windows per log, level OK while more than 1 m off:
    # pseudo-sonar Intel 11 -> 3 s in all (longest 8 -> 3 s), Freiburg 079 3 -> 3 s; estimates within 0.5 m
    # at level OK 0.60 -> 0.59, 0.71 -> 0.70 (10 m: 0.57, 0.68); laser 0 s either way; simulated unchanged
    jump_ok_travel_m: PosFloat | None = 6.0
    # fit.mode monitor without a compass: while tracking, the tracked pose's fitted rotation is Theta_M of
    # eq. 8 with this K where its fit is at least monitor_hold_score (1: off). Helps on the real pseudo-sonar
    # logs, hurts the simulated ones (docs/localizer.md "Odometry drift")
    monitor_k_heading_no_compass: Annotated[float, Field(gt=0, le=1)] = 1.0
    # the global step fits its top_nodes best nodes (eq. 1-2); new candidates and challengers come from them
    top_nodes: Annotated[int, Field(ge=1, le=10000)] = 40
    # search box around a hypothesis while searching globally, and the finer one while tracking
    search_half_m: NonNegFloat = 0.2
    search_step_m: PosFloat = 0.1
    search_half_deg: NonNegFloat = 3.0
    search_step_deg: PosFloat = 1.5
    track_half_m: NonNegFloat = 0.15
    track_step_m: PosFloat = 0.05
    track_half_deg: NonNegFloat = 6.0
    track_step_deg: PosFloat = 1.0
    # a tracked fit below feasible_ratio x its running mean is searched again in this wider box (every pose);
    # wide_half_m 0: no second search
    wide_half_m: NonNegFloat = 0.5
    wide_step_m: PosFloat = 0.1
    wide_half_deg: NonNegFloat = 6.0
    wide_step_deg: PosFloat = 2.0

    @model_validator(mode="after")
    def _reference(self) -> FitConfig:
        # a reference that needs more scores than it holds would never count, silently
        if self.monitor_reference_min > self.monitor_reference_updates:
            raise ValueError(
                f"monitor_reference_min ({self.monitor_reference_min}) must be at most "
                f"monitor_reference_updates ({self.monitor_reference_updates})"
            )
        return self

    @model_validator(mode="after")
    def _boxes(self) -> FitConfig:
        # every pose of a box is scored per hypothesis and update: a box of millions of poses (a step of a
        # micrometre) would hang the replay, so the count is bounded here, where the setting enters
        for name in ("search", "track", "wide"):
            half_m, step_m = getattr(self, f"{name}_half_m"), getattr(self, f"{name}_step_m")
            half_deg, step_deg = getattr(self, f"{name}_half_deg"), getattr(self, f"{name}_step_deg")
            poses = (2 * int(half_m // step_m) + 1) ** 2 * (2 * int(half_deg // step_deg) + 1)
            if poses > MAX_FIT_POSES:
                raise ValueError(
                    f"the {name} box has {poses} poses ({name}_half_m / {name}_step_m, "
                    f"{name}_half_deg / {name}_step_deg), expected at most {MAX_FIT_POSES}"
                )
        return self


class OutputConfig(_Model):
    belief_period_s: PeriodS = 1.0
    unsure_sigma_m: PosFloat = 0.5  # level WARN while the position std (largest axis) exceeds this
    snapshot_period_s: PeriodS = 5.0  # local grid and polar histogram snapshots (Fig. 1, 3)
    # While searching after a track (tracking dropped back to the global search), the published estimate
    # stays on the hypothesis that continues the last published one (the most probable within
    # ``follow_radius_m`` and ``follow_heading_deg``) until another's probability is ``switch_ratio`` times
    # its own; only then it moves to the most probable one (docs/localizer.md "The estimate while searching").
    # The level is not touched (WARN while searching). None = the most probable hypothesis, every update.
    switch_ratio: Annotated[float, Field(gt=1)] | None = 1000.0
    follow_radius_m: PosFloat = 1.0
    follow_heading_deg: Annotated[float, Field(gt=0, le=180)] = 30.0  # ... and within this of its heading
    follow_sure_only: bool = True  # continue only a track that was reported sure (level OK) before its loss
    # the reported level only (histloc_cli.localize.level.LevelHold): after ok_hold_after_warn_s of WARN
    # without a break, OK only once every level rule has let ok_hold_s of updates through without a break
    # (ok_hold_s 0: OK at once). Seeds 1-40, level OK while more than 1 m off in all: fr079_sim 6.1 -> 0 s,
    # kidnapping 25.6 -> 11.5 s, paper_office_nocompass 1.0 -> 0 s; right estimates at level OK 0.71 -> 0.67
    # (paper_office), 0.89 -> 0.87 (fr079_sim), 0.36 -> 0.29 (paper_office_nocompass); 40 pseudo-sonar
    # windows: Freiburg 079 1 -> 0 s, Intel 0 s, 0.57 -> 0.54. A hold after any WARN (0 s): 2 s held fr079_sim
    # at 0 s too but cost 0.71 -> 0.56 on paper_office (docs/localizer.md, "Why the level is WARN")
    ok_hold_s: Annotated[float, Field(ge=0, le=3600)] = 2.0
    ok_hold_after_warn_s: Annotated[float, Field(ge=0, le=3600)] = 3.0


class LocalizerConfig(_Model):
    """All settings of ``histloc localize`` (YAML; unknown keys are errors)."""

    topics: TopicsConfig = Field(default_factory=TopicsConfig)
    sensor: SensorConfig = Field(default_factory=SensorConfig)
    # one localization update per this period of log time (0.32 s = half a ring cycle of 16 sonars x 40 ms;
    # 0.64 s converged within 15 m in 18 of 20 paper_office seeds, 0.32 s in 20 of 20: docs/localizer.md)
    # at least 1 ms (far above any sensor's rate); the memory the updates of a log need is capped as well
    # (histloc_cli.localize.inputs.check_update_memory, from the log's time span)
    update_period_s: Annotated[float, Field(ge=0.001, le=3600)] = 0.32
    # an update with fewer readings in its window only predicts (mode "no_data", level WARN)
    min_readings_per_update: Annotated[int, Field(ge=1)] = 6
    local_grid: LocalGridConfig = Field(default_factory=LocalGridConfig)
    hybrid_map: HybridMapConfig = Field(default_factory=HybridMapConfig)
    match: MatchConfig = Field(default_factory=MatchConfig)
    imm: ImmConfig = Field(default_factory=ImmConfig)
    hypotheses: HypothesesConfig = Field(default_factory=HypothesesConfig)
    gating: GatingConfig = Field(default_factory=GatingConfig)
    orientation: OrientationConfig = Field(default_factory=OrientationConfig)
    structure: StructureConfig = Field(default_factory=StructureConfig)
    fit: FitConfig = Field(default_factory=FitConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)
    seed: Annotated[int, Field(ge=0)] = 0  # the only randomness: tie-free draws of new hypotheses

    @model_validator(mode="after")
    def _check(self) -> LocalizerConfig:
        if self.local_grid.size_cells % 2:
            raise ValueError(f"local_grid.size_cells must be even, got {self.local_grid.size_cells}")
        if self.match.global_shift_cells > self.hybrid_map.pad_cells:
            raise ValueError(
                f"match.global_shift_cells ({self.match.global_shift_cells}) must be <= "
                f"hybrid_map.pad_cells ({self.hybrid_map.pad_cells})"
            )
        if self.gating.max_gate_cells + self.node_offset_cells() > self.hybrid_map.pad_cells:
            raise ValueError(
                "gating.max_gate_cells plus half the node spacing in cells must be <= hybrid_map.pad_cells"
            )
        for name, ws in (("channel_weights", self.match.channel_weights),
                         ("channel_weights_laser", self.match.channel_weights_laser)):  # fmt: skip
            if any(w < 0 or w > 100 for w in ws) or not any(ws):
                raise ValueError(f"match.{name} must be integers in 0..100, not all 0")
        if self.gating.min_gate_cells > self.gating.max_gate_cells:
            raise ValueError("gating.min_gate_cells must be <= gating.max_gate_cells")
        return self

    def node_offset_cells(self) -> int:
        """Largest distance [cells] (per axis) from a point to its nearest node, rounded up."""
        return int(-(-self.hybrid_map.node_spacing_m // (2 * self.local_grid.resolution_m))) + 1

    def to_yaml(self) -> str:
        """The configuration as YAML (all defaults filled in); :func:`parse_localizer_config` reads it."""
        return dump_yaml(self.model_dump(mode="json"))


def load_localizer_config(path: str | Path) -> LocalizerConfig:
    """Read and validate a localizer YAML file (raises :class:`ConfigError` naming file, line, field)."""
    model, _text = load_yaml_model(path, LocalizerConfig, error_cls=ConfigError, what="localizer config")
    return model


def parse_localizer_config(text: str, *, file: str = "<localizer config>") -> LocalizerConfig:
    """Validate localizer YAML ``text``."""
    return parse_yaml_model(text, LocalizerConfig, file=file, error_cls=ConfigError)
