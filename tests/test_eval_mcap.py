"""The report on real MCAP files (histloc's writer and reader) and through the ``histloc report`` command."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import eval_fixtures as fx
import numpy as np
import pytest
from click.testing import CliRunner

from histloc_cli.evaluate.metrics import evaluate_run
from histloc_cli.evaluate.report import RunMismatchError, write_report

writer = pytest.importorskip("histloc_cli.log.writer")


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    base = tmp_path_factory.mktemp("logs")
    run = fx.make_run(duration_s=40.0, kidnap_s=25.0)
    loc = fx.make_localization(run, source_log="run.mcap")
    other = fx.make_run(duration_s=40.0, kidnap_s=25.0, seed=99)
    writer.write_simulation(run, base / "run.mcap")
    writer.write_localization(loc, base / "loc.mcap")
    writer.write_localization(fx.make_localization(other), base / "other_seed.mcap")
    return {"base": base, "run": run, "loc": loc}


def assert_close(got: Any, want: Any, where: str) -> None:
    """Equal structure and values; floats within 1e-9 (yaw travels as a quaternion, ~1e-15 rad, and
    metrics.json rounds to 12 significant digits)."""
    if isinstance(want, dict):
        assert set(got) == set(want), where
        for key in want:
            assert_close(got[key], want[key], f"{where}.{key}")
    elif isinstance(want, list):
        assert len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_close(g, w, f"{where}[{i}]")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9), where
    else:
        assert got == want, where


def test_metrics_from_files_equal_metrics_from_records(logs: dict[str, Any]) -> None:
    base = logs["base"]
    result = write_report(base / "run.mcap", [base / "loc.mcap"], base / "report")
    direct = json.loads(json.dumps(evaluate_run(logs["run"], {"histloc": logs["loc"]})))
    got = result.metrics
    assert_close(got["methods"], direct["methods"], "methods")
    assert_close(got["run"], direct["run"], "run")
    assert got["run"]["seed"] == 7 and got["run"]["scenario"] == "eval_room_loop"
    assert got["inputs"]["estimates"]["histloc"] == {"file": "loc.mcap", "source_log": "run.mcap"}


def test_estimate_of_another_seed_is_rejected(logs: dict[str, Any]) -> None:
    base = logs["base"]
    with pytest.raises(RunMismatchError, match=r"other_seed\.mcap: metadata\.source_seed: .*seed 99"):
        write_report(base / "run.mcap", [base / "other_seed.mcap"], base / "mismatch")
    assert not (base / "mismatch").exists()


def test_run_given_as_estimate_is_one_clear_line(logs: dict[str, Any]) -> None:
    base = logs["base"]
    from histloc_cli.errors import HistlocError

    with pytest.raises(HistlocError) as info:
        write_report(base / "run.mcap", [base / "run.mcap"], base / "swapped")
    assert "run.mcap" in str(info.value) and "\n" not in str(info.value)
    assert not (base / "swapped").exists()


def test_empty_run_and_missing_topics_are_one_line_each(logs: dict[str, Any]) -> None:
    from mcap.writer import Writer

    from histloc_cli.errors import LogFormatError

    base = logs["base"]
    run = logs["run"]
    empty = replace(run, gt_t_ns=np.zeros(0, np.int64), gt_pose=np.zeros((0, 3)))
    writer.write_simulation(empty, base / "empty.mcap")
    with pytest.raises(LogFormatError, match=r"empty\.mcap: /ground_truth/pose: the run is empty"):
        write_report(base / "empty.mcap", [base / "loc.mcap"], base / "out_empty")
    # a localization log with its metadata but none of its topics
    with open(base / "topicless.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        w.add_metadata("histloc", {"kind": "localization"})
        w.finish()
    with pytest.raises(LogFormatError, match=r"topicless\.mcap: .*/localization/pose") as info:
        write_report(base / "run.mcap", [base / "topicless.mcap"], base / "out_topics")
    assert "\n" not in str(info.value)
    assert not (base / "out_empty").exists() and not (base / "out_topics").exists()


def test_cli_report_exit_codes(logs: dict[str, Any]) -> None:
    main = pytest.importorskip("histloc_cli.cli.main")
    base = logs["base"]
    runner = CliRunner()
    ok = runner.invoke(
        main.cli, ["report", str(base / "run.mcap"), str(base / "loc.mcap"), "-o", str(base / "cli_ok")]
    )
    assert ok.exit_code == 0, ok.output
    assert "pos RMSE" in ok.stdout and "histloc" in ok.stdout  # the summary table
    assert (base / "cli_ok" / "metrics.json").is_file()
    bad = runner.invoke(
        main.cli,
        ["report", str(base / "run.mcap"), str(base / "other_seed.mcap"), "-o", str(base / "cli_bad")],
    )
    assert bad.exit_code == 2
    lines = [line for line in bad.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "source_seed" in lines[0]
    out = Path(base / "cli_bad")
    assert not out.exists() or not any(out.iterdir())  # nothing half-written


def test_generic_reader_gives_the_simulation_readers_metrics_to_the_byte(logs: dict[str, Any]) -> None:
    """A histloc simulation log read as any ROS 2 log (topic by topic, no SimulationRecord) gives the
    same metrics.json bytes for every method and the same run numbers; only ``run.source`` is added."""
    from histloc_cli.evaluate.metrics import evaluate
    from histloc_cli.evaluate.report import metrics_json_bytes
    from histloc_cli.evaluate.truth import (
        SOURCE_HISTLOC,
        SOURCE_SIMULATION,
        RunTopics,
        _load_generic,
        load_run,
    )
    from histloc_cli.log.reader import LogReader

    path = logs["base"] / "run.mcap"
    sim = load_run(path)
    assert sim.source == SOURCE_SIMULATION
    with LogReader(path) as r:
        generic = _load_generic(r, path, RunTopics(), r.metadata()["histloc"], r.topics())
    assert generic.source == SOURCE_HISTLOC and generic.seed == 7 and len(generic.record.kidnaps) == 1
    a = evaluate(sim, {"histloc": logs["loc"]}).metrics
    b = evaluate(generic, {"histloc": logs["loc"]}).metrics
    assert metrics_json_bytes(a["methods"]) == metrics_json_bytes(b["methods"])
    assert b["run"].pop("source")["truth_topic"] == "/ground_truth/pose"
    assert metrics_json_bytes(a["run"]) == metrics_json_bytes(b["run"])
