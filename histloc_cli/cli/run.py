"""``histloc run SCENARIO.yaml -o DIR [--seed N] [--method histloc,mcl]``: simulate, localize, report."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from histloc_cli.cli import options

if TYPE_CHECKING:
    from histloc_cli.batch.expectations import Expectation
    from histloc_cli.scenario import LoadedScenario


@click.command("run", short_help="simulate + localize + report in one go.")
@click.argument("scenario", metavar="SCENARIO.yaml", type=click.Path(dir_okay=False, path_type=Path))
@options.output_option("DIR", "Folder for run.mcap, loc.mcap and report/.")
@options.seed_option
@options.config_option
@click.option("--mcl-config", "mcl_config_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, metavar="MCL.yaml",
              help="MCL settings (YAML) for --method mcl. Default: built-in defaults.")
@click.option("--method", "method_list", default=None, metavar="histloc,mcl",
              help="Comma-separated localization methods to run: histloc, mcl. Default: the scenario's "
              "methods: key (itself [histloc] by default).")
@options.evaluation_options
@click.option("--check", is_flag=True,
              help="Also check the scenario's expect: block on this one seed; exit 1 if a bound fails.")
def run_cmd(scenario: Path, output: Path, seed: int | None, config_path: Path | None,
            mcl_config_path: Path | None, method_list: str | None,
            converge_threshold_m: float, wrong_threshold_m: float, rpe_delta_m: float, check: bool) -> None:
    """Simulate SCENARIO.yaml to DIR/run.mcap, localize to DIR/loc.mcap, report to DIR/report/.

    Same as `histloc simulate`, `histloc localize` and `histloc report` one after the other; prints
    the report's summary table. With several methods each writes its own estimates (histloc:
    DIR/loc.mcap, mcl: DIR/loc_mcl.mcap) and the one report compares them.

    \b
    Example:
      histloc run scenarios/paper_office.yaml -o out/ --seed 7
      histloc run scenarios/smoke.yaml -o out/ --method histloc,mcl
      xdg-open out/report/report.html
    """
    from histloc_cli.batch.expectations import parse_expectations
    from histloc_cli.cli.localize import load_method_config, run_method
    from histloc_cli.scenario import load_scenario

    loaded = load_scenario(scenario)
    methods: list[str] = (
        parse_methods(method_list) if method_list is not None else [str(m) for m in loaded.scenario.methods]
    )
    # a typo in expect: fails before anything runs
    expectations = parse_expectations(loaded, methods=methods)
    configs = {m: load_method_config(m, config_path if m == "histloc" else mcl_config_path) for m in methods}
    run_path = output / "run.mcap"
    options.prepare_run_outputs(output, [run_path, *(output / LOC_FILE_NAMES[m] for m in methods)],
                                output / "report",
                                inputs=[scenario, loaded.map_path(), config_path, mcl_config_path])

    from histloc_cli.evaluate.report import write_report
    from histloc_cli.log.writer import write_localization, write_simulation
    from histloc_cli.simulate import simulate

    with options.progress_bar("simulate") as progress:
        sim = simulate(loaded, seed=seed, progress=progress)
    write_simulation(sim, run_path)
    options.note(f"run: wrote {run_path} ({sim.duration_s:g} s simulated, seed {sim.seed})")
    loc_paths = []
    for method in methods:
        loc_path = output / LOC_FILE_NAMES[method]
        with options.progress_bar(f"localize ({method})") as progress:
            loc = run_method(method, run_path, config=configs[method], progress=progress)
        write_localization(loc, loc_path)
        options.note(f"run: wrote {loc_path} ({loc.pose_t_ns.size} updates, {method})")
        loc_paths.append(loc_path)
    result = write_report(run_path, loc_paths, output / "report", converge_threshold_m=converge_threshold_m,
                          wrong_threshold_m=wrong_threshold_m, rpe_delta_m=rpe_delta_m)
    click.echo(result.summary.rstrip("\n"))
    options.note(f"run: wrote {result.out_dir / 'report.html'}")
    if check:
        check_one_seed(loaded, expectations, result.metrics, seed=sim.seed, methods=methods)


#: The estimate file each method writes in ``histloc run``'s folder.
LOC_FILE_NAMES = {"histloc": "loc.mcap", "mcl": "loc_mcl.mcap"}


def parse_methods(text: str) -> list[str]:
    """``"histloc,mcl"`` -> ``["histloc", "mcl"]`` (order kept, duplicates dropped); a usage error else."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in LOC_FILE_NAMES]
    if not names or bad:
        raise click.BadParameter(
            f"expected a comma-separated list of {', '.join(LOC_FILE_NAMES)}, got {text!r}",
            param_hint="--method",
        )
    return list(dict.fromkeys(names))


def check_one_seed(loaded: LoadedScenario, expectations: list[Expectation], metrics: dict[str, Any], *,
                   seed: int, methods: list[str] | None = None) -> None:
    """Check ``expect:`` on one run's metrics; print one line per bound, raise if any failed."""
    from histloc_cli.batch.expectations import (
        aggregate_metrics,
        check_expectations,
        flatten_case_metrics,
        metrics_by_method,
        scenario_has_kidnaps,
    )
    from histloc_cli.errors import ExpectationFailed

    flat = flatten_case_metrics(metrics_by_method(metrics, methods or ["histloc"]),
                                has_kidnaps=scenario_has_kidnaps(loaded))
    outcomes = check_expectations(expectations, seeds=[seed], per_seed=[flat],
                                  aggregates=aggregate_metrics([flat]))
    for outcome in outcomes:
        click.echo(f"{'PASS' if outcome.passed else 'FAIL'}  {outcome.message}")
    failed = [o for o in outcomes if not o.passed]
    if failed:
        raise ExpectationFailed(f"{len(failed)} of {len(outcomes)} expectations of {loaded.path} failed on "
                                f"seed {seed}, first: {failed[0].message}")
