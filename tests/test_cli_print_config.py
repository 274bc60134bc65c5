"""``histloc localize --print-config[=mcl]``: the defaults as YAML that --config reads back unchanged."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from histloc_cli.cli.main import cli


def test_print_config_round_trips_the_defaults(runner: CliRunner, tmp_path: Path) -> None:
    from histloc_cli.localize.config import LocalizerConfig, load_localizer_config

    done = runner.invoke(cli, ["localize", "--print-config"])  # no RUN.mcap, no -o needed
    assert done.exit_code == 0, done.output
    assert done.output.startswith("# histloc localize --method histloc: default settings")
    path = tmp_path / "my_localizer.yaml"
    path.write_text(done.output)
    assert load_localizer_config(path) == LocalizerConfig()


def test_print_config_of_mcl(runner: CliRunner, tmp_path: Path) -> None:
    from histloc_cli.localize.mcl.config import MclConfig, load_mcl_config

    done = runner.invoke(cli, ["localize", "--print-config=mcl"])
    assert done.exit_code == 0, done.output
    path = tmp_path / "mcl.yaml"
    path.write_text(done.output)
    assert load_mcl_config(path) == MclConfig()


def test_print_config_rejects_an_unknown_method(runner: CliRunner) -> None:
    done = runner.invoke(cli, ["localize", "--print-config=kalman"])
    assert done.exit_code == 2 and "kalman" in done.output
