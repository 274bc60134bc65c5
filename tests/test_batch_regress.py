"""regress orchestration with fake case functions: outputs, failures, exit codes, cache, baselines, Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest
from test_batch_fakes import fake_case, not_a_mapping, write_scenario

from histloc_cli.batch.case import CaseStatus
from histloc_cli.batch.regress import discover_suite, regress, update_baselines
from histloc_cli.errors import InputError

GOOD_EXPECT = {
    "histloc.converged": True,
    "histloc.position_rmse_converged_m": {"max": 0.15},
    "histloc.success_rate": {"min": 0.9},
}


def _run(tmp_path: Path, scenarios: list[Path], **kw: Any):  # type: ignore[no-untyped-def]
    kw.setdefault("workers", 0)
    kw.setdefault("seeds", 3)
    kw.setdefault("out_dir", tmp_path / "out")
    kw.setdefault("cache_dir", tmp_path / "cache")
    kw.setdefault("baselines_dir", tmp_path / "baselines")
    return regress(scenarios, case_fn=fake_case, **kw)


def test_passing_batch_writes_summary_md_and_junit(tmp_path: Path) -> None:
    a = write_scenario(tmp_path / "sc", "alpha", description="fake: rmse=0.05", expect=GOOD_EXPECT, seed=10)
    b = write_scenario(tmp_path / "sc", "beta", expect={"histloc.orientation_rmse_deg.mean": {"max": 2.0}})
    seen: list[tuple[str, int, int, int]] = []
    result = _run(
        tmp_path, [a, b], progress=lambda o, done, total: seen.append((o.scenario_name, o.seed, done, total))
    )
    assert result.exit_code == 0 and result.passed
    assert sorted((s, seed) for s, seed, _d, _t in seen) == [
        ("alpha", 10),
        ("alpha", 11),
        ("alpha", 12),
        ("beta", 0),
        ("beta", 1),
        ("beta", 2),
    ]
    assert [d for _s, _seed, d, _t in seen] == [1, 2, 3, 4, 5, 6] and {t for *_x, t in seen} == {6}
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary == result.summary and summary["complete"] is True and summary["exit_code"] == 0
    alpha = summary["scenarios"][0]
    assert alpha["name"] == "alpha" and alpha["seeds"] == [10, 11, 12] and alpha["status"] == "PASS"
    assert [c["seed"] for c in alpha["cases"]] == [10, 11, 12]
    # rmse = 0.05 + 0.01 * (seed % 5): 0.05, 0.06, 0.07
    assert alpha["aggregates"]["histloc.position_rmse_converged_m.mean"] == pytest.approx(0.06)
    assert alpha["aggregates"]["histloc.success_rate"] == 1.0
    assert [e["passed"] for e in alpha["expectations"]] == [True, True, True]
    table = result.summary_table
    assert table.splitlines()[0].startswith("scenario") and "alpha" in table and "PASS:" in table
    assert "0.060±" in table
    md = (tmp_path / "out" / "summary.md").read_text()
    assert "| alpha |" in md and "`histloc.success_rate`" in md
    root = ET.parse(tmp_path / "out" / "junit.xml").getroot()
    assert root.get("tests") == "4" and root.get("failures") == "0" and root.get("errors") == "0"
    assert [s.get("name") for s in root.findall("testsuite")] == ["alpha", "beta"]
    execution = json.loads((tmp_path / "out" / "execution.json").read_text())
    assert [c["cached"] for c in execution["cases"]] == [False] * 6
    # served from the cache, the run writes the same summary and JUnit bytes again
    before = {n: (tmp_path / "out" / n).read_bytes() for n in ("summary.json", "summary.md", "junit.xml")}
    again = _run(tmp_path, [a, b])
    assert again.n_cached == 6
    assert {n: (tmp_path / "out" / n).read_bytes() for n in before} == before
    assert [c["cached"] for c in again.execution["cases"]] == [True] * 6


def test_failed_expectation_and_failed_cases_never_stop_the_batch(tmp_path: Path) -> None:
    bad = write_scenario(
        tmp_path / "sc", "bad", description="fake: rmse=0.2 raise=1 exit=2 noconv=3", expect=GOOD_EXPECT
    )
    good = write_scenario(tmp_path / "sc", "good", expect=GOOD_EXPECT)
    result = _run(tmp_path, [bad, good], seeds=5, workers=2, junit_path=tmp_path / "ci" / "j.xml")
    assert result.exit_code == 1
    by_name = {r.name: r for r in result.scenarios}
    statuses = {c.seed: c.status for c in by_name["bad"].cases}
    assert statuses == {
        0: CaseStatus.ok,
        1: CaseStatus.error,
        2: CaseStatus.crashed,
        3: CaseStatus.ok,
        4: CaseStatus.ok,
    }
    err = by_name["bad"].cases[1].error or ""
    assert "RuntimeError: fake failure for seed 1" in err
    assert "exit code 7" in (by_name["bad"].cases[2].error or "")
    assert by_name["good"].passed() and all(c.ok for c in by_name["good"].cases)
    failed = {e.expectation.key for e in by_name["bad"].failed_expectations}
    assert failed == {"histloc.converged", "histloc.position_rmse_converged_m", "histloc.success_rate"}
    assert by_name["bad"].aggregates["histloc.success_rate"] == pytest.approx(2 / 5)
    root = ET.parse(tmp_path / "ci" / "j.xml").getroot()
    bad_suite = root.find("testsuite[@name='bad']")
    assert bad_suite is not None and bad_suite.get("errors") == "2" and bad_suite.get("failures") == "3"
    error_case = bad_suite.find("testcase[@name='seed 1']/error")
    assert error_case is not None and "Traceback" in (error_case.text or "")
    assert "FAIL bad: expect.histloc.success_rate" in result.summary_table
    assert "ERROR bad seed 2 (crashed)" in result.summary_table and "histloc run" in result.summary_table


def test_bad_scenarios_are_reported_up_front_and_the_rest_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = tmp_path / "calls.txt"
    monkeypatch.setenv("HISTLOC_FAKE_CALLS", str(calls))
    typo = write_scenario(tmp_path / "sc", "typo", expect={"histloc.position_rmse_conv_m": {"max": 0.1}})
    good = write_scenario(tmp_path / "sc", "good", expect=GOOD_EXPECT)
    twin = write_scenario(tmp_path / "sc2", "good", expect=GOOD_EXPECT)
    missing = tmp_path / "nope.yaml"
    result = _run(tmp_path, [typo, good, twin, missing], seeds=2)
    assert result.exit_code == 2
    invalid = [r for r in result.scenarios if r.invalid]
    assert len(invalid) == 3
    assert "expect.histloc.position_rmse_conv_m" in (invalid[0].error or "") and "typo.yaml:" in (
        invalid[0].error or ""
    )
    assert "already used" in (invalid[1].error or "")
    assert "not found" in (invalid[2].error or "")
    ran = sorted(line.split()[:2] for line in calls.read_text().splitlines())
    assert ran == [["good", "0"], ["good", "1"]]
    assert "INVALID typo:" in result.summary_table
    root = ET.parse(tmp_path / "out" / "junit.xml").getroot()
    assert root.get("errors") == "3"


def test_cache_recomputes_only_what_changed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = tmp_path / "calls.txt"
    monkeypatch.setenv("HISTLOC_FAKE_CALLS", str(calls))
    a = write_scenario(tmp_path / "sc", "a", description="fake: raise=2", expect=GOOD_EXPECT)
    b = write_scenario(tmp_path / "sc", "b", expect=GOOD_EXPECT)
    first = _run(tmp_path, [a, b])
    assert first.n_cached == 0 and len(calls.read_text().splitlines()) == 6
    second = _run(tmp_path, [a, b])
    assert second.n_cached == 5  # the failed case is never cached
    assert [line.split()[:2] for line in calls.read_text().splitlines()[6:]] == [["a", "2"]]
    assert first.summary == second.summary
    b.write_text(b.read_text().replace("duration_s: 30.0", "duration_s: 31.0"))
    before = len(calls.read_text().splitlines())
    third = _run(tmp_path, [a, b])
    new = sorted(line.split()[:2] for line in calls.read_text().splitlines()[before:])
    assert new == [["a", "2"], ["b", "0"], ["b", "1"], ["b", "2"]]
    assert third.n_cached == 2
    no_cache = _run(tmp_path, [a, b], cache_dir=None)
    assert no_cache.n_cached == 0


def test_local_processes_give_the_same_results_as_in_process(tmp_path: Path) -> None:
    a = write_scenario(tmp_path / "sc", "a", description="fake: rmse=0.07 noconv=2", expect=GOOD_EXPECT)
    b = write_scenario(tmp_path / "sc", "b", description="fake: sleep=0.01", expect=GOOD_EXPECT)
    serial = _run(tmp_path, [a, b], seeds=4, cache_dir=None, out_dir=tmp_path / "o1")
    local = _run(tmp_path, [a, b], seeds=4, cache_dir=None, out_dir=tmp_path / "o2", workers=2)
    assert serial.exit_code == local.exit_code == 1
    assert serial.summary == local.summary
    workers = {c["worker"] for c in local.execution["cases"]}
    assert len(workers) == 2 and str(os.getpid()) not in {w.split(":")[1] for w in workers}


def test_case_timeout_kills_the_case_only(tmp_path: Path) -> None:
    s = write_scenario(
        tmp_path / "sc", "slow", description="fake: hang=1", expect={"histloc.converged": True}
    )
    result = _run(tmp_path, [s], workers=1, case_timeout_s=1.0)
    statuses = [c.status for c in result.scenarios[0].cases]
    assert statuses == [CaseStatus.ok, CaseStatus.timeout, CaseStatus.ok]
    assert result.exit_code == 1


def test_case_function_returning_garbage_is_a_failed_case(tmp_path: Path) -> None:
    s = write_scenario(tmp_path / "sc", "g", expect={"histloc.converged": True})
    result = regress(
        [s], case_fn=not_a_mapping, workers=0, seeds=1, out_dir=None, cache_dir=None, baselines_dir=None
    )
    case = result.scenarios[0].cases[0]
    assert case.status is CaseStatus.error and "expected a metrics mapping" in (case.error or "")
    assert result.summary_json is None and result.junit_xml is None


def test_baselines_update_then_flag_regressions(tmp_path: Path) -> None:
    s = write_scenario(
        tmp_path / "sc", "office", description="fake: rmse=0.1", expect={"histloc.converged": True}
    )
    upd = update_baselines(
        [s],
        case_fn=fake_case,
        workers=0,
        seeds=3,
        out_dir=tmp_path / "out",
        cache_dir=tmp_path / "cache",
        baselines_dir=tmp_path / "baselines",
    )
    assert upd.exit_code == 0 and [p.name for p in upd.baselines_written] == ["office.json"]
    assert "BASELINES UPDATED:" in upd.summary_table and "written to" in upd.summary_table
    doc = json.loads((tmp_path / "baselines" / "office.json").read_text())
    assert doc["seeds"] == [0, 1, 2]
    assert doc["metrics"]["histloc.position_rmse_converged_m.mean"] == pytest.approx(0.11)
    same = _run(tmp_path, [s])
    assert same.exit_code == 0 and same.scenarios[0].baseline_checks
    assert not same.scenarios[0].baseline_regressions
    s.write_text(s.read_text().replace("rmse=0.1", "rmse=0.2"))
    worse = _run(tmp_path, [s])
    assert worse.exit_code == 1
    assert sorted(c.key for c in worse.scenarios[0].baseline_regressions) == [
        "histloc.position_rmse_converged_m.mean",
        "histloc.position_rmse_m.mean",
    ]
    assert "the scenario file changed" in (worse.scenarios[0].baseline_note or "")
    assert "FAIL office: baseline histloc.position_rmse_converged_m.mean" in worse.summary_table
    assert _run(tmp_path, [s], fail_on_baseline=False).exit_code == 0
    other_seeds = _run(tmp_path, [s], seeds=[5, 6], fail_on_baseline=False)
    assert "no seed in common with the baseline (seeds 0..2)" in (
        other_seeds.scenarios[0].baseline_note or ""
    )
    assert other_seeds.scenarios[0].baseline_warnings and "WARN office: baseline" in other_seeds.summary_table
    subset = _run(tmp_path, [s], seeds=[1, 2])  # a CI subset of the baseline's seeds compares exactly
    assert "compared on the 2 seed(s)" in (subset.scenarios[0].baseline_note or "")
    assert subset.scenarios[0].baseline_regressions
    root = ET.parse(tmp_path / "out" / "junit.xml").getroot()
    assert root.find("testsuite/testcase[@name='baseline.histloc.success_rate']") is not None
    # a scenario with a failed case keeps its old baseline
    s.write_text(s.read_text().replace("rmse=0.2", "rmse=0.2 raise=1"))
    kept = update_baselines(
        [s],
        case_fn=fake_case,
        workers=0,
        seeds=3,
        out_dir=None,
        cache_dir=None,
        baselines_dir=tmp_path / "baselines",
    )
    assert kept.exit_code == 1 and kept.baselines_written == ()
    assert "baseline of office not updated: 1 case(s) failed" in kept.summary_table
    assert json.loads((tmp_path / "baselines" / "office.json").read_text()) == doc


def test_suite_discovery_and_option_errors(tmp_path: Path) -> None:
    suite = tmp_path / "scenarios"
    write_scenario(suite, "with", expect={"histloc.converged": True})
    write_scenario(suite, "without")
    (suite / "broken.yaml").write_text("name: [unclosed\n")
    (suite / "map.yaml").write_text("image: m.pgm\nresolution: 0.05\n")
    assert [p.name for p in discover_suite(suite)] == ["broken.yaml", "with.yaml"]
    result = regress(
        case_fn=fake_case,
        suite_dir=suite,
        workers=0,
        seeds=1,
        out_dir=None,
        cache_dir=None,
        baselines_dir=None,
    )
    assert [r.name for r in result.scenarios] == ["broken", "with"] and result.exit_code == 2
    with pytest.raises(InputError, match="scenario folder not found"):
        discover_suite(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no scenario with an expect"):
        regress(case_fn=fake_case, suite_dir=tmp_path / "empty", out_dir=None)
    s = suite / "with.yaml"
    with pytest.raises(InputError, match="--seeds must be >= 1"):
        regress([s], seeds=0, case_fn=fake_case, out_dir=None)
    with pytest.raises(InputError, match="without repeats"):
        regress([s], seeds=[1, 1], case_fn=fake_case, out_dir=None)
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(InputError, match="cannot create the output folder"):
        regress([s], out_dir=blocker / "out", case_fn=fake_case)
    with pytest.raises(InputError, match="localizer configuration"):
        regress([s], localizer_config=tmp_path / "nope.yaml", case_fn=fake_case, out_dir=None)
    bad_config = tmp_path / "loc.yaml"
    bad_config.write_text("no_such_setting: 3\n")
    with pytest.raises(InputError, match="no_such_setting") as info:
        regress([s], localizer_config=bad_config, case_fn=fake_case, out_dir=None)
    assert str(info.value).startswith(f"{bad_config}:1:1: no_such_setting: ")


_INTERRUPT_SCRIPT = textwrap.dedent("""
    import signal
    import sys
    # a shell's background job starts with SIGINT ignored, and Python then keeps it ignored: restore it
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.path.insert(0, {tests!r})
    from pathlib import Path
    from test_batch_fakes import fake_case, write_scenario
    from histloc_cli.batch.regress import regress
    tmp = Path({tmp!r})
    expect = {{"histloc.converged": True}}
    s = write_scenario(tmp / "sc", "slow", description={description!r}, expect=expect)
    regress([s], seeds=40, workers=2, case_fn=fake_case, out_dir=tmp / "out", cache_dir=tmp / "cache",
            baselines_dir=None, junit_path=tmp / "j.xml")
""")


def test_ctrl_c_leaves_no_results_claiming_to_be_complete(tmp_path: Path) -> None:
    calls = tmp_path / "calls.txt"
    script = _INTERRUPT_SCRIPT.format(
        tests=str(Path(__file__).parent), tmp=str(tmp_path), description="fake: sleep=0.4"
    )
    env = dict(os.environ, HISTLOC_FAKE_CALLS=str(calls))
    proc = subprocess.Popen(
        [sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    cache_v1 = tmp_path / "cache" / "v1"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and len(list(cache_v1.rglob("*.json"))) < 2:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode != 0 and b"KeyboardInterrupt" in err
    assert not (tmp_path / "out" / "summary.json").exists()
    assert not (tmp_path / "out" / "summary.md").exists()
    assert not (tmp_path / "j.xml").exists()
    leftovers = [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
    assert leftovers == []
    entries = list(cache_v1.rglob("*.json"))
    assert 2 <= len(entries) < 40
    for entry in entries:
        assert json.loads(entry.read_text())["metrics"]["run"]["scenario"] == "slow"
    # the workers are gone too
    pids = {int(line.split()[2]) for line in calls.read_text().splitlines()}
    time.sleep(0.2)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_killed_parent_takes_its_workers_along(tmp_path: Path) -> None:
    calls = tmp_path / "calls.txt"
    # both workers are inside a case that sleeps a minute when the parent is killed
    script = _INTERRUPT_SCRIPT.format(
        tests=str(Path(__file__).parent), tmp=str(tmp_path), description="fake: hang=0,1"
    )
    env = dict(os.environ, HISTLOC_FAKE_CALLS=str(calls))
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    pids: set[int] = set()
    while time.monotonic() < deadline and len(pids) < 2:
        time.sleep(0.05)
        if calls.exists():
            pids = {int(line.split()[2]) for line in calls.read_text().splitlines() if line.count(" ") == 2}
    assert len(pids) == 2
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.monotonic() + 10
    alive = set(pids)
    while alive and time.monotonic() < deadline:
        for pid in list(alive):
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                alive.discard(pid)
        time.sleep(0.05)
    assert alive == set()
    assert not (tmp_path / "out" / "summary.json").exists()


def test_localizer_config_travels_with_the_case_and_keys_the_cache(tmp_path: Path) -> None:
    s = write_scenario(tmp_path / "sc", "c", expect={"histloc.converged": True})
    config = tmp_path / "loc.yaml"
    config.write_text("{}\n")
    first = _run(tmp_path, [s], seeds=1, localizer_config=config)
    assert first.n_cached == 0 and first.exit_code == 0
    assert _run(tmp_path, [s], seeds=1, localizer_config=config).n_cached == 1
    assert _run(tmp_path, [s], seeds=1).n_cached == 0  # the defaults are another configuration
    config.write_text("# tuned\n{}\n")
    assert _run(tmp_path, [s], seeds=1, localizer_config=config).n_cached == 0


def test_a_worker_that_cannot_start_says_why(tmp_path: Path) -> None:
    # spawn re-runs an unguarded main script in every worker, which then cannot start
    script = tmp_path / "unguarded.py"
    script.write_text(
        textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from pathlib import Path
        from test_batch_fakes import fake_case, write_scenario
        from histloc_cli.batch.regress import regress
        s = write_scenario(Path({str(tmp_path)!r}) / "sc", "u", expect={{"histloc.converged": True}})
        r = regress([s], seeds=1, workers=1, case_fn=fake_case, out_dir=None, cache_dir=None,
                    baselines_dir=None)
        print("RESULT", r.exit_code, r.scenarios[0].cases[0].status.value, r.scenarios[0].cases[0].error)
    """)
    )
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT"))
    assert line.startswith("RESULT 1 crashed the worker process could not start")
    assert "if __name__ == '__main__'" in line
