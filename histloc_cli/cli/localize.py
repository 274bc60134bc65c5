"""``histloc localize RUN.mcap -o LOC.mcap [--method histloc|mcl] [--config LOC.yaml] [--map MAP.yaml]``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from histloc_cli.cli import options


@click.command("localize", short_help="Log -> localization estimates (MCAP).")
@click.argument("run_log", metavar="RUN.mcap", type=click.Path(dir_okay=False, path_type=Path))
@options.output_option("LOC.mcap", "The localization log to write (atomically).")
@options.config_option
@options.map_option
@click.option(
    "--method",
    type=click.Choice(["histloc", "mcl"]),
    default="histloc",
    show_default=True,
    help="histloc: the paper's histogram method; mcl: Monte Carlo localization as ROS AMCL does it "
    "(--config is then an MCL config, see histloc_cli/localize/mcl/config.py).",
)
@click.option(
    "--print-config",
    type=click.Choice(["histloc", "mcl"]),
    is_flag=False,
    flag_value="histloc",
    default=None,
    is_eager=True,
    expose_value=False,
    callback=lambda ctx, _param, value: print_default_config(ctx, value),
    help="Print the default settings of a method (histloc unless =mcl) as YAML and exit; edit a copy and "
    "pass it with --config: histloc localize --print-config > my_localizer.yaml",
)
@click.option(
    "--no-timing",
    is_flag=True,
    help="Write 0 for the CPU time per update in /diagnostics, so the same input gives the same bytes "
    "(the estimates are deterministic either way).",
)
def localize_cmd(
    run_log: Path, output: Path, config_path: Path | None, map_path: Path | None, method: str, no_timing: bool
) -> None:
    """Replay RUN.mcap (any ROS 2 MCAP with sonar or laser, odometry, compass) through the localizer.

    Writes /localization/pose, /localization/hypotheses, /localization/belief, /diagnostics and the
    baselines /baseline/odometry/pose and /baseline/compass/pose.

    \b
    Example:
      histloc localize run.mcap -o loc.mcap --config my_localizer.yaml
      histloc localize run.mcap -o loc_mcl.mcap --method mcl --config mcl.yaml
    """
    options.require_file(run_log, what="log")
    if map_path is not None:
        options.require_file(map_path, what="map")
    config = load_method_config(method, config_path)
    options.prepare_output_file(output, inputs=[run_log, config_path, map_path])

    from histloc_cli.log.writer import write_localization

    with options.progress_bar("localize") as progress:
        record = run_method(
            method, run_log, config=config, map_path=map_path, progress=progress, record_timing=not no_timing
        )
    write_localization(record, output)
    options.note(f"localize: wrote {output} ({record.pose_t_ns.size} updates)")


def load_config(config_path: Path | None) -> Any:
    """The localizer settings from ``config_path``, or the defaults when it is None."""
    from histloc_cli.localize.config import LocalizerConfig, load_localizer_config

    if config_path is None:
        return LocalizerConfig()
    options.require_file(config_path, what="localizer config")
    return load_localizer_config(config_path)


def load_method_config(method: str, config_path: Path | None) -> Any:
    """The settings of localization ``method`` (``histloc`` or ``mcl``) from ``config_path`` or defaults."""
    if method == "histloc":
        return load_config(config_path)
    from histloc_cli.localize.mcl.config import MclConfig, load_mcl_config

    if config_path is None:
        return MclConfig()
    options.require_file(config_path, what="MCL config")
    return load_mcl_config(config_path)


def run_method(method: str, run_log: Path, *, config: Any, map_path: Path | None = None, progress: Any = None,
               record_timing: bool = True) -> Any:
    """Replay ``run_log`` through ``method``; returns its LocalizationRecord."""
    if method == "mcl":
        from histloc_cli.localize.mcl import localize_mcl

        return localize_mcl(run_log, config=config, map_path=map_path, progress=progress,
                            record_timing=record_timing)
    from histloc_cli.localize import localize

    return localize(run_log, config=config, map_path=map_path, progress=progress, record_timing=record_timing)


def print_default_config(ctx: click.Context, method: str | None) -> None:
    """``--print-config[=METHOD]``: the default configuration as YAML on stdout, then exit 0."""
    if method is None or ctx.resilient_parsing:
        return
    if method == "mcl":
        from histloc_cli.localize.mcl.config import MclConfig

        text = MclConfig().to_yaml()
    else:
        from histloc_cli.localize.config import LocalizerConfig

        text = LocalizerConfig().to_yaml()
    click.echo(f"# histloc localize --method {method}: default settings (unknown keys are errors)")
    click.echo(text.rstrip("\n"))
    ctx.exit(0)
