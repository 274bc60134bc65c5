"""CLI smoke tests: help and version, light start-up, exit codes, error lines, and an end-to-end simulate."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from conftest import DATA_DIR, REPO_ROOT, SCENARIO_DIR

import histloc_cli
from histloc_cli.cli import options
from histloc_cli.cli.main import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, cli
from histloc_cli.errors import ExpectationFailed, InputError, ScenarioError


def _command_paths(group: click.Group, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for name, cmd in group.commands.items():
        out.append((*prefix, name))
        if isinstance(cmd, click.Group):
            out.extend(_command_paths(cmd, (*prefix, name)))
    return out


COMMANDS = _command_paths(cli)


def test_the_contract_commands_exist() -> None:
    assert {("simulate",), ("localize",), ("report",), ("run",), ("validate",), ("regress",), ("map",),
            ("map", "build"), ("schema",)} <= set(COMMANDS)


@pytest.mark.parametrize("path", [(), *COMMANDS], ids=lambda p: " ".join(p) or "histloc")
def test_help(runner: CliRunner, path: tuple[str, ...]) -> None:
    result = runner.invoke(cli, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("Usage: ")
    assert result.stderr == ""


def test_help_documents_exit_codes(runner: CliRunner) -> None:
    out = runner.invoke(cli, ["--help"]).stdout
    assert "0 success, 1 an expectation failed, 2 bad input or usage" in out
    # commands are listed in pipeline order
    listed = [line.split()[0] for line in out.split("Commands:")[1].strip().splitlines()]
    assert listed[:4] == ["simulate", "localize", "report", "run"]


def test_version(runner: CliRunner) -> None:
    result = runner.invoke(cli, ["--version"])
    assert result.exit_code == 0
    assert result.stdout == f"histloc {histloc_cli.__version__}\n"


HEAVY = ("numpy", "numba", "pydantic", "yaml", "matplotlib", "mcap", "zstandard", "dask", "scipy")


def test_help_imports_nothing_heavy() -> None:
    """``histloc --help`` (and every command's --help) must not import numpy, numba, pydantic, ..."""
    code = (
        "import sys\n"
        "from histloc_cli.cli.main import cli\n"
        f"for args in {[[*p, '--help'] for p in [(), *COMMANDS]]!r}:\n"
        "    try:\n"
        "        cli.main(args=args, prog_name='histloc')\n"
        "    except SystemExit as e:\n"
        "        assert e.code == 0, (args, e.code)\n"
        f"heavy = sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})\n"
        "print('HEAVY', heavy, file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          cwd=REPO_ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "HEAVY []" in proc.stderr, proc.stderr


def test_python_dash_m(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "histloc_cli", "--version"], capture_output=True, text=True,
                          timeout=60)
    assert (proc.returncode, proc.stdout) == (0, f"histloc {histloc_cli.__version__}\n")


# ----------------------------------------------------------------------------------------- exit codes


def test_usage_error_is_2(runner: CliRunner) -> None:
    result = runner.invoke(cli, ["simulate"])
    assert result.exit_code == 2
    assert "Missing argument" in result.stderr
    assert runner.invoke(cli, ["no-such-command"]).exit_code == 2
    assert runner.invoke(cli, ["simulate", "x.yaml", "-o", "r.mcap", "--seed", "-1"]).exit_code == 2


def _raise(exc: BaseException) -> object:
    def boom(*_args: object, **_kwargs: object) -> object:
        raise exc

    return boom


def test_histloc_error_is_one_line_and_2(runner: CliRunner, monkeypatch: pytest.MonkeyPatch) -> None:
    err = ScenarioError("must be > 0, got -3", file="s.yaml", field="robot.sonar.beam_width_deg", line=12,
                        column=5)
    monkeypatch.setattr("histloc_cli.scenario.scenario_json_schema", _raise(err))
    result = runner.invoke(cli, ["schema"])
    assert result.exit_code == 2
    assert result.stderr == "error: s.yaml:12:5: robot.sonar.beam_width_deg: must be > 0, got -3\n"
    assert result.stdout == ""


def test_debug_shows_the_exception(runner: CliRunner, monkeypatch: pytest.MonkeyPatch) -> None:
    err = InputError("boom", file="x")
    monkeypatch.setattr("histloc_cli.scenario.scenario_json_schema", _raise(err))
    result = runner.invoke(cli, ["--debug", "schema"])
    assert result.exception is err  # not swallowed: the runner (or Python) prints the traceback
    monkeypatch.setattr("histloc_cli.scenario.load_scenario", _raise(err))
    result = runner.invoke(cli, ["--debug", "validate", "x.yaml"])
    assert result.exception is err


def test_expectation_failed_is_1(runner: CliRunner, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("histloc_cli.scenario.scenario_json_schema",
                        _raise(ExpectationFailed("histloc.converged expected true on every seed")))
    result = runner.invoke(cli, ["schema"])
    assert result.exit_code == 1
    assert result.stderr == "error: histloc.converged expected true on every seed\n"


def test_keyboard_interrupt_is_130(runner: CliRunner, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("histloc_cli.scenario.scenario_json_schema", _raise(KeyboardInterrupt()))
    result = runner.invoke(cli, ["schema"])
    assert result.exit_code == EXIT_INTERRUPTED == 130
    assert result.stderr == "error: interrupted\n"


def test_broken_pipe_is_quiet(tmp_path: Path) -> None:
    """``histloc schema | head -c0``: the reader is gone before the first write; no traceback."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run([sys.executable, "-m", "histloc_cli", "schema"], stdout=write_end,
                              stderr=subprocess.PIPE, timeout=60)
    finally:
        os.close(write_end)
    assert proc.returncode == EXIT_BROKEN_PIPE
    assert proc.stderr == b""


# --------------------------------------------------------------------------------------------- schema


def test_schema_command(runner: CliRunner, tmp_path: Path) -> None:
    from histloc_cli.scenario import scenario_json_schema

    result = runner.invoke(cli, ["schema"])
    assert result.exit_code == 0
    assert json.loads(result.stdout) == scenario_json_schema()
    out = tmp_path / "sub" / "schema.json"
    assert runner.invoke(cli, ["schema", "-o", str(out)]).exit_code == 0
    assert out.read_text() == result.stdout
    assert [p.name for p in out.parent.iterdir()] == ["schema.json"]  # written atomically, no temp left
    md = runner.invoke(cli, ["schema", "--markdown"])
    assert md.exit_code == 0 and md.stdout.startswith("# Scenario format")


# -------------------------------------------------------------------------------------------- helpers


def test_progress_only_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    class Tty:
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Tty())
    monkeypatch.delenv("CI", raising=False)
    assert options.progress_wanted()
    monkeypatch.setenv("CI", "true")
    assert not options.progress_wanted()
    monkeypatch.setenv("CI", "false")
    assert options.progress_wanted()


def test_no_progress_bar_when_piped(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CI", raising=False)
    with options.progress_bar("x") as bar:  # pytest captures stderr: not a terminal
        assert bar is None


def test_progress_bar_steps() -> None:
    seen: list[int] = []

    class Bar:
        def update(self, n: int) -> None:
            seen.append(n)

    progress = options.ProgressBar(Bar())
    progress(0, 10)
    progress(5, 10)
    progress(5, 10)
    progress(0.75)
    progress(12, 10)  # past the end: clamped
    assert seen == [500, 250, 250] and sum(seen) == options.PROGRESS_STEPS


def test_output_helpers(tmp_path: Path) -> None:
    assert options.prepare_output_file(tmp_path / "a" / "b" / "run.mcap").parent.is_dir()
    with pytest.raises(InputError, match="existing folder"):
        options.prepare_output_file(tmp_path)
    (tmp_path / "f").write_text("")
    with pytest.raises(InputError, match="existing file"):
        options.prepare_output_dir(tmp_path / "f")
    with pytest.raises(InputError, match="log file not found"):
        options.require_file(tmp_path / "none.mcap", what="log")
    with pytest.raises(InputError, match="got a folder"):
        options.require_file(tmp_path, what="log")


def test_missing_inputs_are_one_line(runner: CliRunner, tmp_path: Path) -> None:
    missing = tmp_path / "none.mcap"
    for args in (["localize", str(missing), "-o", str(tmp_path / "l.mcap")],
                 ["report", str(missing), str(missing), "-o", str(tmp_path / "r")],
                 ["map", "build", str(tmp_path / "none.world")],
                 ["regress", str(tmp_path / "none.yaml")]):
        if importlib.util.find_spec(_module_of(args[0])) is None:
            continue
        result = runner.invoke(cli, args)
        assert result.exit_code == 2, (args, result.output)
        lines = result.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and "not found" in lines[0], result.stderr


def _module_of(command: str) -> str:
    return {
        "localize": "histloc_cli.localize",
        "report": "histloc_cli.evaluate.report",
        "map": "histloc_cli.localize",
        "regress": "histloc_cli.batch.regress",
    }[command]


# ---------------------------------------------------------------------------------------- end to end


def _pipeline_ready() -> bool:
    try:
        from histloc_cli.evaluate.report import write_report  # noqa: F401
        from histloc_cli.localize import localize  # noqa: F401
        from histloc_cli.log import writer  # noqa: F401
        from histloc_cli.simulate import simulate  # noqa: F401
    except ImportError:
        return False
    return True


needs_pipeline = pytest.mark.skipif(not _pipeline_ready(), reason="a pipeline stage is not written yet")

SMOKE = SCENARIO_DIR / "smoke.yaml"


def _histloc(*args: str, cwd: Path = REPO_ROOT) -> subprocess.CompletedProcess[str]:
    """Run the real entry point as CI does (CI=true, no TTY)."""
    env = {**os.environ, "CI": "true"}
    return subprocess.run([sys.executable, "-m", "histloc_cli", *args], capture_output=True, text=True,
                          env=env, timeout=300, cwd=cwd)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``histloc simulate scenarios/smoke.yaml --seed 3``, once for this module."""
    out = tmp_path_factory.mktemp("smoke") / "a" / "run.mcap"
    proc = _histloc("simulate", str(SMOKE), "-o", str(out), "--seed", "3")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    assert proc.stderr.startswith(f"simulate: wrote {out} (45 s simulated, seed 3")
    return out


@needs_pipeline
def test_simulate_smoke_end_to_end(smoke_run: Path, tmp_path: Path) -> None:
    """``histloc simulate`` writes a ROS 2 MCAP; the same seed gives the same bytes; no temp file is left."""
    assert [p.name for p in smoke_run.parent.iterdir()] == ["run.mcap"]
    data = smoke_run.read_bytes()
    assert data[:8] == b"\x89MCAP0\r\n" and data[-8:] == b"\x89MCAP0\r\n"
    again = tmp_path / "run.mcap"
    assert _histloc("simulate", str(SMOKE), "-o", str(again), "--seed", "3").returncode == 0
    assert again.read_bytes() == data
    other = tmp_path / "other.mcap"
    assert _histloc("simulate", str(SMOKE), "-o", str(other), "--seed", "4").returncode == 0
    assert other.read_bytes() != data

    from mcap.reader import make_reader

    with smoke_run.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert reader.get_header().profile == "ros2"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = [a.name for a in reader.iter_attachments()]
    assert topics["/sonar/range"] == "sensor_msgs/msg/Range"
    assert topics["/ground_truth/pose"] == "geometry_msgs/msg/PoseStamped"
    assert topics["/odom"] == "nav_msgs/msg/Odometry"
    assert topics["/compass/heading"] == "std_msgs/msg/Float64"
    assert topics["/map"] == "nav_msgs/msg/OccupancyGrid"
    assert {"/tf", "/tf_static"} <= set(topics)
    assert meta["histloc"]["kind"] == "simulation"
    assert meta["histloc"]["seed"] == "3"
    assert meta["histloc"]["scenario_name"] == "smoke"
    assert "scenario.yaml" in attachments


@needs_pipeline
def test_localize_and_report_commands(smoke_run: Path, tmp_path: Path, runner: CliRunner) -> None:
    loc = tmp_path / "loc.mcap"
    result = runner.invoke(cli, ["localize", str(smoke_run), "-o", str(loc)])
    assert result.exit_code == 0, result.output
    assert result.stdout == ""
    assert result.stderr.startswith(f"localize: wrote {loc} (")
    assert loc.read_bytes()[:8] == b"\x89MCAP0\r\n"
    report = tmp_path / "report"
    result = runner.invoke(cli, ["report", str(smoke_run), str(loc), "-o", str(report)])
    assert result.exit_code == 0, result.output
    assert "histloc" in result.stdout and "odometry" in result.stdout  # the summary table
    assert {"metrics.json", "report.html", "report.md", "figures"} <= {p.name for p in report.iterdir()}
    metrics = json.loads((report / "metrics.json").read_text())
    assert json.dumps(metrics)  # plain JSON
    # a localizer config with a typo is one line, exit 2
    bad = tmp_path / "loc.yaml"
    bad.write_text("update_every_readngs: 8\n")
    result = runner.invoke(cli, ["localize", str(smoke_run), "-o", str(tmp_path / "x.mcap"),
                                 "--config", str(bad)])
    assert result.exit_code == 2
    assert result.stderr.startswith(f"error: {bad}:1:1: update_every_readngs: unknown key")
    assert not (tmp_path / "x.mcap").exists()


@needs_pipeline
def test_run_command(tmp_path: Path, runner: CliRunner) -> None:
    out = tmp_path / "out"
    result = runner.invoke(cli, ["run", str(SMOKE), "-o", str(out), "--seed", "2", "--check"])
    assert result.exit_code in (0, 1), result.output  # 1: an expectation failed, reported as such
    assert {"run.mcap", "loc.mcap", "report"} <= {p.name for p in out.iterdir()}
    assert (out / "report" / "report.html").is_file()
    verdicts = [line for line in result.stdout.splitlines() if line.startswith(("PASS", "FAIL"))]
    assert len(verdicts) == 2  # smoke.yaml has two expectations
    assert (result.exit_code == 1) == any(v.startswith("FAIL") for v in verdicts)


@needs_pipeline
def test_map_build_command(tmp_path: Path, runner: CliRunner, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HISTLOC_CACHE", str(tmp_path / "cache"))
    result = runner.invoke(cli, ["map", "build", str(REPO_ROOT / "data" / "smoke.world")])
    assert result.exit_code == 0, result.output
    assert " nodes every " in result.stdout and "cached as" in result.stdout
    assert len(list((tmp_path / "cache").glob("hybrid_map_*.zip"))) == 1


@needs_pipeline
def test_regress_command(tmp_path: Path, runner: CliRunner) -> None:
    junit = tmp_path / "junit.xml"
    result = runner.invoke(cli, ["regress", str(SMOKE), "--seeds", "1", "--workers", "0", "--no-cache",
                                 "--out", str(tmp_path / "out"), "--junit", str(junit)])
    assert result.exit_code in (0, 1), result.output
    assert "smoke" in result.stdout
    assert junit.read_text().startswith("<?xml")
    assert (tmp_path / "out" / "summary.json").is_file()


def test_evaluation_defaults_mirror_the_library() -> None:
    from histloc_cli.evaluate import metrics

    assert options.CONVERGE_THRESHOLD_M == metrics.CONVERGE_THRESHOLD_M
    assert options.WRONG_THRESHOLD_M == metrics.WRONG_THRESHOLD_M
    assert options.RPE_DELTA_M == metrics.RPE_DELTA_M


def test_regress_default_seeds_mirror_the_library() -> None:
    from histloc_cli.batch.regress import DEFAULT_SEEDS
    from histloc_cli.cli import regress as regress_cli

    assert regress_cli.DEFAULT_SEEDS == DEFAULT_SEEDS


def test_seed_bounds(runner: CliRunner) -> None:
    too_big = str(options.MAX_SEED + 1)
    result = runner.invoke(cli, ["simulate", "x.yaml", "-o", "r.mcap", "--seed", too_big])
    assert result.exit_code == 2 and "signed 64-bit" in result.stderr


def test_truncated_log_is_localized_in_part_with_one_warning_line(tmp_path: Path) -> None:
    """A log cut mid-file: localize uses the intact chunks, says so in one 'warning:' line, exits 0."""
    run = tmp_path / "run.mcap"
    sim = subprocess.run(
        [sys.executable, "-m", "histloc_cli", "simulate", str(SCENARIO_DIR / "smoke.yaml"), "-o", str(run)],
        capture_output=True, text=True, check=False,
    )
    assert sim.returncode == 0, sim.stderr
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run.read_bytes()[: run.stat().st_size * 2 // 3])
    out = tmp_path / "loc.mcap"
    res = subprocess.run(
        [sys.executable, "-m", "histloc_cli", "localize", str(cut), "-o", str(out),
         "--map", str(DATA_DIR / "smoke.world")],
        capture_output=True, text=True, check=False,
    )
    assert res.returncode == 0, res.stderr
    warning_lines = [ln for ln in res.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warning_lines) == 1 and "truncated" in warning_lines[0]
    assert "Traceback" not in res.stderr
    assert out.is_file() and out.stat().st_size > 0


def test_localize_no_timing_gives_identical_bytes(tmp_path: Path) -> None:
    """With --no-timing the whole localization log is byte-identical between runs of the same input."""
    run = tmp_path / "run.mcap"
    exe = [sys.executable, "-m", "histloc_cli"]
    subprocess.run([*exe, "simulate", str(SCENARIO_DIR / "smoke.yaml"), "-o", str(run)], check=True)
    outs = []
    for name in ("a.mcap", "b.mcap"):
        out = tmp_path / name
        subprocess.run([*exe, "localize", str(run), "-o", str(out), "--no-timing"], check=True)
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
