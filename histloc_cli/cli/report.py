"""``histloc report RUN.mcap LOC.mcap [LOC2.mcap ...] -o DIR [--truth-topic T] [--relations FILE]``."""

from __future__ import annotations

from pathlib import Path

import click

from histloc_cli.cli import options


@click.command("report", short_help="Logs -> metrics and figures vs ground truth.")
@click.argument("run_log", metavar="RUN.mcap", type=click.Path(dir_okay=False, path_type=Path))
@click.argument(
    "loc_logs", metavar="LOC.mcap [LOC2.mcap ...]", nargs=-1, required=True,
    type=click.Path(dir_okay=False, path_type=Path),
)
@options.output_option("DIR", "Folder for metrics.json, report.html, report.md and figures/ (new, or an "
                              "earlier report, which is replaced).")
@click.option("--truth-topic", metavar="TOPIC", default=None,
              help="Ground truth in RUN.mcap: PoseStamped, PoseWithCovarianceStamped, Odometry or TFMessage "
                   "(map -> base_link).  [default: /ground_truth/pose]")
@click.option("--odom-topic", metavar="TOPIC", default=None,
              help="Odometry (nav_msgs/Odometry) the odometry baseline is built from.  [default: /odom]")
@click.option("--compass-topic", metavar="TOPIC", default=None,
              help="Compass heading (std_msgs/Float64, ENU yaw in rad) for the compass baseline, if the log "
                   "has it.  [default: /compass/heading]")
@click.option("--relations", "relations", metavar="FILE", default=None,
              type=click.Path(dir_okay=False, path_type=Path),
              help="Relations file (Kümmerle et al. 2009: 't1 t2 dx dy dz roll pitch yaw' per line): adds "
                   "the relations metric (translational and rotational error, mean ± std) for every method.")
@options.evaluation_options
def report_cmd(run_log: Path, loc_logs: tuple[Path, ...], output: Path, truth_topic: str | None,
               odom_topic: str | None, compass_topic: str | None, relations: Path | None,
               converge_threshold_m: float, wrong_threshold_m: float, rpe_delta_m: float) -> None:
    """Compare every estimate in LOC.mcap (and the odometry and compass baselines) with ground truth.

    RUN.mcap may be any ROS 2 MCAP with a ground-truth topic (a histloc simulation, an imported data set,
    a bag from another tool); no histloc metadata is needed. Each LOC file is named after the method that
    made it (histloc, mcl), or after its file when several share a method; they are compared side by side.
    Prints the summary table.

    \b
    Example:
      histloc report run.mcap loc.mcap -o report/
      histloc report run.mcap loc.mcap loc_mcl.mcap -o compare/
      histloc report intel.mcap loc.mcap -o intel_report/ --relations data/datasets/intel/intel.relations
    """
    options.require_file(run_log, what="log")
    for loc in loc_logs:
        options.require_file(loc, what="log")
    if relations is not None:
        options.require_file(relations, what="relations")
    options.prepare_output_dir_checked(output, inputs=[run_log, *loc_logs, relations])

    from histloc_cli.evaluate.report import write_report

    result = write_report(run_log, list(loc_logs), output, converge_threshold_m=converge_threshold_m,
                          wrong_threshold_m=wrong_threshold_m, rpe_delta_m=rpe_delta_m,
                          truth_topic=truth_topic, odom_topic=odom_topic, compass_topic=compass_topic,
                          relations_path=relations)
    click.echo(result.summary.rstrip("\n"))
    options.note(f"report: wrote {result.out_dir / 'report.html'}")
