"""Topic names, message types, frames and QoS of histloc's ROS 2 logs (DESIGN.md "Log format").

One registry, so writer, reader and the stages agree on every name. Frames follow REP-103/105:
``map`` -> ``odom`` -> ``base_link`` -> ``sonar_NN`` / ``compass_link``.
"""

from __future__ import annotations

from typing import Final

from histloc_cli.log.records import sonar_frame as sonar_frame  # re-exported: frame of sonar NN

# ------------------------------------------------------------------------------------------------ frames

MAP_FRAME: Final = "map"
ODOM_FRAME: Final = "odom"
BASE_FRAME: Final = "base_link"
COMPASS_FRAME: Final = "compass_link"

# --------------------------------------------------------------------------------------------- msg types

TF_MESSAGE: Final = "tf2_msgs/msg/TFMessage"
POSE_STAMPED: Final = "geometry_msgs/msg/PoseStamped"
POSE_WITH_COVARIANCE_STAMPED: Final = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_ARRAY: Final = "geometry_msgs/msg/PoseArray"
ODOMETRY: Final = "nav_msgs/msg/Odometry"
OCCUPANCY_GRID: Final = "nav_msgs/msg/OccupancyGrid"
RANGE: Final = "sensor_msgs/msg/Range"
LASER_SCAN: Final = "sensor_msgs/msg/LaserScan"
MAGNETIC_FIELD: Final = "sensor_msgs/msg/MagneticField"
FLOAT64: Final = "std_msgs/msg/Float64"
FLOAT32_MULTI_ARRAY: Final = "std_msgs/msg/Float32MultiArray"
FLOAT64_MULTI_ARRAY: Final = "std_msgs/msg/Float64MultiArray"
DIAGNOSTIC_ARRAY: Final = "diagnostic_msgs/msg/DiagnosticArray"

# -------------------------------------------------------------------------------------- simulation log

TF_STATIC: Final = "/tf_static"  # base_link -> sonar_NN, compass_link; latched, once at t0
TF: Final = "/tf"  # odom -> base_link at the odometry rate
GROUND_TRUTH_POSE: Final = "/ground_truth/pose"  # frame map
ODOM: Final = "/odom"  # frame odom, child base_link, with twist
SONAR_RANGE: Final = "/sonar/range"  # one per firing, frame sonar_NN, own stamp
COMPASS_HEADING: Final = "/compass/heading"  # ENU yaw [rad]
COMPASS_MAG: Final = "/compass/mag"  # optional raw field (histloc does not write it)
MAP: Final = "/map"  # the world map; latched, once at t0

#: Topic -> type of every topic ``write_simulation`` writes, in the fixed order that breaks ties between
#: messages with equal log time (latched topics first, so a player sees the map and frames at once).
SIMULATION_TOPICS: Final[dict[str, str]] = {
    TF_STATIC: TF_MESSAGE,
    MAP: OCCUPANCY_GRID,
    GROUND_TRUTH_POSE: POSE_STAMPED,
    ODOM: ODOMETRY,
    TF: TF_MESSAGE,
    SONAR_RANGE: RANGE,
    COMPASS_HEADING: FLOAT64,
}

# ------------------------------------------------------------------------------------ localization log

LOCALIZATION_POSE: Final = "/localization/pose"  # one per update, frame map
LOCALIZATION_HYPOTHESES: Final = "/localization/hypotheses"  # the live hypotheses, frame map
#: P(h_i) of each pose in the /localization/hypotheses message with the same stamp (same order);
#: PoseArray has no field for it. Dimension label ``hypothesis``.
LOCALIZATION_HYPOTHESIS_PROBABILITIES: Final = "/localization/hypotheses/probability"
LOCALIZATION_BELIEF: Final = "/localization/belief"  # probability over map nodes, 0..100, frame map
LOCALIZATION_LOCAL_GRID: Final = "/localization/local_grid"  # local occupancy grid (paper Fig. 1)
LOCALIZATION_POLAR_HISTOGRAM: Final = "/localization/polar_histogram"  # OVT sectors (paper Fig. 3)
DIAGNOSTICS: Final = "/diagnostics"
BASELINE_ODOMETRY_POSE: Final = "/baseline/odometry/pose"  # calibrated odometry in frame map
BASELINE_COMPASS_POSE: Final = "/baseline/compass/pose"  # odometry with compass heading, frame map

LOCALIZATION_TOPICS: Final[dict[str, str]] = {
    MAP: OCCUPANCY_GRID,  # the map localized against (geometry of belief and local grids); latched
    LOCALIZATION_POSE: POSE_WITH_COVARIANCE_STAMPED,
    LOCALIZATION_HYPOTHESES: POSE_ARRAY,
    LOCALIZATION_HYPOTHESIS_PROBABILITIES: FLOAT64_MULTI_ARRAY,
    LOCALIZATION_BELIEF: OCCUPANCY_GRID,
    LOCALIZATION_LOCAL_GRID: OCCUPANCY_GRID,
    LOCALIZATION_POLAR_HISTOGRAM: FLOAT32_MULTI_ARRAY,
    DIAGNOSTICS: DIAGNOSTIC_ARRAY,
    BASELINE_ODOMETRY_POSE: POSE_STAMPED,
    BASELINE_COMPASS_POSE: POSE_STAMPED,
}

LATCHED_TOPICS: Final = frozenset({TF_STATIC, MAP})

#: Name of the one DiagnosticStatus in every /diagnostics message, and its key/value keys.
DIAGNOSTIC_NAME: Final = "histloc/localizer"
DIAG_KEY_HYPOTHESES: Final = "hypotheses"
DIAG_KEY_MAX_PROBABILITY: Final = "max_probability"
DIAG_KEY_CPU_MS: Final = "cpu_ms"
#: histloc's level rule that made the update WARN ("" at OK; histloc_cli.localize.level), where recorded
DIAG_KEY_WARN_REASON: Final = "warn_reason"

#: Number of OVT sectors (1 deg each, paper eq. 5) in a /localization/polar_histogram message.
POLAR_SECTORS: Final = 360
POLAR_DIM_LABEL: Final = "sector"
HYPOTHESIS_DIM_LABEL: Final = "hypothesis"

#: Variance written on the diagonal of the 6x6 pose covariance for z, roll and pitch, which a planar
#: localizer does not estimate [m^2, rad^2]. ROS tools (RViz, robot_localization) treat an all-zero
#: block as "perfectly known", so a small positive value is the honest choice; 1e-9 is far below any
#: real (x, y, yaw) variance (>= 1e-6 for 1 mm / 0.06 deg) so plots of the full matrix stay readable.
UNESTIMATED_VARIANCE: Final = 1e-9

# ---------------------------------------------------------------------------------- metadata & files

METADATA_NAME: Final = "histloc"
SCENARIO_ATTACHMENT: Final = "scenario.yaml"
LOCALIZER_ATTACHMENT: Final = "localizer.yaml"
YAML_MEDIA_TYPE: Final = "application/yaml"
KIND_SIMULATION: Final = "simulation"
KIND_LOCALIZATION: Final = "localization"

# ---------------------------------------------------------------------------------------------- QoS

# ROS 2 Humble rosbag2 stores a channel's QoS as a YAML list under the channel metadata key
# ``offered_qos_profiles``, with the rmw enums as integers (Iron and later write names; both read both):
# history 1 keep_last, reliability 1 reliable, durability 1 transient_local / 2 volatile,
# liveliness 1 automatic; durations {sec: 9223372036, nsec: 854775807} mean "infinite".
QOS_METADATA_KEY: Final = "offered_qos_profiles"
_INFINITE = "    sec: 9223372036\n    nsec: 854775807\n"


def qos_profile_yaml(*, latched: bool) -> str:
    """The ``offered_qos_profiles`` value for a topic: transient_local depth 1 if ``latched``, else
    volatile depth 10 (rclcpp's default publisher profile)."""
    depth, durability = (1, 1) if latched else (10, 2)
    return (
        f"- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n"
        f"  deadline:\n{_INFINITE}  lifespan:\n{_INFINITE}  liveliness: 1\n"
        f"  liveliness_lease_duration:\n{_INFINITE}  avoid_ros_namespace_conventions: false"
    )
