"""``histloc validate SCENARIO.yaml...``: check scenarios; print nothing but errors."""

from __future__ import annotations

from pathlib import Path

import click

from histloc_cli.errors import HistlocError


@click.command("validate", short_help="Check scenario files; print only errors.")
@click.argument(
    "scenarios", metavar="SCENARIO.yaml...", nargs=-1, required=True, type=click.Path(path_type=Path)
)
@click.pass_context
def validate_cmd(ctx: click.Context, scenarios: tuple[Path, ...]) -> None:
    """Check each SCENARIO.yaml: schema, map, places and routes, and the expect: block.

    Prints one line `error: FILE:LINE:COL: FIELD: MESSAGE` per broken file and nothing else; exits
    with 2 if any file is broken, 0 if all are fine.

    \b
    Example:
      histloc validate scenarios/*.yaml
    """
    failed = 0
    for path in scenarios:
        try:
            check_scenario_file(path)
        except HistlocError as err:
            if (ctx.obj or {}).get("debug"):
                raise
            click.echo(f"error: {err}", err=True)
            failed += 1
    if failed:
        raise click.exceptions.Exit(2)


def check_scenario_file(path: Path) -> None:
    """Every check ``validate`` makes on one file; raises the first problem as a HistlocError.

    In order: the schema (``load_scenario``); every ``expect:`` key names a known metric with a bound
    that can hold; the map file loads; and, as ``simulate`` checks before it runs, the start, every goal
    and every kidnap target are places the robot fits (clear of walls by ``robot.radius_m +
    navigation.clearance_m``) and can reach from the start, and every event lies inside the run.
    """
    from histloc_cli.batch.expectations import parse_expectations
    from histloc_cli.maps import load_map
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate.engine import check_scenario, prepare_world

    loaded = load_scenario(path)
    parse_expectations(loaded)
    grid = load_map(loaded.map_path())
    world, nav_grid = prepare_world(grid, loaded.scenario)  # the map with the scenario's world_changes
    check_scenario(loaded, world, nav_grid)
