"""``docs/scenarios.md`` generated from the scenario models, so the reference cannot drift from the code.

Every field of :class:`histloc_cli.scenario.Scenario` becomes one table row (dotted path, type, unit,
default, allowed values, description). Descriptions come from the trailing ``# comment`` on the field's
line in ``histloc_cli/scenario.py`` (read with :mod:`ast` and :mod:`tokenize`), then from
:data:`EXTRA_DESCRIPTIONS` for fields that carry none there. Defaults are read from the default
instances, so a nested default such as ``noise.odometry.actual.ed = 1.004`` shows its real value.
Units come from the field name's suffix (:data:`UNIT_SUFFIXES`).
"""

from __future__ import annotations

import ast
import inspect
import io
import textwrap
import tokenize
import types
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

#: Field-name suffix -> unit, longest first (DESIGN.md: units in names).
UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_rad_per_sqrt_rad", "rad/√rad"),
    ("_deg_per_mps", "deg/(m/s)"),
    ("_per_sqrt_m", "m/√m"),
    ("_mps2", "m/s²"),
    ("_mps", "m/s"),
    ("_dps", "deg/s"),
    ("_hz", "Hz"),
    ("_deg", "deg"),
    ("_rad", "rad"),
    ("_m", "m"),
    ("_s", "s"),
)

#: Unit of fields whose name has no unit suffix but are dimensionless.
DIMENSIONLESS = frozenset({"probability", "multipath_probability", "sigma_fraction", "ed", "eb"})

#: Descriptions of fields that have no trailing comment in ``scenario.py``.
EXTRA_DESCRIPTIONS: dict[str, str] = {
    "schema_version": "version of this format; this histloc reads 1",
    "name": "short name: names the run in logs, reports and JUnit results",
    "description": "free text shown in the report",
    "seed": "random seed of the simulation (overridden by `--seed`); same scenario + seed = same log bytes",
    "duration_s": "simulated time; the robot stops at the last goal and the run goes on until then",
    "start": "true start pose (frame `map`); the localizer is never told it",
    "goals": "waypoints the robot drives to, in order, with the gradient navigation",
    "map": "the world map",
    "map.file": "occupancy map: a ROS map_server `.yaml` (+ PGM/PNG) or a histloc text `.world`, "
    "relative to the scenario file",
    "x_m": "x in frame `map`",
    "y_m": "y in frame `map`",
    "yaw_deg": "heading, ENU: counter-clockwise from +x",
    "robot.model": "robot name (informative)",
    "robot.wheel_diameter_m": "nominal wheel diameter",
    "robot.max_speed_mps": "top speed of the navigation",
    "robot.max_turn_rate_dps": "top turn rate of the navigation",
    "robot.max_accel_mps2": "acceleration limit",
    "robot.sonar": "the sonar ring: geometry, beam, timing",
    "robot.sonar.firing_order": "order in which the transducers fire (a permutation of 0..n-1); "
    "`null`: index order",
    "robot.compass": "where the compass sits on the robot and how often it reads; `null`: the robot has no "
    "compass (no `/compass/heading` topic, no `compass_link` in `/tf_static`)",
    "robot.odometry": "the odometry frame `odom` (REP-105) in which `/odom` and `/tf` are written, and "
    "its clock",
    "robot.odometry.frame_offset": "pose of frame `odom` in frame `map` (the map -> odom transform, which "
    "is not published): `random`, drawn per seed from a generator of its own (x, y uniform in ±50 m, yaw "
    "uniform in [-180, 180) deg); `start`, odometry reads (0, 0, 0) at the true start; or `{x_m, y_m, "
    "yaw_deg}`. Stored in the log's metadata as `odom_frame_offset` [x m, y m, yaw rad]",
    "robot.odometry.clock_offset_s": "added to every `/odom` and `odom -> base_link` stamp: the odometry "
    "stamped t describes the robot at t - offset (`-0.15` reproduces Freiburg 079's odometry clock)",
    "robot.odometry.frame_offset.x_m": "x of the `odom` origin in frame `map`",
    "robot.odometry.frame_offset.y_m": "y of the `odom` origin in frame `map`",
    "robot.odometry.frame_offset.yaw_deg": "yaw of the `odom` axes in frame `map`",
    "robot.sonar.transducers": "mounting poses in `base_link`, index = `sonar_NN` frame",
    "robot.sonar.transducers[].x_m": "x in `base_link`",
    "robot.sonar.transducers[].y_m": "y in `base_link`",
    "robot.sonar.transducers[].yaw_deg": "beam axis in `base_link`",
    "robot.sonar.range_min_m": "shortest reading; closer echoes read this",
    "robot.sonar.range_max_m": "longest reading; beyond it no echo (logged as +inf, REP 117)",
    "robot.compass.x_m": "x of `compass_link` in `base_link`",
    "robot.compass.y_m": "y of `compass_link` in `base_link`",
    "robot.compass.rate_hz": "rate of `/compass/heading`",
    "noise": "every error model (DESIGN.md); each has `enabled` for ablations",
    "noise.sonar": "sonar error models",
    "noise.sonar.range": "range noise",
    "noise.sonar.specular.critical_angle_deg": "incidence angle past which the echo is specular "
    "(lost or multipath)",
    "noise.sonar.dropout": "random lost echoes",
    "noise.sonar.crosstalk": "echoes of another transducer's ping",
    "noise.odometry": "wheel odometry: UMBmark systematic errors plus random slip",
    "noise.compass": "compass errors: noise, bias, hard/soft iron, disturbances, drive noise",
    "navigation.goal_tolerance_m": "a goal counts as reached within this distance",
    "navigation.lookahead_m": "the robot steers towards the point this far ahead on the descending path",
    "rates": "rates of the simulated messages and of the physics",
    "rates.ground_truth_hz": "rate of `/ground_truth/pose`",
    "rates.odom_hz": "rate of `/odom` and `/tf`",
    "enabled": "switch this noise model on or off (ablations)",
    "noise.odometry.actual.ed": "actual right/left wheel-diameter ratio E_d",
    "noise.odometry.actual.eb": "actual/nominal wheelbase ratio E_b",
    "noise.odometry.calibration.ed": "the robot's own estimate of E_d (used to integrate `/odom`)",
    "noise.odometry.calibration.eb": "the robot's own estimate of E_b",
    "noise.compass.sigma_deg": "white heading noise (1 sigma)",
    "noise.compass.bias_deg": "constant heading offset",
    "noise.compass.iron.a_deg": "hard/soft iron term a·sin θ",
    "noise.compass.iron.b_deg": "hard/soft iron term b·cos θ",
    "noise.compass.iron.c_deg": "hard/soft iron term c·sin 2θ",
    "noise.compass.iron.d_deg": "hard/soft iron term d·cos 2θ",
    "noise.compass.disturbances": "ferromagnetic structures that deflect the compass near them",
    "noise.compass.disturbances[].x_m": "centre x in frame `map`",
    "noise.compass.disturbances[].y_m": "centre y in frame `map`",
    "noise.compass.disturbances[].name": "label (informative)",
    "events": "kidnaps and sensor failures, in time order",
    "events[].type": "`kidnap`, `sensor_failure` or `compass_bias`",
    "events[].bias_deg": "compass bias: added to every compass reading during the stretch",
    "events[].time_s": "when it happens (simulated time since start)",
    "events[].to": "kidnap: the new true pose (odometry does not notice)",
    "events[].duration_s": "sensor failure: how long the sensor is silent; compass bias: how long it lasts",
    "events[].sensor": "sensor failure: `sonar` (all), `sonar_NN`, or `compass`",
    "methods": "localization methods `histloc run` and `histloc regress` run on this scenario when no "
    "`--method` is given: `histloc` (the paper's histogram method) and/or `mcl` (Monte Carlo localization)",
    "world_changes": "changes of the simulated world that `/map` does not have, applied in order "
    "(moved furniture): `box` makes the cells whose centres lie in a rotated rectangle occupied, `clear` "
    "makes them free. Sonar, collisions and the navigation use the changed world; no box may cover the "
    "start, a goal or a kidnap target",
    "world_changes[].type": "`box` (occupied) or `clear` (free)",
    "world_changes[].x_m": "centre x in frame `map`",
    "world_changes[].y_m": "centre y in frame `map`",
    "world_changes[].size_x_m": "side along the rectangle's own x axis",
    "world_changes[].size_y_m": "side along the rectangle's own y axis",
    "world_changes[].yaw_deg": "turn of the rectangle's own x axis from +x of frame `map`",
    "world_changes[].name": "label (informative)",
    "people": "people the map does not have: discs walking waypoint paths. The sonar sees them (exact "
    "ray-circle hits at each firing's time, same critical-angle rule as walls); the navigation does not "
    "know them and they do not avoid the robot, but the robot never moves closer to a person nearer than "
    "`robot.radius_m + navigation.clearance_m + radius_m`: it stops and waits. Waypoints must lie inside "
    "the map and out of walls, legs must cross no wall, nobody may stand on the start at t = 0",
    "people[].radius_m": "radius of the person's disc",
    "people[].path": "waypoints walked in order (frame `map`); one waypoint: the person stands there",
    "people[].path[].x_m": "x in frame `map`",
    "people[].path[].y_m": "y in frame `map`",
    "people[].name": "label (informative)",
    "expect": "regression bounds checked by `histloc regress`: metric name -> `{min: A}`, `{max: B}`, "
    "`{equals: V}` or a bare `true`/`false`",
}

INTRO = """\
# Scenario format (`schema_version: 1`)

A scenario is a YAML file that tells `histloc simulate` which map to use, where the robot starts, where it
drives, how noisy its sensors are, what happens on the way, and what the localization must achieve
(`expect:`, checked by `histloc regress`). The shipped scenarios are in `scenarios/`.

Rules:

* Units are in the field names: `_m` metres, `_deg` degrees, `_s` seconds, `_hz` hertz, `_mps` m/s,
  `_dps` deg/s. Angles are ENU: counter-clockwise from +x of frame `map`.
* Unknown keys are errors (a typo is never silently ignored), and so are wrong types: `histloc validate`
  prints one line `error: FILE:LINE:COL: FIELD: MESSAGE` per broken file and exits with 2.
* `map.file` is relative to the scenario file. Start, goals and kidnap targets must be places where the
  robot fits (clear of walls by `robot.radius_m + navigation.clearance_m`) and that it can reach from the
  start; events must lie inside the run.
* Only `schema_version`, `name`, `map`, `duration_s`, `start` and `goals` are required; everything else has
  the default shown below (a Pioneer 2DX with every noise model on).
* The simulator hides nothing a real log would not tell: `/odom` is written in a frame of its own, a rigid
  offset from `map` drawn per seed (`robot.odometry.frame_offset: random`, the default; map -> odom is not
  published); `robot.compass: null` takes the compass off; `world_changes` (moved furniture) and `people`
  change the world the sonar sees while `/map` stays as it was.
* Editors can check scenarios as they are typed with the JSON Schema `docs/scenario.schema.json`
  (`histloc schema`).

A minimal scenario:

```yaml
schema_version: 1
name: corridor_test
map: {file: ../data/smoke.world}
duration_s: 45
start: {x_m: 1.5, y_m: 3.8, yaw_deg: 0}
goals:
  - {x_m: 8.5, y_m: 3.8}
  - {x_m: 8.0, y_m: 1.5}
noise:
  compass:
    disturbances:
      - {name: steel door, x_m: 5.5, y_m: 2.5, radius_m: 1.0, deflection_deg: 30}
events:
  - {type: kidnap, time_s: 20, to: {x_m: 2.0, y_m: 4.5, yaw_deg: 180}}
expect:
  histloc.converged: true
  histloc.position_rmse_converged_m: {max: 0.3}
```

The metric names allowed under `expect:` (per seed, such as `histloc.position_rmse_converged_m`, and
across seeds, such as `histloc.success_rate` or `histloc.orientation_rmse_deg.mean`) are listed in
`histloc_cli/batch/expectations.py`; `histloc validate` rejects unknown ones.

This page is generated from `histloc_cli/scenario.py` by `make schema`; do not edit it by hand.
"""


@dataclass(frozen=True)
class FieldRow:
    path: str  # dotted path, lists as "goals[]"
    type_text: str
    unit: str
    default: str
    allowed: str
    description: str


def unit_of(name: str) -> str:
    """The unit implied by a field name's suffix (``beam_width_deg`` -> ``deg``), ``1`` or ``""``."""
    for suffix, unit in UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return "1" if name in DIMENSIONLESS else ""


def source_comments(model: type[BaseModel]) -> dict[str, str]:
    """Trailing comments of the field definitions in ``model``'s class body: field name -> comment."""
    try:
        src = textwrap.dedent(inspect.getsource(model))
    except (OSError, TypeError):
        return {}
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    out: dict[str, str] = {}
    cls = ast.parse(src).body[0]
    assert isinstance(cls, ast.ClassDef)
    for stmt in cls.body:
        if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
            for line in (stmt.lineno, stmt.end_lineno or stmt.lineno):
                if line in comments:
                    out[stmt.target.id] = comments[line]
                    break
    return out


def _first_sentence(doc: str | None) -> str:
    if not doc:
        return ""
    text = " ".join(doc.strip().split("\n\n", 1)[0].split())
    return text.rstrip(".")


def _model_args(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models inside ``annotation`` (``X``, ``list[X]``, ``X | Y``, Annotated unions)."""
    out: list[type[BaseModel]] = []
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    for arg in typing.get_args(annotation):
        out.extend(_model_args(arg))
    return out


def type_text(annotation: Any) -> str:
    """A reader's name for a field type: ``number``, ``list of Point2D``, ``Bound or boolean``, ..."""
    if annotation is float:
        return "number"
    if annotation is int:
        return "integer"
    if annotation is bool:
        return "boolean"
    if annotation is str:
        return "string"
    if annotation is type(None):
        return "null"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "mapping"
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Literal:
        return " or ".join(f"`{a!r}`" if isinstance(a, str) else f"`{a}`" for a in args)
    if origin is typing.Annotated:
        return type_text(args[0])
    if origin is list:
        inner = args[0]
        models = _model_args(inner)
        if models:
            return "list of " + " / ".join(m.__name__ for m in models)
        return f"list of {type_text(inner)}"
    if origin is dict:
        return f"mapping {type_text(args[0])} -> {type_text(args[1])}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(type_text(a) for a in args)
    return str(annotation)


def allowed_text(info: FieldInfo) -> str:
    """The constraints of a field (``> 0``, ``0 ..= 1``, ``1..64 items``) from its metadata."""
    parts: list[str] = []
    lo = hi = None
    for meta in info.metadata:
        for attr, sym in (("gt", ">"), ("ge", ">=")):
            if getattr(meta, attr, None) is not None:
                lo = f"{sym} {_num(getattr(meta, attr))}"
        for attr, sym in (("lt", "<"), ("le", "<=")):
            if getattr(meta, attr, None) is not None:
                hi = f"{sym} {_num(getattr(meta, attr))}"
        if getattr(meta, "min_length", None) is not None:
            parts.append(f"at least {meta.min_length} item" + ("s" if meta.min_length != 1 else ""))
        if getattr(meta, "max_length", None) is not None:
            parts.append(f"at most {meta.max_length} item" + ("s" if meta.max_length != 1 else ""))
    bounds = ", ".join(b for b in (lo, hi) if b)
    return ", ".join(p for p in ([bounds] if bounds else []) + parts)


def _num(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def default_text(value: Any, info: FieldInfo | None) -> str:
    """How a default value reads in the table."""
    if isinstance(value, BaseModel):
        return "(mapping below)"
    if isinstance(value, list):
        if not value:
            return "`[]`"
        if info is not None and info.default_factory is not None:
            doc = _first_sentence(getattr(info.default_factory, "__doc__", None))
            if doc:
                return f"{len(value)} entries: {doc}"
        return f"{len(value)} entries"
    if isinstance(value, dict):
        return "`{}`" if not value else f"{len(value)} entries"
    if value is None:
        return "`null`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f'`"{value}"`' if value else '`""`'
    if isinstance(value, float):
        return f"`{value:g}`"
    return f"`{value}`"


def _describe(path: str, name: str, comment: str | None, annotation: Any) -> str:
    generic = path.replace("[]", "")
    for key in (path, generic):
        if key in EXTRA_DESCRIPTIONS:
            text = EXTRA_DESCRIPTIONS[key]
            break
    else:
        text = comment or EXTRA_DESCRIPTIONS.get(name, "")
    if not text:
        models = _model_args(annotation)
        if len(models) == 1:
            text = _first_sentence(models[0].__doc__)
    return text


def iter_rows(
    model: type[BaseModel], *, prefix: str = "", instance: BaseModel | None = None
) -> Iterator[FieldRow]:
    """One row per field of ``model`` and, depth first, of every nested model."""
    comments = source_comments(model)
    for name, info in model.model_fields.items():
        path = prefix + name
        annotation = info.annotation
        if instance is not None:
            value: Any = getattr(instance, name)
            default = default_text(value, info)
        elif info.default is not PydanticUndefined:
            value = info.default
            default = default_text(value, info)
        elif info.default_factory is not None:
            value = info.default_factory()  # type: ignore[call-arg]
            default = default_text(value, info)
        else:
            value = None
            default = "required"
        yield FieldRow(
            path=path,
            type_text=type_text(annotation),
            unit=unit_of(name),
            default=default,
            allowed=allowed_text(info),
            description=_describe(path, name, comments.get(name), annotation),
        )
        origin = typing.get_origin(annotation)
        models = _model_args(annotation)
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            nested = value if isinstance(value, BaseModel) else None
            yield from iter_rows(annotation, prefix=path + ".", instance=nested)
        elif origin in (typing.Union, types.UnionType) and len(models) == 1:  # `X | None`, `"a" | X`
            nested = value if isinstance(value, models[0]) else None
            yield from iter_rows(models[0], prefix=path + ".", instance=nested)
        elif origin is list and models:
            merged: dict[str, FieldRow] = {}
            for sub in models:
                for row in iter_rows(sub, prefix=path + "[]."):
                    old = merged.get(row.path)
                    if old is None:
                        merged[row.path] = row
                    elif old.type_text != row.type_text:  # event variants: `type` is one Literal each
                        merged[row.path] = FieldRow(row.path, f"{old.type_text} or {row.type_text}", old.unit,
                                                    old.default, old.allowed, old.description)
            yield from merged.values()


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def scenario_markdown() -> str:
    """The whole of ``docs/scenarios.md``."""
    from histloc_cli.scenario import Scenario

    rows = list(iter_rows(Scenario))
    sections: list[tuple[str, list[FieldRow]]] = []
    top: list[FieldRow] = []
    for row in rows:
        head = row.path.split(".", 1)[0].split("[", 1)[0]
        if head in ("robot", "noise", "navigation", "rates", "events", "world_changes", "people"):
            if not sections or sections[-1][0] != head:
                sections.append((head, []))
            sections[-1][1].append(row)
        else:
            top.append(row)
    titles = {
        "robot": "`robot`: the Pioneer 2DX",
        "noise": "`noise`: sensor and odometry error models",
        "navigation": "`navigation`: gradient navigation (Konolige)",
        "rates": "`rates`: message rates",
        "events": "`events`: kidnapping and sensor failures",
        "world_changes": "`world_changes`: what the map does not show (moved furniture)",
        "people": "`people`: people walking, whom the map does not have",
    }
    out = [INTRO, "\n## Top level\n\n", _table(top)]
    for head, section_rows in sections:
        out.append(f"\n## {titles[head]}\n\n")
        out.append(_table(section_rows))
    return "".join(out)


def _table(rows: list[FieldRow]) -> str:
    lines = ["| field | type | unit | default | allowed | description |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| `{r.path}` | {_cell(r.type_text)} | {r.unit} | {_cell(r.default)} | {_cell(r.allowed)} "
            f"| {_cell(r.description)} |"
        )
    return "\n".join(lines) + "\n"
