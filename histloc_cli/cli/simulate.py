"""``histloc simulate SCENARIO.yaml -o RUN.mcap [--seed N]``."""

from __future__ import annotations

from pathlib import Path

import click

from histloc_cli.cli import options


@click.command("simulate", short_help="Scenario -> simulated sonar log (MCAP).")
@click.argument("scenario", metavar="SCENARIO.yaml", type=click.Path(dir_okay=False, path_type=Path))
@options.output_option("RUN.mcap", "The ROS 2 MCAP log to write (atomically).")
@options.seed_option
def simulate_cmd(scenario: Path, output: Path, seed: int | None) -> None:
    """Simulate SCENARIO.yaml (sonar, odometry, compass of a Pioneer 2DX) and write the log.

    \b
    Example:
      histloc simulate scenarios/paper_office.yaml -o run.mcap --seed 7
    """
    from histloc_cli.log.writer import write_simulation
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    loaded = load_scenario(scenario)
    options.prepare_output_file(output, inputs=[scenario, loaded.map_path()])
    with options.progress_bar("simulate") as progress:
        record = simulate(loaded, seed=seed, progress=progress)
    write_simulation(record, output)
    options.note(
        f"simulate: wrote {output} ({record.duration_s:g} s simulated, seed {record.seed}, "
        f"{record.sonar_t_ns.size} sonar readings)"
    )
