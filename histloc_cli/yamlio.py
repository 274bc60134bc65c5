"""Load YAML into pydantic models with errors that name file, line, column and field.

Used for scenarios and localizer configurations alike: a typo or a wrong type becomes one
:class:`~histloc_cli.errors.InputError` such as
``scenarios/office.yaml:12:5: robot.sonar.beam_width_deg: must be > 0, got -3``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, TypeVar

import pydantic
import yaml

from histloc_cli.errors import ConfigError, InputError

M = TypeVar("M", bound=pydantic.BaseModel)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, with YAML 1.2 floats: ``1e9``, ``-2E-3`` (no dot) are numbers.

    YAML 1.1 (PyYAML's rules) requires a dot in a float, so ``duration_s: 1e9`` arrived as the *string*
    ``'1e9'`` and was refused as "not a valid number" (issue 11). YAML 1.2's core schema reads it as
    1.0e9, as users mean it.
    """


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def yaml_loader() -> type[yaml.SafeLoader]:
    """The loader class histloc reads every YAML file with (safe, YAML 1.2 floats)."""
    return _Loader


def first_duplicate_key(node: yaml.Node | None) -> yaml.Node | None:
    """The key node of the first key repeated in the same mapping (YAML forbids it, PyYAML keeps the
    last silently), searched depth first; None if every mapping's keys are unique."""
    stack = [node] if node is not None else []
    while stack:
        cur = stack.pop()
        if isinstance(cur, yaml.MappingNode):
            seen: set[str] = set()
            for key, value in cur.value:
                if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                    if key.value in seen:
                        return key
                    seen.add(key.value)
                stack.append(value)
        elif isinstance(cur, yaml.SequenceNode):
            stack.extend(cur.value)
    return None


def _docs_hint(error_cls: type[InputError]) -> str:
    """Where the format of the file being read is described (a localizer config is not a scenario)."""
    if issubclass(error_cls, ConfigError):
        return "see the localizer settings in docs/localizer.md"
    return "see the scenario format in docs/scenarios.md"

# libyaml's emitter where PyYAML was built with it (same text as the pure-Python one, ~4x faster)
_DUMPER: type = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def dump_yaml(data: Any) -> str:
    """``data`` (plain dicts, lists, scalars) as block YAML, keys in their given order."""
    return str(yaml.dump(data, Dumper=_DUMPER, sort_keys=False))


def _node_at(root: yaml.Node | None, loc: tuple[int | str, ...]) -> tuple[yaml.Node | None, bool]:
    """The YAML node at ``loc`` (or its deepest existing ancestor) and whether it was found exactly."""
    node = root
    for part in loc:
        if isinstance(node, yaml.MappingNode):
            nxt = None
            for key, value in node.value:
                if getattr(key, "value", None) == str(part):
                    nxt = value
                    break
            if nxt is None:
                return node, False
            node = nxt
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and 0 <= part < len(node.value):
            node = node.value[part]
        else:
            return node, False
    return node, True


def _key_node(root: yaml.Node | None, loc: tuple[int | str, ...]) -> yaml.Node | None:
    """The key node naming the last element of ``loc`` (for unknown-key errors)."""
    parent, found = _node_at(root, loc[:-1])
    if not found or not isinstance(parent, yaml.MappingNode):
        return None
    for key, _value in parent.value:
        if getattr(key, "value", None) == str(loc[-1]):
            return key
    return None


def _data_loc(data: Any, loc: tuple[int | str, ...]) -> tuple[int | str, ...]:
    """``loc`` without the tags pydantic inserts for discriminated unions (``events[0].kidnap.to`` is
    ``events[0].to`` in the file), so the field and its line are the ones the user wrote."""
    out: list[int | str] = []
    cur = data
    for part in loc:
        if isinstance(cur, dict) and isinstance(part, str) and part not in cur and part in cur.values():
            continue  # a discriminator value (e.g. type: kidnap), not a key
        out.append(part)
        if isinstance(cur, dict):
            cur = cur.get(part)
        elif isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur):
            cur = cur[part]
        else:
            cur = None
    return tuple(out)


def _format_loc(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _describe(err: Any, *, docs: str = "see the scenario format in docs/scenarios.md") -> str:
    kind = err.get("type", "")
    msg = str(err.get("msg", "invalid value"))
    ctx = err.get("ctx") or {}
    given = err.get("input")
    if kind == "extra_forbidden":
        return f"unknown key (check the spelling; {docs})"
    if kind == "missing":
        return "required field is missing"
    if kind == "finite_number":
        return f"must be a finite number, got {given!r}"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        ops = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
        op = ops[kind]
        bound = next(iter(ctx.values()), "?")
        return f"must be {op} {bound}, got {given!r}"
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if given is not None and not isinstance(given, dict | list) and "got" not in msg:
        return f"{msg[0].lower() + msg[1:]}, got {given!r}"
    return msg[0].lower() + msg[1:] if msg else msg


def load_yaml_model(
    path: str | Path, model: type[M], *, error_cls: type[InputError] = InputError, what: str = "file"
) -> tuple[M, str]:
    """Parse ``path`` as YAML and validate it into ``model``. Returns the model and the raw text."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise error_cls(f"{what} not found", file=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error_cls(f"cannot read {what}: {exc}", file=p) from None
    return parse_yaml_model(text, model, file=str(p), error_cls=error_cls), text


def parse_yaml_model(
    text: str, model: type[M], *, file: str, error_cls: type[InputError] = InputError
) -> M:
    """Validate YAML ``text`` into ``model``; the first error becomes one ``error_cls`` line."""
    try:
        root = yaml.compose(text, Loader=_Loader)
        dup = first_duplicate_key(root)
        if dup is not None:
            raise error_cls(
                f"duplicate key {dup.value!r} (a key may appear only once per mapping)", file=file,
                line=dup.start_mark.line + 1, column=dup.start_mark.column + 1,
            )
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 (_Loader is a SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        line = mark.line + 1 if mark is not None else None
        col = mark.column + 1 if mark is not None else None
        raise error_cls(f"invalid YAML: {exc.problem}", file=file, line=line, column=col) from None
    except yaml.YAMLError as exc:
        raise error_cls(f"invalid YAML: {exc}", file=file) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise error_cls(f"expected a mapping at the top level, got {type(data).__name__}", file=file,
                        line=1, column=1)
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        raw_loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        loc = _data_loc(data, raw_loc)
        node: yaml.Node | None
        if err.get("type") == "extra_forbidden":
            node = _key_node(root, loc)
        else:
            node, _ = _node_at(root, loc)
        line = col = None
        if node is not None:
            line, col = node.start_mark.line + 1, node.start_mark.column + 1
        raise error_cls(_describe(err, docs=_docs_hint(error_cls)), file=file, field=_format_loc(loc),
                        line=line, column=col) from None


def position_of(text: str, loc: tuple[int | str, ...]) -> tuple[int | None, int | None]:
    """1-based ``(line, column)`` of the YAML node at ``loc`` (e.g. ``("goals", 2)``) in ``text``, or
    ``(None, None)`` if the text does not spell that node out (a default, or unparsable text)."""
    try:
        root = yaml.compose(text, Loader=_Loader)
    except yaml.YAMLError:
        return None, None
    node, found = _node_at(root, loc)
    if node is None or not found:
        return None, None
    return node.start_mark.line + 1, node.start_mark.column + 1
