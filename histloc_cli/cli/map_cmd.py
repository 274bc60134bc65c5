"""``histloc map build MAP [--config LOC.yaml]``: build and cache the localizer's hybrid map;
``histloc map from-log CORRECTED -o MAP.yaml``: an occupancy map from corrected laser scans."""

from __future__ import annotations

from pathlib import Path

import click

from histloc_cli.cli import options


@click.group("map", short_help="Build maps: the hybrid map, or an occupancy map from a log.")
def map_group() -> None:
    """Maps: build the localizer's hybrid map ahead of time, or an occupancy map from corrected scans."""


@map_group.command("build", short_help="Build the hybrid map of MAP and cache it.")
@click.argument("map_path", metavar="MAP", type=click.Path(dir_okay=False, path_type=Path))
@options.config_option
@click.option("--range-max", "range_max_m", type=click.FloatRange(min=0, min_open=True), default=5.0,
              show_default=True, metavar="M",
              help="Sonar range [m] of the expected histograms when the config leaves "
                   "hybrid_map.range_max_m open (localize takes it from the log; the Pioneer's is 5 m).")
def build_cmd(map_path: Path, config_path: Path | None, range_max_m: float) -> None:
    """Build the hybrid map of MAP (nodes over free space with their expected x/y histograms) and cache it.

    MAP is a map_server .yaml or a text .world. Later `localize` runs with the same map and settings
    load the cached nodes instead of building them ($HISTLOC_CACHE, default ~/.cache/histloc).

    \b
    Example:
      histloc map build data/paper_office.world
    """
    options.require_file(map_path, what="map")
    from histloc_cli.cli.localize import load_config

    config = load_config(config_path)

    from histloc_cli.localize import build_hybrid_map
    from histloc_cli.localize.hybrid_map import cache_path
    from histloc_cli.maps import load_map

    grid = load_map(map_path)
    hybrid = build_hybrid_map(grid, config, range_max_m=range_max_m, use_cache=True)
    cached = cache_path(hybrid.key)
    where = f", cached as {cached}" if cached.is_file() else " (the cache folder is not writable)"
    click.echo(f"{map_path}: {hybrid.n_nodes} nodes every {hybrid.spacing_m:g} m{where}")


@map_group.command("from-log", short_help="Occupancy map from a corrected CARMEN log.")
@click.argument("log_path", metavar="CORRECTED", type=click.Path(dir_okay=False, path_type=Path))
@options.output_option("MAP.yaml", "The map_server YAML to write (the .pgm image is written beside it).")
@click.option("--resolution", "resolution_m", type=float, default=0.05, show_default=True, metavar="M",
              help="Cell size [m].")
@click.option("--max-range", "max_range_m", type=click.FloatRange(min=0, min_open=True), default=None,
              metavar="M", help="Use only beams shorter than this [m] (default: all with a return).")
@click.option("--occupied-thresh", type=click.FloatRange(0, 1), default=0.25, show_default=True,
              metavar="P", help="Occupied where the fraction of beams ending in the cell exceeds P.")
@click.option("--free-thresh", type=click.FloatRange(0, 1), default=0.1, show_default=True, metavar="P",
              help="Free where that fraction is below P (unknown in between, or never seen).")
@click.option("--laser", type=click.Choice(["front", "rear", "laser3", "laser4"]), default="front",
              show_default=True, help="Which laser of the log to use.")
def from_log_cmd(
    log_path: Path,
    output: Path,
    resolution_m: float,
    max_range_m: float | None,
    occupied_thresh: float,
    free_thresh: float,
    laser: str,
) -> None:
    """Build a map_server map from the scans of CORRECTED (a CARMEN log with corrected poses, e.g. the
    data sets' *-corrected.log.gz): free along each beam, occupied at its end, counted; in the frame of
    the corrected poses.

    \b
    Example:
      histloc map from-log data/datasets/fr079/fr079-corrected.log.gz -o fr079.yaml --resolution 0.05
    """
    options.require_file(log_path, what="log")
    if output.suffix.lower() not in (".yaml", ".yml"):
        from histloc_cli.errors import InputError

        raise InputError("expected a .yaml file name (the .pgm is written beside it)", file=output)
    options.prepare_outputs(files=[output, output.with_suffix(".pgm")], inputs=[log_path])
    from histloc_cli.maps import save_map_server
    from histloc_cli.recorded.mapping import map_from_carmen

    grid = map_from_carmen(
        log_path,
        resolution_m=resolution_m,
        laser=laser,
        max_range_m=max_range_m,
        occupied_thresh=occupied_thresh,
        free_thresh=free_thresh,
        name=output.stem,
    )
    save_map_server(grid, output)
    n_occ = int((grid.occupancy == 100).sum())
    n_free = int((grid.occupancy == 0).sum())
    options.note(
        f"{output}: {grid.width} x {grid.height} cells of {grid.resolution_m:g} m, origin "
        f"({grid.origin_x_m:g}, {grid.origin_y_m:g}); {n_occ} occupied, {n_free} free"
    )
