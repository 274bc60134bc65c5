"""``histloc map build MAP [--config LOC.yaml]``: build and cache the localizer's hybrid map."""

from __future__ import annotations

from pathlib import Path

import click

from histloc_cli.cli import options


@click.group("map", short_help="Build and cache the hybrid map.")
def map_group() -> None:
    """Maps: build the localizer's hybrid map ahead of time."""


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
