"""Methods in regress: ``methods:`` in scenarios, ``mcl.*`` expectations, comparisons across methods."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from histloc_cli.batch.expectations import (
    aggregate_metrics,
    check_expectations,
    flatten_case_metrics,
    metrics_by_method,
    parse_expectations,
)
from histloc_cli.batch.regress import methods_config_sha256, regress
from histloc_cli.errors import ScenarioError
from histloc_cli.scenario import LoadedScenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / "scenarios" / "smoke.yaml"


def _scenario(tmp: Path, *, methods: list[str] | None, expect: dict, name: str = "s.yaml") -> Path:
    doc = yaml.safe_load(SMOKE.read_text())
    doc["map"]["file"] = str((SMOKE.parent / doc["map"]["file"]).resolve())
    if methods is not None:
        doc["methods"] = methods
    doc["expect"] = expect
    path = tmp / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _loaded(path: Path) -> LoadedScenario:
    text = path.read_text()
    return LoadedScenario(scenario=parse_scenario(text, file=str(path)), path=path, text=text)


def test_methods_default_and_mcl_expectations(tmp_path: Path) -> None:
    both = _scenario(
        tmp_path,
        methods=["histloc", "mcl"],
        expect={
            "mcl.converged": True,
            "mcl.position_rmse_converged_m.mean": {"max": 0.5},
            "mcl.confidently_wrong_s": {"max": 1.0},
        },
    )
    exps = parse_expectations(_loaded(both))
    assert [e.key for e in exps] == [
        "mcl.converged",
        "mcl.position_rmse_converged_m.mean",
        "mcl.confidently_wrong_s",
    ]
    only = _scenario(tmp_path, methods=None, expect={"mcl.converged": True}, name="only.yaml")
    assert _loaded(only).scenario.methods == ["histloc"]
    with pytest.raises(ScenarioError, match="runs only histloc"):
        parse_expectations(_loaded(only))
    assert parse_expectations(_loaded(only), methods=["histloc", "mcl"])[0].key == "mcl.converged"
    with pytest.raises(ScenarioError):
        parse_scenario(yaml.safe_dump({**yaml.safe_load(only.read_text()), "methods": ["amcl"]}))


def test_comparisons_parse_and_reject_bad_forms(tmp_path: Path) -> None:
    path = _scenario(
        tmp_path,
        methods=["histloc", "mcl"],
        expect={
            "histloc.success_rate >= mcl.success_rate": True,
            "histloc.convergence_distance_m <= mcl.convergence_distance_m": True,
        },
    )
    agg, per_seed = parse_expectations(_loaded(path))
    assert (agg.key, agg.op, agg.right_key) == ("histloc.success_rate", ">=", "mcl.success_rate")
    assert agg.name == "histloc.success_rate >= mcl.success_rate"
    assert per_seed.spec.scope.value == "per_seed"
    bad = {
        "histloc.success_rate >= mcl.position_rmse_m": "per-seed",  # aggregate vs per-seed
        "histloc.converged < mcl.converged": "only ==",
        "histloc.success_rate >= mcl.sucess_rate": "unknown metric",
        "histloc.converged == mcl.position_rmse_m": "not comparable",
    }
    for key, message in bad.items():
        p = _scenario(tmp_path, methods=["histloc", "mcl"], expect={key: True}, name="bad.yaml")
        with pytest.raises(ScenarioError, match=message):
            parse_expectations(_loaded(p))
    p = _scenario(
        tmp_path,
        methods=["histloc", "mcl"],
        expect={"histloc.success_rate >= mcl.success_rate": False},
        name="false.yaml",
    )
    with pytest.raises(ScenarioError, match="true"):
        parse_expectations(_loaded(p))


def _case(conv_h: bool, conv_m: bool, d_h: float, d_m: float) -> dict:
    def entry(conv: bool, d: float) -> dict:
        return {"converged": conv, "convergence_distance_m": d if conv else None, "position_rmse_m": 0.2}

    return {
        "run": {"distance_m": 20.0},
        "methods": {"loc": entry(conv_h, d_h), "loc_mcl": entry(conv_m, d_m)},
    }


def test_comparisons_are_checked_per_seed_and_on_aggregates(tmp_path: Path) -> None:
    path = _scenario(
        tmp_path,
        methods=["histloc", "mcl"],
        expect={
            "histloc.success_rate >= mcl.success_rate": True,
            "histloc.convergence_distance_m <= mcl.convergence_distance_m": True,
            "mcl.success_rate": {"min": 0.5},
        },
    )
    exps = parse_expectations(_loaded(path))
    cases = [_case(True, True, 1.0, 5.0), _case(True, False, 2.0, 0.0), _case(True, True, 9.0, 4.0)]
    # the report names estimates after their files (loc, loc_mcl): metrics_by_method maps them to methods
    flat = [flatten_case_metrics(metrics_by_method(c, ["histloc", "mcl"]), has_kidnaps=False) for c in cases]
    assert flat[0]["mcl.success"] is True and flat[1]["mcl.success"] is False
    out = check_expectations(exps, seeds=[1, 2, 3], per_seed=flat, aggregates=aggregate_metrics(flat))
    rate, dist, mcl_rate = out
    assert rate.passed and "1 >= 0.666667" in rate.message
    # seed 2: mcl never converged (not measured) fails; seed 3: 9 > 4 fails
    assert not dist.passed and dist.failing_seeds == (2, 3)
    assert mcl_rate.passed
    worse = [_case(False, True, 0.0, 1.0)] * 3
    flat = [flatten_case_metrics(metrics_by_method(c, ["histloc", "mcl"]), has_kidnaps=False) for c in worse]
    out = check_expectations(exps[:1], seeds=[1, 2, 3], per_seed=flat, aggregates=aggregate_metrics(flat))
    assert not out[0].passed and "does not hold" in out[0].message


def test_cache_key_includes_methods_and_their_configs() -> None:
    base = methods_config_sha256(("histloc",), None, None)
    assert base == methods_config_sha256(("histloc",), None, "filter: {max_particles: 10}\n")  # unused
    both = methods_config_sha256(("histloc", "mcl"), None, None)
    assert len({base, both, methods_config_sha256(("mcl",), None, None)}) == 3
    assert both != methods_config_sha256(("histloc", "mcl"), None, "seed: 1\n")
    assert both != methods_config_sha256(("histloc", "mcl"), "seed: 1\n", None)


@pytest.mark.slow
def test_regress_runs_every_method_of_the_scenario(tmp_path: Path) -> None:
    path = _scenario(
        tmp_path,
        methods=["histloc", "mcl"],
        expect={
            "histloc.converged": True,
            "mcl.position_rmse_m.mean": {"max": 5.0},
            "histloc.position_rmse_m <= mcl.position_rmse_m": True,
            "mcl.success_rate <= histloc.success_rate": True,
        },
    )
    common = {"seeds": 2, "workers": 0, "baselines_dir": None, "cache_dir": tmp_path / "cache"}
    res = regress([path], out_dir=tmp_path / "out", **common)  # type: ignore[arg-type]
    sc = res.scenarios[0]
    assert sc.methods == ("histloc", "mcl") and all(c.ok for c in sc.cases), res.summary_table
    for flat in sc.per_seed:
        assert flat is not None
        assert flat["histloc.position_rmse_m"] is not None and flat["mcl.position_rmse_m"] is not None
        assert flat["mcl.cpu_ms_per_update"] is not None
    assert sc.aggregates["mcl.position_rmse_m.n"] == 2.0
    assert len(sc.expectations) == 4, res.summary_table
    assert "smoke [mcl]" in res.summary_table and "smoke [histloc]" in res.summary_table
    junit = (tmp_path / "out" / "junit.xml").read_text()
    assert "histloc.position_rmse_m &lt;= mcl.position_rmse_m" in junit
    # --method on the command line overrides the scenario; the cache keeps the two apart
    only = regress([path], out_dir=tmp_path / "out2", methods=["histloc", "mcl"], **common)  # type: ignore[arg-type]
    assert only.n_cached == 2
    alone = _scenario(tmp_path, methods=None, expect={"histloc.converged": True}, name="alone.yaml")
    one = regress([alone], out_dir=tmp_path / "out3", **common)  # type: ignore[arg-type]
    assert one.n_cached == 0 and one.scenarios[0].per_seed[0]["mcl.position_rmse_m"] is None  # type: ignore[index]
