"""Array records exchanged between the stages and the log writer/reader.

All times are ``int64`` nanoseconds of simulated time since :data:`EPOCH_NS` already added (i.e. they
are the absolute ``header.stamp`` / ``log_time`` values written to the MCAP file). Poses are
``float64 (N, 3)`` as ``(x [m], y [m], yaw [rad])`` in the frame named by each field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from histloc_cli.maps import GridMap

#: Fixed epoch of simulated time: 2024-01-01T00:00:00Z [ns]. Simulated t = 0 is written as EPOCH_NS.
EPOCH_NS = 1_704_067_200_000_000_000


def sonar_frame(index: int) -> str:
    """Frame id of sonar transducer ``index`` (``sonar_00`` .. ``sonar_15``)."""
    return f"sonar_{index:02d}"


@dataclass(frozen=True)
class SonarSetup:
    """The sonar ring as mounted on ``base_link``."""

    mounts: np.ndarray  # float64 (n, 3): x [m], y [m], yaw [rad] of each transducer in base_link
    beam_width_rad: float  # full cone angle (Range.field_of_view)
    range_min_m: float
    range_max_m: float


@dataclass(frozen=True)
class KidnapMark:
    t_ns: int
    to_pose: tuple[float, float, float]  # x [m], y [m], yaw [rad], frame map


@dataclass
class SimulationRecord:
    """Everything ``histloc simulate`` logs (one run)."""

    scenario_name: str
    scenario_yaml: str  # the scenario file as written
    seed: int
    duration_s: float
    grid: GridMap  # the world map (/map)
    sonar: SonarSetup
    compass_mount: tuple[float, float] | None  # x [m], y [m] of compass_link in base_link; None: no compass
    gt_t_ns: np.ndarray  # int64 (N,)  /ground_truth/pose
    gt_pose: np.ndarray  # float64 (N, 3) frame map
    odom_t_ns: np.ndarray  # int64 (M,)  /odom and /tf (odom -> base_link)
    odom_pose: np.ndarray  # float64 (M, 3) frame odom, calibrated wheel odometry
    odom_twist: np.ndarray  # float64 (M, 2) v [m/s], omega [rad/s] in base_link
    sonar_t_ns: np.ndarray  # int64 (K,)  /sonar/range, one per firing, own stamp
    sonar_id: np.ndarray  # int16 (K,) transducer index
    sonar_range_m: np.ndarray  # float32 (K,) reading [m]; +inf where no echo came back (REP 117)
    compass_t_ns: np.ndarray  # int64 (C,)  /compass/heading
    compass_heading_rad: np.ndarray  # float64 (C,) ENU yaw as the compass reads it
    kidnaps: list[KidnapMark] = field(default_factory=list)
    metadata: dict[str, str] = field(default_factory=dict)  # extra key/values for the metadata record


@dataclass
class LocalizationRecord:
    """Everything ``histloc localize`` logs (one replay)."""

    source_log: str  # file name of the replayed log
    source_metadata: dict[str, str]  # the replayed log's histloc metadata (scenario, seed), for report checks
    config_yaml: str  # the localizer configuration as used (all defaults filled in)
    grid: GridMap  # the map localized against (frame map), for the belief grid geometry
    pose_t_ns: np.ndarray  # int64 (U,)  /localization/pose, one per update
    pose: np.ndarray  # float64 (U, 3) frame map
    pose_cov: np.ndarray  # float64 (U, 3, 3) covariance of (x, y, yaw) [m^2, rad^2]
    # int64 (U + 1,): the hypotheses of update u are hyp_pose[hyp_offsets[u]:hyp_offsets[u + 1]]
    hyp_offsets: np.ndarray
    hyp_pose: np.ndarray  # float64 (H, 3) frame map
    hyp_prob: np.ndarray  # float64 (H,)
    diag_n_hypotheses: np.ndarray  # int32 (U,)
    diag_max_probability: np.ndarray  # float64 (U,)
    diag_cpu_ms: np.ndarray  # float64 (U,) time spent in the update
    diag_level: np.ndarray  # uint8 (U,) 0 OK (tracking), 1 WARN (global search / unsure), 2 ERROR (no data)
    diag_mode: list[str]  # (U,) e.g. "global", "tracking", "no_data"
    belief_t_ns: np.ndarray  # int64 (B,)  /localization/belief
    belief: list[np.ndarray]  # B x int8 (h, w) in 0..100 on the belief grid below
    belief_resolution_m: float
    belief_origin: tuple[float, float]  # x, y [m] of the belief grid's lower-left corner
    baseline_odom_t_ns: np.ndarray  # int64 (O,)  /baseline/odometry/pose and /baseline/compass/pose
    baseline_odom_pose: np.ndarray  # float64 (O, 3) frame map
    baseline_compass_pose: np.ndarray  # float64 (O, 3) frame map
    local_grid_t_ns: np.ndarray  # int64 (G,)  /localization/local_grid (snapshots, for Fig. 1)
    local_grids: list[np.ndarray]  # G x int8 (n, n) 100/0/-1, aligned with map axes, centred on the robot
    local_grid_resolution_m: float
    polar_t_ns: np.ndarray  # int64 (P,)  /localization/polar_histogram (Fig. 3)
    # float32 (P, 360): OVT sector distances [m] after the mean threshold, 0 = empty sector
    polar_histograms: np.ndarray
    metadata: dict[str, str] = field(default_factory=dict)
    # float64 (G, 2) x, y [m] (frame map) of each local grid's lower-left corner (OccupancyGrid origin).
    # Empty: the writer centres each grid on the latest pose estimate at or before its stamp.
    local_grid_origin_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    # (U,) or empty: the level rule that made each update WARN ("" at OK; histloc_cli.localize.level),
    # written as the diagnostic key warn_reason; empty where the localizer does not name its rules
    diag_reason: list[str] = field(default_factory=list)
