"""Per-case result cache: one JSON file of metrics per (scenario, map, seed, localizer config, code).

The key is the SHA-256 of a canonical JSON object holding

* ``scenario_sha256``: the scenario YAML as written,
* ``map_sha256``: the map file's bytes (and, for a map_server YAML, its image's bytes),
* ``seed``,
* ``localizer_config_sha256``: the localizer YAML text (empty string: the defaults),
* ``histloc_version`` and ``source_sha256``: a hash of every Python source and message definition of
  the package that can change a case's metrics (everything but ``cli/`` and ``batch/`` other than
  ``batch/case.py``), so editing the simulator, the localizer or the metrics invalidates the cache,
  while editing the regress orchestration or the CLI does not,
* ``case_function``: ``module:qualname`` of the function that computed the case.

Entries live in ``ROOT/v1/KEY[:2]/KEY.json``, written atomically (temporary file + rename), so an
interrupted run leaves complete entries only. Failed cases are never stored: a re-run retries them.
A missing, truncated or foreign file is a miss, and so is an entry whose ``checksum`` (SHA-256 of its
canonical JSON without the checksum) does not match its content: an edited entry (issue 11: an RMSE set
to 1e-6 became the result) is recomputed and overwritten.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from histloc_cli.maps import atomic_write_bytes

CACHE_FORMAT = 1
DEFAULT_CACHE_DIR = Path(".histloc-cache")

_PACKAGE_ROOT = Path(__file__).resolve().parent.parent
# Package parts that cannot change the metrics of a case.
_EXCLUDED_DIRS = ("cli", "batch")
_INCLUDED_BATCH_FILES = ("case.py",)


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def map_content_sha256(map_path: Path) -> str:
    """SHA-256 of the map's bytes; for a map_server YAML also of the image it names.

    Returns ``"missing"`` when the file cannot be read (the case then fails on its own, and is not cached).
    """
    h = hashlib.sha256()
    try:
        data = map_path.read_bytes()
    except OSError:
        return "missing"
    h.update(b"map\0")
    h.update(data)
    if map_path.suffix.lower() in (".yaml", ".yml"):
        try:
            meta = yaml.safe_load(data)
        except yaml.YAMLError:
            meta = None
        image = meta.get("image") if isinstance(meta, dict) else None
        if isinstance(image, str):
            image_path = Path(image) if Path(image).is_absolute() else map_path.parent / image
            try:
                h.update(b"\0image\0")
                h.update(image_path.read_bytes())
            except OSError:
                return "missing"
    return h.hexdigest()


def package_source_sha256(root: Path = _PACKAGE_ROOT) -> str:
    """SHA-256 over the relative path and bytes of every metric-relevant source file of the package."""
    h = hashlib.sha256()
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".py", ".msg"))
    for path in files:
        rel = path.relative_to(root)
        top = rel.parts[0]
        if top in _EXCLUDED_DIRS and not (top == "batch" and rel.name in _INCLUDED_BATCH_FILES):
            continue
        h.update(rel.as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


@dataclass(frozen=True)
class CaseKeyInputs:
    """Everything a case's metrics depend on."""

    scenario_sha256: str
    map_sha256: str
    seed: int
    localizer_config_sha256: str
    histloc_version: str
    source_sha256: str
    case_function: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "scenario_sha256": self.scenario_sha256,
            "map_sha256": self.map_sha256,
            "seed": self.seed,
            "localizer_config_sha256": self.localizer_config_sha256,
            "histloc_version": self.histloc_version,
            "source_sha256": self.source_sha256,
            "case_function": self.case_function,
        }

    def key(self) -> str:
        canonical = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()


def entry_checksum(entry: Mapping[str, Any]) -> str:
    """SHA-256 of ``entry`` (without its ``checksum``) as canonical JSON (sorted keys, no spaces)."""
    body = {k: v for k, v in entry.items() if k != "checksum"}
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


class ResultCache:
    """Metrics of finished cases under ``root`` (see module docstring for the layout)."""

    def __init__(self, root: str | Path = DEFAULT_CACHE_DIR) -> None:
        self.root = Path(root)

    def path_for(self, key: str) -> Path:
        return self.root / f"v{CACHE_FORMAT}" / key[:2] / f"{key}.json"

    def get(self, key: str) -> dict[str, Any] | None:
        """The stored entry for ``key`` (``{"key", "inputs", "metrics", "elapsed_s"}``) or None."""
        try:
            entry = json.loads(self.path_for(key).read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            return None
        if (
            not isinstance(entry, dict)
            or entry.get("format") != CACHE_FORMAT
            or entry.get("key") != key
            or not isinstance(entry.get("metrics"), dict)
            or entry.get("checksum") != entry_checksum(entry)
        ):
            return None
        return entry

    def put(self, key: str, *, inputs: CaseKeyInputs, metrics: Mapping[str, Any], elapsed_s: float) -> Path:
        """Store the metrics of a successful case atomically (key order kept, so a cached result serializes
        exactly like a fresh one); returns the file written."""
        path = self.path_for(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        entry = {
            "format": CACHE_FORMAT,
            "key": key,
            "inputs": inputs.as_dict(),
            "metrics": dict(metrics),
            "elapsed_s": elapsed_s,
        }
        entry["checksum"] = entry_checksum(entry)
        atomic_write_bytes(path, (json.dumps(entry, indent=1) + "\n").encode())
        return path
