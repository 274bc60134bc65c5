"""``histloc regress [SCENARIO.yaml ...] [--seeds N] [--junit FILE] [--workers N] [--scheduler ADDR]``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from histloc_cli.cli import options

#: ``histloc_cli.batch.regress.DEFAULT_SEEDS``, repeated so that --help imports nothing (a test keeps
#: them equal).
DEFAULT_SEEDS = 3


@click.command("regress", short_help="Scenarios x seeds, check expectations (CI).")
@click.argument("scenarios", metavar="[SCENARIO.yaml ...]", nargs=-1, type=click.Path(path_type=Path))
@click.option("--seeds", type=click.IntRange(1, 100_000), default=None, metavar="N",
              help=f"Seeds per scenario: the scenario's seed s and s+1 .. s+N-1 (default: {DEFAULT_SEEDS}).")
@click.option("--junit", "junit_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="FILE",
              help="JUnit XML file: one test suite per scenario, one test case per expectation (and one "
                   "error case per crashed seed) (default: OUT/junit.xml).")
@click.option("--workers", type=click.IntRange(0, 1024), default=None, metavar="N",
              help="Local worker processes (default: the usable cores; 0: run in this process).")
@click.option("--scheduler", default=None, metavar="ADDR",
              help="Run on a Dask cluster, e.g. tcp://10.0.0.5:8786, instead of local processes.")
@options.config_option
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("out/regress"), show_default=True, metavar="DIR",
              help="Folder for summary.json, summary.md and junit.xml.")
@click.option("--suite", "suite_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("scenarios"), show_default=True, metavar="DIR",
              help="With no SCENARIO: run every DIR/*.yaml that has an expect: block.")
@click.option("--cache/--no-cache", default=True, show_default=True,
              help="Reuse results of cases already run with the same inputs (.histloc-cache/).")
@click.option("--timeout", "case_timeout_s", type=click.FloatRange(min=0, min_open=True), default=None,
              metavar="SECONDS", help="Fail a case that runs longer than this.")
@click.option("--method", "method_list", default=None, metavar="histloc,mcl",
              help="Comma-separated localization methods each case runs (histloc, mcl). Default: each "
              "scenario's methods: key.")
@click.option("--mcl-config", "mcl_config_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, metavar="MCL.yaml",
              help="MCL settings (YAML) for the mcl method. Default: built-in defaults.")
@click.option("--update-baselines", "want_baselines", is_flag=True,
              help="Store every scenario's aggregates as its new baseline (data/baselines/).")
def regress_cmd(
    scenarios: tuple[Path, ...],
    seeds: int | None,
    junit_path: Path | None,
    workers: int | None,
    scheduler: str | None,
    config_path: Path | None,
    out_dir: Path,
    suite_dir: Path,
    cache: bool,
    case_timeout_s: float | None,
    method_list: str | None,
    mcl_config_path: Path | None,
    want_baselines: bool,
) -> None:
    """Run scenarios x seeds through simulate, localize and evaluate; check every expect: block.

    Prints a summary table; writes summary.json, summary.md and JUnit XML. Exit code 0 when every
    expectation holds, 1 when one failed (or a case crashed, or a metric got worse than its
    baseline), 2 when a scenario could not be loaded.

    \b
    Examples:
      histloc regress --seeds 10 --junit regress.xml
      histloc regress scenarios/paper_office.yaml --seeds 20 --workers 2
      histloc regress --scheduler tcp://dask-scheduler:8786
    """
    from histloc_cli.batch.cache import DEFAULT_CACHE_DIR
    from histloc_cli.batch.regress import regress, update_baselines

    for path in scenarios:
        options.require_file(path, what="scenario")
    if config_path is not None:
        options.require_file(config_path, what="localizer config")
    options.prepare_regress_outputs(out_dir, junit_path, inputs=list(scenarios))
    kwargs: dict[str, Any] = {
        "workers": workers,
        "scheduler": scheduler,
        "junit_path": junit_path,
        "out_dir": out_dir,
        "suite_dir": suite_dir,
        "localizer_config": config_path,
        "cache_dir": DEFAULT_CACHE_DIR if cache else None,
        "case_timeout_s": case_timeout_s,
    }
    if seeds is not None:
        kwargs["seeds"] = seeds
    if method_list is not None:
        from histloc_cli.cli.run import parse_methods

        kwargs["methods"] = parse_methods(method_list)
    if mcl_config_path is not None:
        options.require_file(mcl_config_path, what="MCL config")
        kwargs["mcl_config"] = mcl_config_path
    run = update_baselines if want_baselines else regress
    with options.progress_bar("regress") as bar:
        progress = None if bar is None else (lambda _outcome, done, total: bar(done, total))
        result = run(list(scenarios), progress=progress, **kwargs)
    click.echo(result.summary_table.rstrip("\n"))
    if result.exit_code:
        raise click.exceptions.Exit(result.exit_code)
