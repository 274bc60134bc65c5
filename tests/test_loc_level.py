"""The reported level's rules (histloc_cli.localize.level): each names itself, in its order; the hold; the
reason's way through the log (/diagnostics ``warn_reason``) into the report's ``warn_by_reason``."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENARIO_DIR
from log_fixtures import make_localization_record

from histloc_cli.evaluate.metrics import EvaluationSettings, warn_by_reason
from histloc_cli.localize.config import LocalizerConfig, parse_localizer_config
from histloc_cli.localize.hypotheses import MODE_GLOBAL, MODE_NO_DATA, MODE_TRACKING
from histloc_cli.localize.level import LEARNING_RULES, OK, REASONS, LevelHold, warn_reason
from histloc_cli.log import writer
from histloc_cli.log.errors import CorruptLogError
from histloc_cli.log.reader import load_localization
from histloc_cli.log.writer import write_localization


@dataclass
class _Track:
    """A track state on which every rule holds; each test lets one go at a time."""

    challenged: bool = True
    fit_monitor_only: bool = True
    fit_score: float | None = 0.01
    fit_margin_ema: float | None = -1.0
    fit_margin_near_ema: float | None = -1.0
    margin_bound: float | None = 0.0
    margin_near_bound: float | None = 0.0
    margin_after: float | None = -0.3
    track_travel_m: float = 0.0
    travel_since_global_m: float = 0.0
    track_reported_ok: bool = False
    jumped: bool = True
    pull_ema: np.ndarray | None = field(default_factory=lambda: np.array([1.0, 0.0]))
    new_track: bool = True
    reference: float = 0.5

    def margin_rule(self, *, after: bool = True) -> bool:
        return self.new_track or (after and self.margin_after is not None)

    def unsure_reference_bound(self) -> float:
        return self.reference


def _cfg() -> LocalizerConfig:
    return parse_localizer_config("{imm: {spread_pull_unsure_m: 0.3}}")


def test_each_rule_names_itself_in_its_order() -> None:
    """Letting the rules go one by one walks through REASONS in order, and ends at OK."""
    cfg = _cfg()
    t = _Track()
    seen = [warn_reason(cfg, t, mode=MODE_NO_DATA, sigma_max_m=0.0, compass=True, fit_on=False),
            warn_reason(cfg, t, mode=MODE_GLOBAL, sigma_max_m=0.0, compass=True, fit_on=False)]

    def now(sigma: float = 0.0, compass: bool = False) -> str:
        return warn_reason(cfg, t, mode=MODE_TRACKING, sigma_max_m=sigma, compass=compass, fit_on=False)

    seen.append(now(sigma=1.0))
    steps = [
        ("challenged", False),
        ("fit_score", 0.3),  # above the no-compass bound (0.2), below 0.6 x the reference...
        ("fit_margin_ema", 0.05),  # ... at least the new-track bound 0, below the level's 0.15
        ("reference", 0.1),  # the fit no longer below the log's sure fits
        ("fit_margin_ema", 0.2),  # no far place nearly ties
        ("pull_ema", np.array([0.1, 0.1])),
        ("travel_since_global_m", 20.0),
        ("track_travel_m", 5.0),  # past the sonar's 4 m, not yet past the jump's 6 m
        ("track_travel_m", 7.0),
        ("fit_margin_near_ema", 0.1),
    ]
    for name, value in steps:
        seen.append(now())
        setattr(t, name, value)
    # an old track (past its first metres) that a far place fits clearly better
    t.new_track, t.fit_margin_ema = False, -0.5
    seen.append(now())
    t.fit_margin_ema = 0.0
    seen.append(now())
    assert seen == [*REASONS[:-1], OK]
    assert LEARNING_RULES == {"no_data", "searching", "position_std", "challenged", "fit_poor",
                              "new_track_margin"}


def test_rules_of_a_compass_and_a_laser() -> None:
    """With a compass the travel rules do not hold; on a laser log (fit on) the track needs 3 m, not 4."""
    cfg = _cfg()
    t = _Track(challenged=False, fit_score=0.9, fit_margin_ema=0.5, fit_margin_near_ema=0.5, reference=0.1,
               pull_ema=None, jumped=False, travel_since_global_m=20.0, track_travel_m=3.5)

    def now(compass: bool, fit_on: bool) -> str:
        return warn_reason(cfg, t, mode=MODE_TRACKING, sigma_max_m=0.1, compass=compass, fit_on=fit_on)

    assert now(compass=False, fit_on=False) == "track_travel"
    assert now(compass=False, fit_on=True) == OK
    t.track_travel_m = 0.0
    assert now(compass=True, fit_on=False) == OK
    # with a compass a new track's margin level bound is fit.monitor_margin_unsure_level (0.15)
    t.fit_margin_ema = 0.1
    assert now(compass=True, fit_on=False) == "far_place_ties"


def test_the_hold() -> None:
    """A probation starts after 1 s of WARN; it needs 1 s of updates that every rule lets through, and a dip
    within it starts that count again; a short dip outside a probation costs nothing."""
    hold = LevelHold(1.0, after_warn_s=1.0)
    seq = ["a", "a", "a", "a", OK, OK, OK, OK, "b", OK, OK, OK, OK, OK, "c", OK, OK]
    got = [hold.apply(k * 300_000_000, r) for k, r in enumerate(seq)]
    # WARN from 0 to 0.9 s (0.9 s: no probation yet); ...
    assert got[:5] == ["a", "a", "a", "a", OK]
    hold = LevelHold(1.0, after_warn_s=0.9)
    got = [hold.apply(k * 300_000_000, r) for k, r in enumerate(seq)]
    # ... with 0.9 s it is one: held from 1.2 s, broken at 2.4 s, held again from 2.7 s to 3.6 s, OK from
    # 3.9 s; the dip at 4.2 s is short and outside a probation
    assert got == ["a", "a", "a", "a", "hold", "hold", "hold", "hold", "b", "hold", "hold", "hold", "hold",
                   OK, "c", OK, OK]
    off = LevelHold(0.0, after_warn_s=0.0)
    assert [off.apply(k, r) for k, r in enumerate(["a", OK, OK])] == ["a", OK, OK]
    every = LevelHold(1.0)  # after any WARN
    assert [every.apply(k * 300_000_000, r) for k, r in enumerate(["a", OK, OK, OK, OK, OK])] == [
        "a", "hold", "hold", "hold", "hold", OK]


def test_warn_reasons_travel_through_the_log(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rec = make_localization_record()
    reasons = [OK if lv == 0 else ("searching" if m == "global" else "fit_poor")
               for lv, m in zip(rec.diag_level.tolist(), rec.diag_mode, strict=True)]
    path = tmp_path / "loc.mcap"
    write_localization(replace(rec, diag_reason=reasons), path)
    assert load_localization(path).diag_reason == reasons
    # a localizer that names no rule (MCL, older logs): no key, nothing read back
    write_localization(rec, path)
    assert load_localization(path).diag_reason == []
    with pytest.raises(ValueError, match="diag_reason: expected"):
        write_localization(replace(rec, diag_reason=reasons[:-1]), tmp_path / "short.mcap")
    # a log where only some statuses name their rule is corrupt
    real, calls = writer._diagnostic_message, itertools.count()
    monkeypatch.setattr(writer, "_diagnostic_message",
                        lambda *a: real(*a[:-1], a[-1] if next(calls) % 2 else None))
    part = tmp_path / "part.mcap"
    write_localization(replace(rec, diag_reason=reasons), part)
    with pytest.raises(CorruptLogError, match="warn_reason"):
        load_localization(part)


def test_warn_by_reason_sums() -> None:
    reason = np.array(["", "fit_poor", "fit_poor", "searching", "", "hold"], dtype=object)
    hold = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    err = np.array([0.1, 0.2, 2.0, 0.7, 3.0, 0.3])
    got = warn_by_reason(reason, hold, err, EvaluationSettings())
    assert got == {
        "fit_poor": {"warn_s": 5.0, "right_s": 2.0, "wrong_s": 3.0},
        "hold": {"warn_s": 6.0, "right_s": 6.0, "wrong_s": 0.0},
        "searching": {"warn_s": 4.0, "right_s": 0.0, "wrong_s": 0.0},
    }


@pytest.mark.slow
def test_a_replay_names_the_rule_of_every_warn_and_the_report_sums_them(tmp_path: Path) -> None:
    """``histloc run`` on the smoke scenario: every WARN update names a rule, every OK one none, and the
    report's table adds up to the time at WARN."""
    from click.testing import CliRunner

    from histloc_cli.cli.main import cli

    out = tmp_path / "run"
    result = CliRunner().invoke(cli, ["run", str(SCENARIO_DIR / "smoke.yaml"), "-o", str(out), "--seed", "2"])
    assert result.exit_code == 0, result.output
    loc_path = out / "loc.mcap"
    loc = load_localization(loc_path)
    assert len(loc.diag_reason) == loc.pose_t_ns.size
    assert all((r == OK) == (lv == 0) for r, lv in zip(loc.diag_reason, loc.diag_level.tolist(), strict=True))
    assert set(loc.diag_reason) - {OK} <= set(REASONS) and "searching" in loc.diag_reason
    metrics_path = out / "report" / "metrics.json"
    h = json.loads(metrics_path.read_text())["methods"]["histloc"]
    rows = h["warn_by_reason"]
    assert rows["searching"]["warn_s"] > 0
    assert all(v["right_s"] + v["wrong_s"] <= v["warn_s"] + 1e-9 for v in rows.values())
    md = (out / "report" / "report.md").read_text()
    assert "## Why histloc's level was WARN" in md and "| `searching` |" in md
