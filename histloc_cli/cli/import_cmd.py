"""``histloc import carmen RAW ...`` and ``histloc import rosbag1 BAG ...``: recorded logs to histloc MCAP."""

from __future__ import annotations

import warnings
from pathlib import Path

import click

from histloc_cli.cli import options

_odometry_lag_option = click.option(
    "--odometry-lag",
    default="auto",
    show_default=True,
    metavar="auto|off|S",
    help="The odometry's clock offset against the laser's: measured from the scans' own rotations "
    "(auto; corrected from 0.05 s on, with a warning), kept as logged (off), or S seconds (the odometry "
    "stamped t + S describes the robot at the laser's t). Not measured without a laser.",
)


@click.group("import", short_help="Import a recorded log (CARMEN, ROS 1 bag) as a ROS 2 MCAP.")
def import_group() -> None:
    """Recorded logs into histloc's topics (/scan or /sonar/range, /odom, /tf_static, /ground_truth/pose,
    /map), so that `localize` and `report` run on them."""


@import_group.command("carmen", short_help="Import a CARMEN log (and its corrected twin).")
@click.argument("raw_path", metavar="RAW", type=click.Path(dir_okay=False, path_type=Path))
@options.output_option("RUN.mcap", "The MCAP file to write.")
@click.option(
    "--truth",
    "truth_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="CORRECTED",
    help="Corrected log of the same run (SLAM output): /ground_truth/pose, "
    "paired to the raw scans by their range values.",
)
@click.option(
    "--map",
    "map_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="MAP.yaml",
    help="Map to store as /map (map_server .yaml or .world).",
)
@click.option(
    "--sonar-from-laser",
    is_flag=True,
    help="Write a Pioneer 2DX pseudo-sonar ring (/sonar/range: min laser range in a 15 deg cone "
    "at each sonar bearing) instead of /scan. Not real sonar data; the log says so.",
)
@click.option(
    "--laser",
    type=click.Choice(["front", "rear", "laser3", "laser4"]),
    default="front",
    show_default=True,
    help="Which laser of the log to import.",
)
@click.option(
    "--pair-tolerance-s",
    type=click.FloatRange(min=0),
    default=0.05,
    show_default=True,
    metavar="S",
    help="Largest stamp difference for pairing a corrected scan by time when no raw "
    "scan has its range values.",
)
@click.option(
    "--keep-odometry",
    is_flag=True,
    help="Write the ODOM poses as logged, also where a step moves forwards while the line's velocity "
    "tv says the robot backed off (by default such steps are reversed, with a warning).",
)
@_odometry_lag_option
def carmen_cmd(
    raw_path: Path,
    output: Path,
    truth_path: Path | None,
    map_path: Path | None,
    sonar_from_laser: bool,
    laser: str,
    pair_tolerance_s: float,
    keep_odometry: bool,
    odometry_lag: str,
) -> None:
    """Import the CARMEN log RAW (plain, .gz or .bz2; old FLASER/RLASER or new ROBOTLASER1/RAWLASER
    lines, ODOM, PARAM laser offsets and maximum range) as a ROS 2 MCAP.

    \b
    Example:
      histloc import carmen data/datasets/intel/intel.clf.bz2 \\
          --truth data/datasets/intel/intel-corrected.log.gz \\
          --map data/maps/intel_lab_gfs.yaml -o intel.mcap
    """
    options.require_file(raw_path, what="log")
    if truth_path is not None:
        options.require_file(truth_path, what="corrected log")
    if map_path is not None:
        options.require_file(map_path, what="map")
    from histloc_cli.recorded.importer import import_carmen, parse_odometry_lag

    lag = parse_odometry_lag(odometry_lag)
    options.prepare_output_file(output, inputs=[raw_path, truth_path, map_path])
    from histloc_cli.recorded.writer import write_recorded

    log, summary = import_carmen(
        raw_path,
        truth_path=truth_path,
        map_path=map_path,
        sonar_from_laser=sonar_from_laser,
        laser=laser,
        pair_tolerance_s=pair_tolerance_s,
        keep_odometry=keep_odometry,
        odometry_lag=lag,
    )
    for warning in summary.warnings():
        warnings.warn(f"{raw_path}: {warning}", UserWarning, stacklevel=1)
    write_recorded(log, output)
    options.note(f"{output}: {summary.describe()}")


@import_group.command("rosbag1", short_help="Import a ROS 1 bag.")
@click.argument("bag_path", metavar="BAG", type=click.Path(dir_okay=False, path_type=Path))
@options.output_option("RUN.mcap", "The MCAP file to write.")
@click.option(
    "--scan-topic",
    default=None,
    metavar="TOPIC",
    help="sensor_msgs/LaserScan topic (default: the only LaserScan topic, if one).",
)
@click.option(
    "--odom-topic",
    default=None,
    metavar="TOPIC",
    help="nav_msgs/Odometry topic (default: the only Odometry topic, if one).",
)
@click.option(
    "--sonar-topic",
    default=None,
    metavar="TOPIC",
    help="sonar as sensor_msgs/Range (frame per transducer) or sensor_msgs/PointCloud (RosAria: "
    "one point per transducer, in the robot frame).",
)
@click.option(
    "--truth-topic",
    default=None,
    metavar="TOPIC",
    help="ground truth: geometry_msgs/PoseStamped, PoseWithCovarianceStamped or nav_msgs/Odometry.",
)
@click.option(
    "--map",
    "map_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="MAP.yaml",
    help="Map to store as /map.",
)
@_odometry_lag_option
def rosbag1_cmd(
    bag_path: Path,
    output: Path,
    scan_topic: str | None,
    odom_topic: str | None,
    sonar_topic: str | None,
    truth_topic: str | None,
    map_path: Path | None,
    odometry_lag: str,
) -> None:
    """Import the ROS 1 bag BAG (laser or sonar, wheel odometry, optional truth) as a ROS 2 MCAP with
    histloc's topics. Sensor mounts come from the bag's /tf_static or /tf (base frame: the odometry's
    child_frame_id).

    \b
    Example:
      histloc import rosbag1 pioneer.bag --scan-topic /scan --odom-topic /RosAria/pose -o run.mcap
    """
    options.require_file(bag_path, what="bag")
    if map_path is not None:
        options.require_file(map_path, what="map")
    from histloc_cli.recorded.importer import lag_warning, parse_odometry_lag
    from histloc_cli.recorded.rosbag1 import import_rosbag1
    from histloc_cli.recorded.writer import write_recorded

    lag = parse_odometry_lag(odometry_lag)
    options.prepare_output_file(output, inputs=[bag_path, map_path])
    log, summary = import_rosbag1(
        bag_path,
        scan_topic=scan_topic,
        odom_topic=odom_topic,
        sonar_topic=sonar_topic,
        truth_topic=truth_topic,
        map_path=map_path,
        odometry_lag=lag,
    )
    applied = float(log.metadata.get("odometry_lag_s", "0"))
    if applied and lag == "auto":
        warnings.warn(f"{bag_path}: {lag_warning(applied)}", UserWarning, stacklevel=1)
    write_recorded(log, output)
    options.note(f"{output}: {summary}")
