"""``histloc schema [--markdown] [-o FILE]``: the scenario format as JSON Schema (or its reference page)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("schema", short_help="Print the scenario JSON Schema.")
@click.option(
    "--markdown",
    is_flag=True,
    help="Print the field reference (docs/scenarios.md: every field with unit and default) instead.",
)
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="FILE",
    help="Write to FILE (atomically) instead of stdout.",
)
def schema_cmd(markdown: bool, output: Path | None) -> None:
    """Print the JSON Schema of scenario files (for editors; docs/scenario.schema.json).

    \b
    Example:
      histloc schema -o docs/scenario.schema.json
      histloc schema --markdown -o docs/scenarios.md
    """
    text = schema_markdown() if markdown else schema_json()
    if output is None:
        click.echo(text, nl=False)
        return
    from histloc_cli.cli import options
    from histloc_cli.maps import atomic_write_bytes

    options.prepare_output_file(output)  # refuses devices, FIFOs; locks
    atomic_write_bytes(output, text.encode())


def schema_json() -> str:
    """The scenario JSON Schema as text (sorted keys, 2-space indent, final newline: stable bytes)."""
    import json

    from histloc_cli.scenario import scenario_json_schema

    return json.dumps(scenario_json_schema(), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def schema_markdown() -> str:
    """``docs/scenarios.md``."""
    from histloc_cli.cli.scenario_doc import scenario_markdown

    return scenario_markdown()
