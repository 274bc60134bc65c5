"""The report directory: contents, determinism, names, and bad input that must leave DIR untouched.

The MCAP reader is replaced by a lookup of synthetic records (``eval_fixtures``), so these tests check the
report's own logic; ``test_eval_mcap.py`` goes through real files.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import eval_fixtures as fx
import numpy as np
import pytest

from histloc_cli.errors import HistlocError, InputError, LogFormatError
from histloc_cli.evaluate import report as rep
from histloc_cli.evaluate.report import (
    RunMismatchError,
    build_report,
    estimate_names,
    metrics_json_bytes,
    write_report,
)


@pytest.fixture(scope="module")
def records() -> dict[str, Any]:
    run = fx.make_run()
    other_seed = fx.make_run(seed=8)
    other_scenario = fx.make_run(name="another_room")
    loc = fx.make_localization(run)
    return {
        "run": run,
        "loc": loc,
        "slow": fx.make_localization(run, script=fx.Script(converge_s=12.0, sigma_m=0.1, seed=3)),
        "other_seed_loc": fx.make_localization(other_seed),
        "other_scenario_loc": fx.make_localization(other_scenario),
        "empty_run": replace(run, gt_t_ns=np.zeros(0, np.int64), gt_pose=np.zeros((0, 3))),
        "no_pose_loc": replace(loc, pose_t_ns=np.zeros(0, np.int64), pose=np.zeros((0, 3))),
        "no_odom_run": replace(
            run, odom_t_ns=np.zeros(0, np.int64), odom_pose=np.zeros((0, 3)), odom_twist=np.zeros((0, 2))
        ),
        "anonymous_loc": replace(loc, source_metadata={}, metadata={}, source_log=""),
        "renamed_source_loc": replace(loc, source_metadata={}, metadata={}, source_log="elsewhere.mcap"),
        "mcl_loc": replace(
            fx.make_localization(run, script=fx.Script(converge_s=10.0, seed=5)), metadata={"method": "mcl"}
        ),
    }


@pytest.fixture()
def files(tmp_path: Path, records: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    """A file per record (content irrelevant); the report's readers return the record by file stem."""
    paths = {}
    for key in records:
        p = tmp_path / "in" / f"{key}.mcap"
        p.parent.mkdir(exist_ok=True)
        p.write_bytes(b"stand-in")
        paths[key] = p

    def read(path: Path) -> Any:
        return records[Path(path).stem]

    monkeypatch.setattr(rep, "_read_simulation", read)
    monkeypatch.setattr(rep, "_read_localization", read)
    return paths


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, records: dict[str, Any]) -> tuple[Path, Path, Any]:
    base = tmp_path_factory.mktemp("built")
    a = build_report(
        records["run"],
        {"histloc": records["loc"]},
        base / "a",
        run_file="run.mcap",
        loc_files={"histloc": "loc.mcap"},
    )
    build_report(
        records["run"],
        {"histloc": records["loc"]},
        base / "b",
        run_file="run.mcap",
        loc_files={"histloc": "loc.mcap"},
    )
    return base / "a", base / "b", a


def test_directory_contents(built: tuple[Path, Path, Any]) -> None:
    a, _b, result = built
    names = set(result.files)
    assert {
        "metrics.json",
        "report.html",
        "report.md",
        "tum/histloc.tum",
        "tum/histloc.gt.tum",
        "tum/ground_truth.tum",
        "figures/trajectories.png",
        "figures/errors.png",
        "figures/fig6_orientation.png",
        "figures/hypotheses.png",
        "figures/fig1_local_grid_histloc.png",
        "figures/fig3_polar_histloc.png",
        "figures/fig5_belief_histloc.png",
    } <= names
    assert sorted(str(p.relative_to(a)) for p in a.rglob("*") if p.is_file()) == list(result.files)
    assert not [p for p in a.parent.iterdir() if p.name.startswith(".")]  # no temporary folder left
    for f in result.files:
        if f.endswith(".png"):
            assert (a / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_input_same_bytes(built: tuple[Path, Path, Any]) -> None:
    a, b, result = built
    for f in result.files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_metrics_json_is_sorted_nan_free_and_matches_result(built: tuple[Path, Path, Any]) -> None:
    a, _b, result = built
    text = (a / "metrics.json").read_text()
    data = json.loads(text)
    assert text == json.dumps(data, sort_keys=True, indent=2) + "\n"
    assert "NaN" not in text and "Infinity" not in text
    assert data == result.metrics
    assert data["methods"]["histloc"]["convergence_time_s"] == 8.0
    assert data["inputs"] == {
        "run": "run.mcap",
        "estimates": {"histloc": {"file": "loc.mcap", "source_log": "run.mcap"}},
    }
    assert data["methods"]["histloc"]["position_nees_mean"] is not None
    assert data["methods"]["odometry"]["position_nees_mean"] is None


def test_json_formatting_rules() -> None:
    out = json.loads(
        metrics_json_bytes(
            {
                "b": float("nan"),
                "a": np.float64(1 / 3),
                "c": np.int32(4),
                "d": [np.bool_(True), -0.0, float("inf")],
            }
        )
    )
    assert out == {"a": 0.333333333333, "b": None, "c": 4, "d": [True, 0.0, None]}
    assert list(out) == ["a", "b", "c", "d"]


def test_html_is_self_contained_and_shows_every_figure(built: tuple[Path, Path, Any]) -> None:
    a, _b, result = built
    page = (a / "report.html").read_text()
    n_png = sum(1 for f in result.files if f.startswith("figures/"))
    assert page.count('src="data:image/png;base64,') == n_png
    assert not re.search(r'(src|href)="(?!data:)', page)  # nothing loaded from outside the file
    assert "no SE(2) alignment" in page
    md = (a / "report.md").read_text()
    assert md.count("](figures/") == n_png
    assert "| histloc |" in md and "`position_rmse_m`" in md
    assert "ground truth interpolated at the estimate's own stamp" in md


def test_summary_table_lists_every_method(built: tuple[Path, Path, Any]) -> None:
    _a, _b, result = built
    lines = result.summary.splitlines()
    assert lines[0].startswith("eval_room_loop (seed 7)")
    assert lines[1].split()[:3] == ["method", "samples", "pos"]
    assert set(lines[3]) == {"-"}
    assert [line.split()[0] for line in lines[4:]] == ["histloc", "odometry", "compass"]
    assert "t_recov" in lines[1] and "[deg]" in lines[2]


def test_write_report_names_several_estimates_after_their_files(
    files: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "two"
    result = write_report(files["run"], [files["loc"], files["slow"]], out, converge_threshold_m=0.5)
    assert list(result.metrics["methods"]) == ["compass", "loc", "odometry", "slow"]  # sorted in JSON
    assert [line.split()[0] for line in result.summary.splitlines()[4:]] == [
        "loc",
        "slow",
        "odometry",
        "compass",
    ]
    assert (out / "figures" / "fig5_belief_slow.png").is_file()
    assert result.metrics["methods"]["slow"]["convergence_time_s"] == pytest.approx(12.0)


def test_names() -> None:
    assert estimate_names(["x/a.mcap"]) == ["histloc"]
    assert estimate_names(["x/a.mcap", "b.mcap"]) == ["a", "b"]
    # named by method; file stems only where two files share a method
    assert estimate_names(["a.mcap"], ["mcl"]) == ["mcl"]
    assert estimate_names(["a.mcap", "b.mcap"], ["histloc", "mcl"]) == ["histloc", "mcl"]
    assert estimate_names(["a.mcap", "b.mcap", "c.mcap"], ["histloc", "mcl", "histloc"]) == ["a", "mcl", "c"]
    with pytest.raises(InputError, match="baseline"):
        estimate_names(["a.mcap"], ["odometry"])
    with pytest.raises(InputError, match="two estimate files are named 'a'"):
        estimate_names(["x/a.mcap", "y/a.mcap"])
    with pytest.raises(InputError, match="baseline"):
        estimate_names(["odometry.mcap", "b.mcap"])


@pytest.mark.parametrize(
    ("run_key", "loc_key", "error", "pattern"),
    [
        (
            "run",
            "other_seed_loc",
            RunMismatchError,
            r"other_seed_loc\.mcap: metadata\.source_seed: .*seed 8.*seed 7",
        ),
        (
            "run",
            "other_scenario_loc",
            RunMismatchError,
            r"metadata\.source_scenario_sha256: this estimate file",
        ),
        ("empty_run", "loc", LogFormatError, r"empty_run\.mcap: /ground_truth/pose: the run is empty"),
        ("run", "no_pose_loc", LogFormatError, r"no_pose_loc\.mcap: /localization/pose: has no localization"),
        (
            "run",
            "renamed_source_loc",
            RunMismatchError,
            r"renamed_source_loc\.mcap: metadata\.source_log: .*'elsewhere\.mcap', not 'run\.mcap'",
        ),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    files: dict[str, Path],
    tmp_path: Path,
    run_key: str,
    loc_key: str,
    error: type[HistlocError],
    pattern: str,
) -> None:
    out = tmp_path / "out"
    with pytest.raises(error) as info:
        write_report(files[run_key], [files[loc_key]], out)
    message = str(info.value)
    assert re.search(pattern, message), message
    assert "\n" not in message
    assert info.value.exit_code == 2
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]


def test_missing_file_and_bad_option(files: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nope.mcap: run log not found"):
        write_report(tmp_path / "nope.mcap", [files["loc"]], tmp_path / "out")
    with pytest.raises(InputError, match="--converge-threshold-m: must be a finite number"):
        write_report(files["run"], [files["loc"]], tmp_path / "out", converge_threshold_m=0.0)
    with pytest.raises(InputError, match="no estimate file"):
        write_report(files["run"], [], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_reader_failure_becomes_one_line(
    files: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(path: Path) -> Any:
        raise KeyError("chunk index\nsecond line")

    monkeypatch.setattr(rep, "_read_simulation", broken)
    with pytest.raises(LogFormatError, match=r"run\.mcap: cannot read this file as a run log") as info:
        write_report(files["run"], [files["loc"]], tmp_path / "out")
    assert "\n" not in str(info.value)


def test_foreign_directory_is_never_replaced(files: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    with pytest.raises(InputError, match="is not a histloc report directory"):
        write_report(files["run"], [files["loc"]], out)
    assert (out / "thesis.tex").read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]


def test_old_report_is_replaced_and_a_failure_keeps_it(
    files: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import histloc_cli.evaluate.figures as figures

    out = tmp_path / "report"
    out.mkdir()  # an empty folder (as `histloc report` prepares it) is fine
    write_report(files["run"], [files["loc"]], out)
    old = (out / "metrics.json").read_bytes()
    # a crash while drawing: the old report stays complete, no temporary folder is left behind
    original = figures.render_figures

    def crash(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("disk full")

    monkeypatch.setattr(figures, "render_figures", crash)
    with pytest.raises(RuntimeError):
        write_report(files["run"], [files["slow"]], out)
    assert (out / "metrics.json").read_bytes() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "report"]
    # a good run replaces the old report
    monkeypatch.setattr(figures, "render_figures", original)
    write_report(files["run"], [files["slow"]], out)
    new = json.loads((out / "metrics.json").read_text())
    assert new["methods"]["histloc"]["convergence_time_s"] == pytest.approx(12.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "report"]


def test_methods_are_named_by_their_metadata_side_by_side(files: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "methods"
    result = write_report(files["run"], [files["loc"], files["mcl_loc"]], out)
    assert list(result.metrics["methods"]) == ["compass", "histloc", "mcl", "odometry"]
    rows = [line.split()[0] for line in result.summary.splitlines()[4:]]
    assert rows == ["histloc", "mcl", "odometry", "compass"]
    assert result.metrics["methods"]["mcl"]["convergence_time_s"] == pytest.approx(10.0)
    md = (out / "report.md").read_text()
    assert "| histloc |" in md and "| mcl |" in md and "d_lock" in md


def test_run_without_odometry_and_estimate_that_says_nothing_about_its_run(
    files: dict[str, Path], tmp_path: Path
) -> None:
    # no odometry: no baselines, no error; an estimate file without source identity: evaluated unchecked
    result = write_report(files["no_odom_run"], [files["anonymous_loc"]], tmp_path / "no_odom")
    assert set(result.metrics["methods"]) == {"histloc"}
    assert "no odometry" in result.metrics["baselines"]
    assert result.metrics["methods"]["histloc"]["convergence_time_s"] == 8.0


def test_new_metrics_are_in_the_documents(built: tuple[Path, Path, Any]) -> None:
    a, _b, result = built
    h = result.metrics["methods"]["histloc"]
    for key in (
        "held_lock_time_s",
        "held_lock_distance_m",
        "position_rmse_after_lock_m",
        "orientation_rmse_after_lock_deg",
        "fraction_over_1m_after_lock",
    ):
        assert key in h
        assert f"`{key}`" in (a / "report.md").read_text()
        assert f"<code>{key}</code>" in (a / "report.html").read_text()
    assert "d_lock" in result.summary and "lock RMSE" in result.summary
