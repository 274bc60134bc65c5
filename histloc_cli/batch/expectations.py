"""Metric names, statistics across seeds, and the scenario's ``expect:`` block.

A scenario bounds metrics in its ``expect:`` mapping; ``histloc regress`` checks them::

    expect:
      histloc.converged: true                      # every seed
      histloc.position_rmse_converged_m: {max: 0.15}   # every seed
      histloc.success_rate: {min: 0.98}            # across seeds
      histloc.orientation_rmse_deg.mean: {max: 3.0}    # across seeds

Metric names
------------
*Per-seed metrics* ``METHOD.KEY`` are the report keys of DESIGN.md ("Report") for ``METHOD`` in
``histloc`` (the paper's histogram method), ``mcl`` (Monte Carlo localization, ``histloc localize --method
mcl``; only in scenarios whose ``methods:`` lists it), ``odometry``, ``compass``:

==============================  =======  ==========================================================
key                             type     meaning
==============================  =======  ==========================================================
``position_rmse_m``             number   position RMSE over the whole run [m]
``position_rmse_converged_m``   number   position RMSE after convergence [m]
``orientation_rmse_deg``        number   orientation RMSE [deg]
``convergence_time_s``          number   time of convergence [s]
``convergence_distance_m``      number   distance travelled until convergence [m]
``recovery_distance_m``         number   distance travelled from a kidnap to recovery [m] (kidnaps only)
``converged``                   bool     the position error fell below the threshold and stayed there
``recovered``                   bool     converged again after every kidnap (kidnaps only)
``success``                     bool     derived: ``converged`` and, when the scenario kidnaps the
                                         robot, ``recovered``
``cpu_ms_per_update``           number   localizer CPU time per update [ms] (``histloc`` only; timing)
==============================  =======  ==========================================================

and every other key of ``metrics.json`` (``histloc_cli.evaluate.metrics.METRIC_DEFINITIONS``):
``position_mean_m``, ``position_median_m``, ``position_max_m``, ``position_std_m``, the same four for
``orientation_*_deg``, ``orientation_rmse_converged_deg``, ``relative_error_per_m``,
``relative_yaw_error_deg_per_m``, ``recovery_time_s``, ``samples``, ``relative_error_pairs``,
``held_lock_time_s``, ``held_lock_distance_m``, ``position_rmse_after_lock_m``,
``orientation_rmse_after_lock_deg``, ``fraction_over_1m_after_lock``, and for
the localizers ``histloc`` and ``mcl`` only
``position_nees_mean``, ``confidently_wrong_s``, ``confidently_wrong_fraction``,
``cpu_ms_per_update_{median,p95,max}``, ``updates``, ``hypotheses_{mean,max,final}``;
plus ``run.duration_s`` and ``run.distance_m``. A per-seed bound must hold for *every* seed; a seed whose
case failed, or that did not measure the metric (``position_rmse_converged_m`` of a run that never
converged), fails it.

*Aggregate metrics* summarize the seeds of one scenario:

* ``METHOD.success_rate``, ``METHOD.converged_rate``, ``METHOD.recovered_rate``: the fraction of seeds
  [0..1]; a failed case counts as a failure; undefined when every case ran and none measured it.
  ``.ci95_low`` / ``.ci95_high`` give the Wilson score interval (95 %), e.g.
  ``histloc.success_rate.ci95_low``.
* ``METHOD.KEY.STAT`` and ``run.KEY.STAT`` for every numeric per-seed key, ``STAT`` one of ``mean``,
  ``std`` (sample, ddof = 1), ``min``, ``max``, ``median``, ``ci95_low`` / ``ci95_high`` (Student-t
  interval of the mean, 95 %) and ``n`` (seeds that measured it). Statistics use the seeds that measured
  the metric; an aggregate nobody measured fails its bound.

Comparisons across methods
--------------------------
A key of the form ``LEFT OP RIGHT`` with the value ``true`` compares two metrics, ``OP`` one of ``<``,
``<=``, ``>``, ``>=``, ``==``::

    expect:
      histloc.success_rate >= mcl.success_rate: true                     # aggregates: checked once
      histloc.position_rmse_converged_m.mean <= mcl.position_rmse_converged_m.mean: true
      histloc.convergence_distance_m <= mcl.convergence_distance_m: true  # per seed: on every seed

Both sides must be metrics of the catalogue of the same scope (two per-seed metrics, checked on every
seed, or two aggregates, checked once) and of comparable types (numbers and rates with any ``OP``,
booleans with ``==`` only). A side that was not measured fails the comparison. ``==`` on numbers holds
within :data:`EQUALS_TOLERANCE`.

Bounds
------
A bound is ``{min: A}``, ``{max: B}``, both, or ``{equals: V}``; a bare ``true``/``false`` means
``{equals: ...}``. Boolean metrics take only ``true``/``false`` (or ``{equals: true}``); numbers take
``min``/``max``/``equals`` (``equals`` on a number compares within :data:`EQUALS_TOLERANCE`). Rates must
be bounded inside [0, 1]; metrics that cannot be negative reject a negative ``max``; ``recovered`` and
``recovery_distance_m`` need a kidnap event in the scenario. Any other name or shape is a
:class:`~histloc_cli.errors.ScenarioError` naming the file, line and ``expect.<key>``.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import yaml

from histloc_cli.errors import ScenarioError
from histloc_cli.scenario import Bound, KidnapEvent, LoadedScenario

METHODS: tuple[str, ...] = ("histloc", "mcl", "odometry", "compass")
#: The localization methods (estimate files); the others are the report's built-in baselines.
LOCALIZERS: tuple[str, ...] = ("histloc", "mcl")
#: Comparison operators of ``LEFT OP RIGHT`` keys (two-character ones first, for parsing).
COMPARE_OPS: tuple[str, ...] = ("<=", ">=", "==", "<", ">")

#: ``equals`` on a number holds within this absolute difference (floats from JSON round trips).
EQUALS_TOLERANCE = 1e-9

#: Two-sided confidence level of every interval in the summary.
CONFIDENCE = 0.95

STATISTICS: tuple[str, ...] = ("mean", "std", "min", "max", "median", "ci95_low", "ci95_high", "n")
RATE_STATISTICS: tuple[str, ...] = ("ci95_low", "ci95_high")


class ValueType(StrEnum):
    number = "number"
    boolean = "boolean"
    rate = "rate"  # a number in [0, 1]


class Scope(StrEnum):
    per_seed = "per_seed"  # checked on every seed
    aggregate = "aggregate"  # checked once on the statistics across seeds


@dataclass(frozen=True)
class MetricSpec:
    """What one metric name means."""

    key: str  # e.g. "histloc.position_rmse_converged_m.mean"
    scope: Scope
    value_type: ValueType
    base: str  # the per-seed key it derives from, e.g. "histloc.position_rmse_converged_m"
    statistic: str | None  # "mean", ..., None for per-seed keys and plain rates
    nonnegative: bool
    needs_kidnap: bool
    timing: bool  # machine-dependent (CPU time): excluded from cross-executor equality and baselines
    unit: str  # "m", "deg", "s", "ms", "1", "" (booleans)


_N, _B = ValueType.number, ValueType.boolean
# Per-seed key of every method -> (type, unit, needs a kidnap, timing). The keys are those of
# ``histloc_cli.evaluate.metrics.METRIC_DEFINITIONS`` (a test keeps the two in step) plus ``success``.
_METHOD_KEYS: dict[str, tuple[ValueType, str, bool, bool]] = {
    "samples": (_N, "1", False, False),
    "position_rmse_m": (_N, "m", False, False),
    "position_mean_m": (_N, "m", False, False),
    "position_median_m": (_N, "m", False, False),
    "position_max_m": (_N, "m", False, False),
    "position_std_m": (_N, "m", False, False),
    "orientation_rmse_deg": (_N, "deg", False, False),
    "orientation_mean_deg": (_N, "deg", False, False),
    "orientation_median_deg": (_N, "deg", False, False),
    "orientation_max_deg": (_N, "deg", False, False),
    "orientation_std_deg": (_N, "deg", False, False),
    "converged": (_B, "", False, False),
    "convergence_time_s": (_N, "s", False, False),
    "convergence_distance_m": (_N, "m", False, False),
    "position_rmse_converged_m": (_N, "m", False, False),
    "orientation_rmse_converged_deg": (_N, "deg", False, False),
    "position_nees_mean": (_N, "1", False, False),
    "relative_error_per_m": (_N, "1", False, False),
    "relative_yaw_error_deg_per_m": (_N, "deg", False, False),
    "relative_error_pairs": (_N, "1", False, False),
    "recovered": (_B, "", True, False),
    "recovery_time_s": (_N, "s", True, False),
    "recovery_distance_m": (_N, "m", True, False),
    "held_lock_time_s": (_N, "s", False, False),
    "held_lock_distance_m": (_N, "m", False, False),
    "position_rmse_after_lock_m": (_N, "m", False, False),
    "orientation_rmse_after_lock_deg": (_N, "deg", False, False),
    "fraction_over_1m_after_lock": (_N, "1", False, False),
    "confidently_wrong_s": (_N, "s", False, False),
    "confidently_wrong_fraction": (_N, "1", False, False),
    "cpu_ms_per_update": (_N, "ms", False, True),
    "cpu_ms_per_update_median": (_N, "ms", False, True),
    "cpu_ms_per_update_p95": (_N, "ms", False, True),
    "cpu_ms_per_update_max": (_N, "ms", False, True),
    "updates": (_N, "1", False, False),
    "hypotheses_mean": (_N, "1", False, False),
    "hypotheses_max": (_N, "1", False, False),
    "hypotheses_final": (_N, "1", False, False),
    "success": (_B, "", False, False),
}
# Measured for localizers only (they need /diagnostics or a covariance), so not for odometry and compass.
_HISTLOC_ONLY = frozenset(
    {
        "position_nees_mean",
        "confidently_wrong_s",
        "confidently_wrong_fraction",
        "cpu_ms_per_update",
        "cpu_ms_per_update_median",
        "cpu_ms_per_update_p95",
        "cpu_ms_per_update_max",
        "updates",
        "hypotheses_mean",
        "hypotheses_max",
        "hypotheses_final",
    }
)
_RUN_KEYS: dict[str, str] = {"duration_s": "s", "distance_m": "m"}
# boolean per-seed key -> name of its rate
_RATES: dict[str, str] = {
    "success": "success_rate",
    "converged": "converged_rate",
    "recovered": "recovered_rate",
}


def _build_catalogue() -> dict[str, MetricSpec]:
    out: dict[str, MetricSpec] = {}

    def add_numeric(base: str, unit: str, needs_kidnap: bool, timing: bool) -> None:
        out[base] = MetricSpec(
            base, Scope.per_seed, ValueType.number, base, None, True, needs_kidnap, timing, unit
        )
        for stat in STATISTICS:
            # every statistic of a non-negative metric is non-negative (std and n too)
            out[f"{base}.{stat}"] = MetricSpec(
                f"{base}.{stat}",
                Scope.aggregate,
                ValueType.number,
                base,
                stat,
                True,
                needs_kidnap,
                timing,
                "1" if stat == "n" else unit,
            )

    for method in METHODS:
        for key, (vtype, unit, needs_kidnap, timing) in _METHOD_KEYS.items():
            if key in _HISTLOC_ONLY and method not in LOCALIZERS:
                continue
            base = f"{method}.{key}"
            if vtype is ValueType.number:
                add_numeric(base, unit, needs_kidnap, timing)
                continue
            out[base] = MetricSpec(
                base, Scope.per_seed, ValueType.boolean, base, None, False, needs_kidnap, False, ""
            )
            rate = f"{method}.{_RATES[key]}"
            out[rate] = MetricSpec(
                rate, Scope.aggregate, ValueType.rate, base, None, True, needs_kidnap, False, "1"
            )
            for stat in RATE_STATISTICS:
                out[f"{rate}.{stat}"] = MetricSpec(
                    f"{rate}.{stat}",
                    Scope.aggregate,
                    ValueType.rate,
                    base,
                    stat,
                    True,
                    needs_kidnap,
                    False,
                    "1",
                )
    for key, unit in _RUN_KEYS.items():
        add_numeric(f"run.{key}", unit, False, False)
    return out


#: Every metric name an ``expect:`` block may use, to its meaning.
CATALOGUE: dict[str, MetricSpec] = _build_catalogue()


def metric_spec(key: str) -> MetricSpec | None:
    """The meaning of metric ``key``, or None when no such metric exists."""
    return CATALOGUE.get(key)


def per_seed_keys() -> list[str]:
    """Names of every per-seed metric, sorted."""
    return sorted(k for k, s in CATALOGUE.items() if s.scope is Scope.per_seed)


# --------------------------------------------------------------------------------- per-seed flattening


def flatten_case_metrics(metrics: Mapping[str, Any], *, has_kidnaps: bool) -> dict[str, float | bool | None]:
    """Flat per-seed metrics ``{"histloc.converged": True, "run.distance_m": 41.2, ...}``.

    ``metrics`` is the evaluation dict ``{"run": {...}, "methods": {"histloc": {...}, ...}}`` (DESIGN.md
    "Report"); ``cpu_ms_per_update`` may sit in the ``histloc`` entry or at the top level. Adds the derived
    ``METHOD.success``. Keys the evaluation did not produce map to None; non-finite numbers become None.
    """
    flat: dict[str, float | bool | None] = {}
    methods = metrics.get("methods", {})
    run = metrics.get("run", {})
    for key, spec in CATALOGUE.items():
        if spec.scope is not Scope.per_seed:
            continue
        head, _, tail = key.partition(".")
        if head == "run":
            raw: Any = run.get(tail) if isinstance(run, Mapping) else None
        elif tail == "success":
            continue
        else:
            entry = methods.get(head, {}) if isinstance(methods, Mapping) else {}
            raw = entry.get(tail) if isinstance(entry, Mapping) else None
            if raw is None and tail == "cpu_ms_per_update":
                raw = metrics.get("cpu_ms_per_update")
        flat[key] = _coerce(raw, spec.value_type)
    for method in METHODS:
        converged = flat.get(f"{method}.converged")
        recovered = flat.get(f"{method}.recovered")
        if converged is None:
            flat[f"{method}.success"] = None
        else:
            flat[f"{method}.success"] = bool(converged) and (not has_kidnaps or recovered is True)
    return flat


def _coerce(raw: Any, vtype: ValueType) -> float | bool | None:
    if raw is None:
        return None
    if vtype is ValueType.boolean:
        return bool(raw)
    try:
        value = float(raw)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


# ------------------------------------------------------------------------------------------- statistics


def student_t_quantile(p: float, df: int) -> float:
    """Quantile ``t`` with ``P(T <= t) = p`` of Student's t distribution with ``df`` degrees of freedom.

    Inverts the CDF ``F(t) = 1 - I_x(df/2, 1/2) / 2`` (``x = df / (df + t^2)``, ``t > 0``; ``I`` the
    regularized incomplete beta function) by bisection to machine precision.
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    if p < 0.5:
        return -student_t_quantile(1.0 - p, df)
    if p == 0.5:
        return 0.0
    lo, hi = 0.0, 1.0
    while _student_t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _student_t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


def _student_t_cdf(t: float, df: int) -> float:
    x = df / (df + t * t)
    tail = 0.5 * _regularized_incomplete_beta(0.5 * df, 0.5, x)
    return 1.0 - tail if t >= 0 else tail


def _regularized_incomplete_beta(a: float, b: float, x: float) -> float:
    """``I_x(a, b)`` by its continued fraction (modified Lentz), using the symmetry for large ``x``."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x > (a + 1.0) / (a + b + 2.0):
        return 1.0 - _regularized_incomplete_beta(b, a, 1.0 - x)
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    frac = d
    for m in range(1, 500):
        # even step
        num = m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m))
        d = 1.0 + num * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + num / c if abs(c) > tiny else 1.0 + num / tiny
        frac *= d * c
        # odd step
        num = -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))
        d = 1.0 + num * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + num / c if abs(c) > tiny else 1.0 + num / tiny
        delta = d * c
        frac *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return math.exp(log_front) * frac / a


def normal_quantile(p: float) -> float:
    """Standard normal quantile, as the limit of :func:`student_t_quantile` (bisection on ``erf``)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    lo, hi = -40.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if 0.5 * math.erfc(-mid / math.sqrt(2.0)) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def wilson_interval(successes: int, n: int, *, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a proportion ``successes / n`` (``n >= 1``)."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes}/{n}")
    z = normal_quantile(0.5 + confidence / 2.0)
    p_hat = successes / n
    denom = 1.0 + z * z / n
    centre = (p_hat + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p_hat * (1.0 - p_hat) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def describe_values(values: Sequence[float], *, confidence: float = CONFIDENCE) -> dict[str, float | None]:
    """``mean, std, min, max, median, ci95_low, ci95_high, n`` of ``values`` (None where undefined).

    ``std`` is the sample standard deviation (ddof = 1); the interval is ``mean +- t * std / sqrt(n)`` with
    ``t`` the Student-t quantile for ``n - 1`` degrees of freedom. Sums use ``math.fsum``, so the result does
    not depend on the order in which cases finished.
    """
    vals = sorted(float(v) for v in values)
    n = len(vals)
    out: dict[str, float | None] = dict.fromkeys(STATISTICS)
    out["n"] = float(n)
    if n == 0:
        return out
    mean = math.fsum(vals) / n
    out["mean"] = mean
    out["min"] = vals[0]
    out["max"] = vals[-1]
    out["median"] = vals[n // 2] if n % 2 else 0.5 * (vals[n // 2 - 1] + vals[n // 2])
    if n >= 2:
        std = math.sqrt(math.fsum((v - mean) ** 2 for v in vals) / (n - 1))
        half = student_t_quantile(0.5 + confidence / 2.0, n - 1) * std / math.sqrt(n)
        out["std"] = std
        out["ci95_low"] = mean - half
        out["ci95_high"] = mean + half
    else:
        out["std"] = None
    return out


def aggregate_metrics(
    per_seed: Sequence[Mapping[str, float | bool | None] | None],
) -> dict[str, float | None]:
    """Every aggregate metric of the catalogue from the flat per-seed metrics of one scenario.

    ``per_seed`` has one entry per seed; None stands for a failed case (counts as a failure in every rate,
    is left out of every other statistic). Keys are the aggregate names (``histloc.success_rate``,
    ``histloc.position_rmse_m.mean``, ...).
    """
    out: dict[str, float | None] = {}
    n_cases = len(per_seed)
    for key, spec in CATALOGUE.items():
        if spec.scope is not Scope.per_seed:
            continue
        if spec.value_type is ValueType.boolean:
            method, _, tail = key.partition(".")
            rate_key = f"{method}.{_RATES[tail]}"
            hits = sum(1 for m in per_seed if m is not None and m.get(key) is True)
            ran = [m for m in per_seed if m is not None]
            never_measured = bool(ran) and len(ran) == n_cases and all(m.get(key) is None for m in ran)
            if n_cases == 0 or never_measured:  # e.g. recovered in a scenario without kidnaps
                out[rate_key] = out[f"{rate_key}.ci95_low"] = out[f"{rate_key}.ci95_high"] = None
                continue
            lo, hi = wilson_interval(hits, n_cases)
            out[rate_key] = hits / n_cases
            out[f"{rate_key}.ci95_low"] = lo
            out[f"{rate_key}.ci95_high"] = hi
            continue
        values = [v for m in per_seed if m is not None and isinstance(v := m.get(key), float)]
        for stat, value in describe_values(values).items():
            out[f"{key}.{stat}"] = value
    return out


# ------------------------------------------------------------------------------------------ expectations


@dataclass(frozen=True)
class Expectation:
    """One validated entry of a scenario's ``expect:`` block: a bound on ``key``, or with ``op`` set a
    comparison ``key OP right_key`` of two metrics."""

    key: str
    spec: MetricSpec
    min: float | None
    max: float | None
    equals: bool | float | None
    line: int | None  # line of the key in the scenario file
    op: str | None = None  # comparison: one of COMPARE_OPS
    right_key: str | None = None
    right_spec: MetricSpec | None = None

    @property
    def name(self) -> str:
        """The ``expect:`` key as written: the metric, or ``LEFT OP RIGHT``."""
        return self.key if self.op is None else f"{self.key} {self.op} {self.right_key}"

    def describe(self) -> str:
        """The bound as text: ``<= 0.15``, ``>= 0.98``, ``in [0.1, 0.2]``, ``== true``, ``>= mcl.x``."""
        if self.op is not None:
            return f"{self.op} {self.right_key}"
        if self.equals is not None:
            return f"== {str(self.equals).lower() if isinstance(self.equals, bool) else _fmt(self.equals)}"
        if self.min is not None and self.max is not None:
            return f"in [{_fmt(self.min)}, {_fmt(self.max)}]"
        if self.max is not None:
            return f"<= {_fmt(self.max)}"
        return f">= {_fmt(self.min)}"

    def holds(self, value: float | bool | None) -> bool:
        """Whether ``value`` satisfies the bound (a missing value never does)."""
        if value is None:
            return False
        if self.equals is not None:
            if isinstance(self.equals, bool) or isinstance(value, bool):
                return isinstance(value, bool) and isinstance(self.equals, bool) and value == self.equals
            return abs(float(value) - float(self.equals)) <= EQUALS_TOLERANCE
        if isinstance(value, bool):
            return False
        if self.min is not None and value < self.min:
            return False
        return not (self.max is not None and value > self.max)

    def compares(self, left: float | bool | None, right: float | bool | None) -> bool:
        """Whether ``left OP right`` holds (comparisons only; a missing side never does)."""
        if left is None or right is None or self.op is None:
            return False
        if isinstance(left, bool) or isinstance(right, bool):
            return self.op == "==" and isinstance(left, bool) and isinstance(right, bool) and left == right
        a, b = float(left), float(right)
        if self.op == "==":
            return abs(a - b) <= EQUALS_TOLERANCE
        return {"<": a < b, "<=": a <= b, ">": a > b, ">=": a >= b}[self.op]


def _fmt(value: float | bool | None) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return str(value).lower()
    return f"{value:.6g}"


def _expect_lines(text: str) -> dict[str, int]:
    """Line (1-based) of every key of the top-level ``expect`` mapping in scenario ``text``."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return {}
    if not isinstance(root, yaml.MappingNode):
        return {}
    for key_node, value_node in root.value:
        if getattr(key_node, "value", None) == "expect" and isinstance(value_node, yaml.MappingNode):
            return {str(k.value): k.start_mark.line + 1 for k, _v in value_node.value}
    return {}


def _split_comparison(key: str) -> tuple[str, str, str] | None:
    """``"a >= b"`` -> ("a", ">=", "b"); None when ``key`` has no comparison operator."""
    for op in COMPARE_OPS:
        left, sep, right = key.partition(f" {op} ")
        if sep:
            return left.strip(), op, right.strip()
    return None


def _lookup(key: str, fail: Any, methods: Sequence[str]) -> MetricSpec:
    """The catalogue entry of ``key``, or the ScenarioError ``fail`` builds (unknown, method not run)."""
    spec = CATALOGUE.get(key)
    if spec is None:
        close = difflib.get_close_matches(key, list(CATALOGUE), n=1, cutoff=0.75)
        hint = (
            f"; did you mean {close[0]!r}?"
            if close
            else (
                "; expected METHOD.KEY or an aggregate such as histloc.success_rate or "
                "histloc.position_rmse_m.mean (METHOD: histloc, mcl, odometry, compass; keys in README)"
            )
        )
        raise fail(f"unknown metric {key!r}{hint}")
    head = key.partition(".")[0]
    if head in LOCALIZERS and head not in methods:
        raise fail(
            f"{key} is never measured: the scenario runs only {', '.join(methods)} "
            f"(add {head} to its methods: list, or pass --method)"
        )
    return spec


def _parse_comparison(key: str, raw: Any, parts: tuple[str, str, str], fail: Any, line: int | None,
                      methods: Sequence[str], has_kidnaps: bool) -> Expectation:
    left, op, right = parts
    if raw is not True:
        raise fail(f"a comparison holds or not; expected `{key}: true`")
    specs = []
    for side in (left, right):
        spec = _lookup(side, fail, methods)
        if spec.needs_kidnap and not has_kidnaps:
            raise fail(f"the scenario has no kidnap event, so {spec.base} is never measured")
        specs.append(spec)
    ls, rs = specs
    if ls.scope is not rs.scope:
        raise fail(f"{left} is {ls.scope.value.replace('_', '-')} but {right} is "
                   f"{rs.scope.value.replace('_', '-')}; compare two per-seed metrics or two aggregates")
    if (ls.value_type is ValueType.boolean) != (rs.value_type is ValueType.boolean):
        raise fail(f"{left} and {right} are not comparable (a boolean and a number)")
    if ls.value_type is ValueType.boolean and op != "==":
        raise fail(f"{left} is true or false; only == compares booleans")
    return Expectation(key=left, spec=ls, min=None, max=None, equals=None, line=line, op=op, right_key=right,
                       right_spec=rs)


def parse_expectations(loaded: LoadedScenario, *, methods: Sequence[str] | None = None) -> list[Expectation]:
    """Validate the ``expect:`` block of ``loaded`` against the metric catalogue (in file order).

    ``methods``: the localization methods that will run (default: the scenario's ``methods:``); a metric
    of a method that does not run is an error. Raises :class:`ScenarioError` naming the file, line and
    ``expect.<key>`` for an unknown metric, a bound of the wrong type or one that can never hold.
    """
    lines = _expect_lines(loaded.text)
    has_kidnaps = scenario_has_kidnaps(loaded)
    run_methods = (
        list(methods) if methods is not None else list(getattr(loaded.scenario, "methods", ["histloc"]))
    )
    out: list[Expectation] = []
    for key, raw in loaded.scenario.expect.items():
        line = lines.get(key)

        def fail(message: str, key: str = key, line: int | None = line) -> ScenarioError:
            return ScenarioError(message, file=loaded.path, field=f"expect.{key}", line=line)

        parts = _split_comparison(key)
        if parts is not None:
            out.append(_parse_comparison(key, raw, parts, fail, line, run_methods, has_kidnaps))
            continue
        head = key.partition(".")[0]
        spec = CATALOGUE.get(key)
        if spec is not None and head in LOCALIZERS and head not in run_methods:
            _lookup(key, fail, run_methods)
        if spec is None:
            close = difflib.get_close_matches(key, list(CATALOGUE), n=1, cutoff=0.75)
            hint = (
                f"; did you mean {close[0]!r}?"
                if close
                else (
                    "; expected METHOD.KEY or an aggregate such as histloc.success_rate or "
                    "histloc.position_rmse_m.mean (METHOD: histloc, mcl, odometry, compass; keys in README)"
                )
            )
            raise fail(f"unknown metric {key!r}{hint}")
        if spec.needs_kidnap and not has_kidnaps:
            raise fail(f"the scenario has no kidnap event, so {spec.base} is never measured")
        lo: float | None
        hi: float | None
        eq: bool | float | None
        if isinstance(raw, bool):
            lo, hi, eq = None, None, raw
        else:
            assert isinstance(raw, Bound)
            lo, hi, eq = raw.min, raw.max, raw.equals
        if spec.value_type is ValueType.boolean:
            if lo is not None or hi is not None or not isinstance(eq, bool):
                raise fail(f"{key} is true or false; expected `true`, `false` or {{equals: true}}")
        else:
            if isinstance(eq, bool):
                raise fail(
                    f"{key} is a number; expected a bound such as {{max: 0.15}} or {{min: 0.98}}, "
                    f"not {str(eq).lower()}"
                )
            if eq is not None and (lo is not None or hi is not None):
                raise fail("use either equals or min/max, not both")
            for name, value in (("min", lo), ("max", hi), ("equals", eq)):
                if value is not None and not math.isfinite(value):
                    raise fail(f"{name} must be a finite number, got {value}")
            if spec.value_type is ValueType.rate:
                for name, value in (("min", lo), ("max", hi), ("equals", eq)):
                    if value is not None and not 0.0 <= value <= 1.0:
                        raise fail(f"{key} is a fraction of seeds; {name} must be in [0, 1], got {value:g}")
            if spec.nonnegative:
                if hi is not None and hi < 0:
                    raise fail(f"{key} is never negative, so max {hi:g} can never hold")
                if eq is not None and eq < 0:
                    raise fail(f"{key} is never negative, so equals {eq:g} can never hold")
        out.append(Expectation(key=key, spec=spec, min=lo, max=hi, equals=eq, line=line))
    return out


def scenario_has_kidnaps(loaded: LoadedScenario) -> bool:
    """True when the scenario teleports the robot (so ``recovered`` is measured)."""
    return any(isinstance(e, KidnapEvent) for e in loaded.scenario.events)


@dataclass(frozen=True)
class ExpectationOutcome:
    """The verdict on one expectation of one scenario."""

    expectation: Expectation
    passed: bool
    observed: float | bool | None  # the aggregate, or for per-seed bounds the worst seed's value
    failing_seeds: tuple[int, ...]  # per-seed bounds: the seeds that broke it
    message: str  # one sentence: what was expected, what was seen


def check_expectations(
    expectations: Sequence[Expectation],
    *,
    seeds: Sequence[int],
    per_seed: Sequence[Mapping[str, float | bool | None] | None],
    aggregates: Mapping[str, float | None],
) -> list[ExpectationOutcome]:
    """Check each expectation: per-seed ones on every seed (None = failed case), aggregates once."""
    if len(seeds) != len(per_seed):
        raise ValueError("seeds and per_seed differ in length")
    out: list[ExpectationOutcome] = []
    for exp in expectations:
        if exp.op is not None:
            out.append(_check_comparison(exp, seeds=seeds, per_seed=per_seed, aggregates=aggregates))
            continue
        bound = exp.describe()
        if exp.spec.scope is Scope.aggregate:
            value = aggregates.get(exp.key)
            ok = exp.holds(value)
            if ok:
                msg = f"{exp.key} = {_fmt(value)} ({bound})"
            elif value is None:
                msg = f"{exp.key} was not measured by any seed (expected {bound})"
            else:
                msg = f"{exp.key} = {_fmt(value)}, expected {bound}"
            out.append(ExpectationOutcome(exp, ok, value, (), msg))
            continue
        failing: list[tuple[int, float | bool | None, bool]] = []  # seed, value, case failed
        for seed, metrics in zip(seeds, per_seed, strict=True):
            value = None if metrics is None else metrics.get(exp.key)
            if not exp.holds(value):
                failing.append((seed, value, metrics is None))
        if not failing:
            values = [m[exp.key] for m in per_seed if m is not None]
            worst = _worst(values, exp)
            out.append(
                ExpectationOutcome(exp, True, worst, (), f"{exp.key} {bound} on all {len(seeds)} seeds")
            )
            continue
        parts = []
        for seed, value, crashed in failing[:8]:
            what = "case failed" if crashed else ("not measured" if value is None else _fmt(value))
            parts.append(f"seed {seed}: {what}")
        more = f", and {len(failing) - 8} more" if len(failing) > 8 else ""
        msg = (
            f"{exp.key} expected {bound} on every seed; {len(failing)} of {len(seeds)} failed "
            f"({', '.join(parts)}{more})"
        )
        worst = _worst([v for _s, v, _c in failing], exp)
        out.append(ExpectationOutcome(exp, False, worst, tuple(s for s, _v, _c in failing), msg))
    return out


def _check_comparison(
    exp: Expectation,
    *,
    seeds: Sequence[int],
    per_seed: Sequence[Mapping[str, float | bool | None] | None],
    aggregates: Mapping[str, float | None],
) -> ExpectationOutcome:
    """``LEFT OP RIGHT`` once on the aggregates, or on every seed; observed = the left side (worst seed)."""
    rk = exp.right_key or ""
    if exp.spec.scope is Scope.aggregate:
        left, right = aggregates.get(exp.key), aggregates.get(rk)
        ok = exp.compares(left, right)
        verdict = "holds" if ok else "does not hold"
        msg = f"{exp.name}: {_fmt(left)} {exp.op} {_fmt(right)} {verdict}"
        return ExpectationOutcome(exp, ok, left, (), msg)
    failing: list[tuple[int, float | bool | None, float | bool | None, bool]] = []
    for seed, metrics in zip(seeds, per_seed, strict=True):
        left = None if metrics is None else metrics.get(exp.key)
        right = None if metrics is None else metrics.get(rk)
        if not exp.compares(left, right):
            failing.append((seed, left, right, metrics is None))
    if not failing:
        return ExpectationOutcome(exp, True, None, (), f"{exp.name} on all {len(seeds)} seeds")
    parts = [
        f"seed {s}: {'case failed' if crashed else f'{_fmt(a)} vs {_fmt(b)}'}"
        for s, a, b, crashed in failing[:8]
    ]
    more = f", and {len(failing) - 8} more" if len(failing) > 8 else ""
    msg = (
        f"{exp.name} expected on every seed; {len(failing)} of {len(seeds)} failed "
        f"({', '.join(parts)}{more})"
    )
    return ExpectationOutcome(exp, False, failing[0][1], tuple(f[0] for f in failing), msg)


def metrics_by_method(metrics: Mapping[str, Any], methods: Sequence[str]) -> dict[str, Any]:
    """The evaluation dict with its estimates named by method (``histloc``, ``mcl``).

    A report names each estimate after its file when there are several (``loc``, ``loc_mcl`` in
    ``histloc run``'s folder) or after its ``metadata["method"]``; this maps either to the method names the
    expectations use. Entries already named by method are kept.
    """
    files = {"histloc": ("loc",), "mcl": ("loc_mcl", "loc-mcl")}
    entries = dict(metrics.get("methods", {}))
    for method in methods:
        if method in entries:
            continue
        for stem in files.get(method, ()):
            if stem in entries:
                entries[method] = entries.pop(stem)
                break
    return {**metrics, "methods": entries}


def _worst(values: Sequence[float | bool | None], exp: Expectation) -> float | bool | None:
    nums = [v for v in values if isinstance(v, float)]
    if exp.spec.value_type is ValueType.boolean or not nums:
        known = [v for v in values if v is not None]
        return known[0] if known else None
    if exp.max is not None and exp.min is None:
        return max(nums)
    if exp.min is not None and exp.max is None:
        return min(nums)
    target = exp.equals if isinstance(exp.equals, float) else 0.5 * ((exp.min or 0.0) + (exp.max or 0.0))
    return max(nums, key=lambda v: abs(v - target))
