"""The relations metric of Kümmerle et al. (2009), "On measuring the accuracy of SLAM algorithms".

A *relations file* lists verified relative motions between pairs of robot poses, one per line::

    t1 t2 dx dy dz roll pitch yaw

``t1``, ``t2`` are stamps [s] (the raw log's stamp strings, see below), ``(dx, dy, yaw)`` the motion from
the pose at ``t1`` to the pose at ``t2`` in the frame of the pose at ``t1`` [m, m, rad] (``dz``, ``roll``,
``pitch`` are 0 for planar logs and ignored). Blank lines and ``#`` comments are skipped.

For an estimated trajectory ``P(t)`` the relation is estimated as ``D = inv(P(t1)) · P(t2)`` (SE(2)), with
``P`` interpolated linearly in x, y and the unwrapped yaw at the two stamps; only relations whose two stamps
both lie inside the estimate's time span ``[first, last estimate stamp]`` are used. Per relation

* translational error ``e_t = ||t(D) - (dx, dy)||`` [m] (the norm of the translation of
  ``inv(D_ref) · D`` is the same number),
* rotational error ``e_r = |wrap(yaw(D) - yaw)|`` [deg],

and the metric is, for each of ``e_t`` and ``e_r``, ``mean``, ``std`` (population, ``ddof = 0``) and
``squared_mean``, ``squared_std`` of the squared errors, plus ``n`` -- the four numbers the CARMEN
``metricEvaluator`` tool prints ("abs" and "squared" error, mean and standard deviation).

**Stamps.** A stamp text ``sec.frac`` is read exactly as decimal nanoseconds. The Intel raw log (and its
relations) writes about 10 % of its stamps with the microseconds *unpadded* and then filled up to six
digits on the right (``.040413`` appears as ``.404130``; data/datasets/README.md). So each stamp text has
*readings*: the exact decimal first, then the fraction's digits read as a microsecond integer with 0, 1,
... of the trailing zeros dropped (``404130 -> 40413 -> .040413``). A stamp resolves to the first reading
that is a sensor (scan) stamp of the run log -- where the importer wrote the repaired stamp -- else to the
exact decimal. :func:`resolve_stamps` counts how many needed a repair and how many matched no scan.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from histloc_cli.errors import InputError

_STAMP = re.compile(r"^(\d+)(?:\.(\d*))?$")


@dataclass(frozen=True)
class Relations:
    """A parsed relations file: ``n`` relations, in file order."""

    file_name: str
    t1_text: tuple[str, ...]
    t2_text: tuple[str, ...]
    dx_m: np.ndarray  # float64 (n,)
    dy_m: np.ndarray  # float64 (n,)
    dyaw_rad: np.ndarray  # float64 (n,)
    line: np.ndarray  # int64 (n,) line numbers (1-based)

    @property
    def size(self) -> int:
        return len(self.t1_text)


def parse_stamp_ns(text: str) -> int:
    """Exact decimal seconds ``text`` as int nanoseconds (``"12.5" -> 12_500_000_000``); ``ValueError`` if
    it is not a plain non-negative decimal (an exponent form is read as a float and rounded)."""
    m = _STAMP.match(text.strip())
    if m is None:
        value = float(text)
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"not a time stamp: {text!r}")
        return int(round(value * 1e9))
    frac = (m.group(2) or "")[:9].ljust(9, "0")
    return int(m.group(1)) * 1_000_000_000 + int(frac)


def stamp_readings_ns(text: str) -> list[int]:
    """Every reading of a stamp text (module docstring): the exact decimal first, then, for a fraction of
    at most six digits, the digits as an unpadded microsecond integer with 0, 1, ... trailing zeros
    dropped. Duplicates removed, order kept."""
    out = [parse_stamp_ns(text)]
    m = _STAMP.match(text.strip())
    if m is not None and m.group(2):
        sec, frac = int(m.group(1)), m.group(2)
        if len(frac) <= 6:
            trailing = len(frac) - len(frac.rstrip("0"))
            for drop in range(trailing + 1):
                digits = frac[: len(frac) - drop]
                if not digits:
                    break
                value = sec * 1_000_000_000 + int(digits) * 1_000
                if value not in out:
                    out.append(value)
    return out


def parse_relations(path: str | Path) -> Relations:
    """Read a relations file (module docstring); one-line :class:`InputError` with file and line on bad
    input."""
    p = Path(path)
    if not p.is_file():
        raise InputError("relations file not found", file=p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the relations file ({exc})", file=p) from None
    t1: list[str] = []
    t2: list[str] = []
    vals: list[tuple[float, float, float]] = []
    lines: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 8:
            raise InputError(
                f"expected 8 fields 't1 t2 dx dy dz roll pitch yaw', got {len(fields)}",
                file=p,
                line=lineno,
                field="relation",
            )
        for name, f in (("t1", fields[0]), ("t2", fields[1])):
            try:
                parse_stamp_ns(f)
            except ValueError:
                raise InputError(
                    f"expected a time stamp in seconds, got {f!r}", file=p, line=lineno, field=name
                ) from None
        try:
            dx, dy, yaw = float(fields[2]), float(fields[3]), float(fields[7])
        except ValueError:
            raise InputError(
                "expected numbers for dx, dy and yaw", file=p, line=lineno, field="relation"
            ) from None
        if not all(math.isfinite(v) for v in (dx, dy, yaw)):
            raise InputError("dx, dy and yaw must be finite", file=p, line=lineno, field="relation")
        t1.append(fields[0])
        t2.append(fields[1])
        vals.append((dx, dy, yaw))
        lines.append(lineno)
    if not t1:
        raise InputError("has no relations; expected lines 't1 t2 dx dy dz roll pitch yaw'", file=p)
    v = np.array(vals, dtype=np.float64).reshape(-1, 3)
    return Relations(
        file_name=p.name,
        t1_text=tuple(t1),
        t2_text=tuple(t2),
        dx_m=v[:, 0].copy(),
        dy_m=v[:, 1].copy(),
        dyaw_rad=v[:, 2].copy(),
        line=np.array(lines, dtype=np.int64),
    )


@dataclass(frozen=True)
class ResolvedStamps:
    """Relation stamps as int64 ns of the run's clock."""

    t1_ns: np.ndarray  # int64 (n,)
    t2_ns: np.ndarray  # int64 (n,)
    repaired: int  # stamp texts resolved to a reading other than the exact decimal
    unmatched: int  # stamp texts none of whose readings is a sensor stamp of the run (exact decimal used)


def resolve_stamps(
    rel: Relations, known_t_ns: np.ndarray, *, mapping: dict[str, int] | None = None
) -> ResolvedStamps:
    """Resolve each stamp text: ``mapping`` (text -> ns, e.g. from an importer) first, else the first
    reading found in ``known_t_ns`` (the run's sensor stamps, int64, any order), else the exact decimal."""
    known = np.unique(np.asarray(known_t_ns, dtype=np.int64))
    cache: dict[str, tuple[int, bool, bool]] = {}

    def one(text: str) -> tuple[int, bool, bool]:
        hit = cache.get(text)
        if hit is not None:
            return hit
        if mapping is not None and text in mapping:
            value = int(mapping[text])
            res = (value, value != parse_stamp_ns(text), False)
        else:
            readings = stamp_readings_ns(text)
            res = (readings[0], False, known.size > 0)
            for k, value in enumerate(readings):
                i = int(np.searchsorted(known, value))
                if i < known.size and int(known[i]) == value:
                    res = (value, k > 0, False)
                    break
        cache[text] = res
        return res

    t1: list[int] = []
    t2: list[int] = []
    repaired = unmatched = 0
    for texts, out in ((rel.t1_text, t1), (rel.t2_text, t2)):
        for text in texts:
            value, rep, miss = one(text)
            out.append(value)
            repaired += int(rep)
            unmatched += int(miss)
    return ResolvedStamps(
        np.array(t1, dtype=np.int64), np.array(t2, dtype=np.int64), repaired=repaired, unmatched=unmatched
    )


def interpolate_pose(t_ns: np.ndarray, pose: np.ndarray, q_ns: np.ndarray) -> np.ndarray:
    """``pose`` ``(n, 3)`` at stamps ``t_ns`` (sorted, unique) linearly interpolated at ``q_ns`` (inside the
    span): x, y and the unwrapped yaw; returns ``(m, 3)``, yaw not wrapped."""
    t = np.asarray(t_ns, dtype=np.int64)
    p = np.asarray(pose, dtype=np.float64)
    base = int(t[0])
    ts = (t - base).astype(np.float64)
    qs = (np.asarray(q_ns, dtype=np.int64) - base).astype(np.float64)
    yaw = np.unwrap(p[:, 2])
    return np.column_stack([np.interp(qs, ts, p[:, 0]), np.interp(qs, ts, p[:, 1]), np.interp(qs, ts, yaw)])


def relation_errors(
    t_ns: np.ndarray,
    pose: np.ndarray,
    t1_ns: np.ndarray,
    t2_ns: np.ndarray,
    dx_m: np.ndarray,
    dy_m: np.ndarray,
    dyaw_rad: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-relation errors of the trajectory ``t_ns`` ``int64 (n,)`` / ``pose`` ``(n, 3)`` (module docstring).

    Non-finite poses are dropped and the trajectory is sorted (a repeated stamp keeps its first pose).
    Returns ``trans_m`` and ``rot_rad`` ``(k,)`` of the relations used and their indices ``(k,)``.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    p = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    ok = np.all(np.isfinite(p), axis=1)
    t, p = t[ok], p[ok]
    order = np.argsort(t, kind="stable")
    t, p = t[order], p[order]
    if t.size:
        first = np.ones(t.size, dtype=bool)
        first[1:] = t[1:] != t[:-1]
        t, p = t[first], p[first]
    a = np.asarray(t1_ns, dtype=np.int64)
    b = np.asarray(t2_ns, dtype=np.int64)
    if t.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
    inside = (a >= t[0]) & (a <= t[-1]) & (b >= t[0]) & (b <= t[-1])
    idx = np.flatnonzero(inside)
    p1 = interpolate_pose(t, p, a[idx])
    p2 = interpolate_pose(t, p, b[idx])
    c, s = np.cos(p1[:, 2]), np.sin(p1[:, 2])
    ddx, ddy = p2[:, 0] - p1[:, 0], p2[:, 1] - p1[:, 1]
    ex = c * ddx + s * ddy
    ey = -s * ddx + c * ddy
    dyaw = p2[:, 2] - p1[:, 2]
    trans = np.hypot(ex - np.asarray(dx_m)[idx], ey - np.asarray(dy_m)[idx])
    d = dyaw - np.asarray(dyaw_rad)[idx]
    rot = np.abs((d + np.pi) % (2.0 * np.pi) - np.pi)
    return trans, rot, idx


def error_statistics(values: np.ndarray) -> dict[str, float | int | None]:
    """``mean``, ``std`` (ddof 0), ``squared_mean``, ``squared_std``, ``n`` of ``values``; None if empty."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "std": None, "squared_mean": None, "squared_std": None, "n": 0}
    sq = v * v
    return {
        "mean": float(np.mean(v)),
        "std": float(np.std(v)),
        "squared_mean": float(np.mean(sq)),
        "squared_std": float(np.std(sq)),
        "n": int(v.size),
    }


def relations_metrics(
    t_ns: np.ndarray,
    pose: np.ndarray,
    rel: Relations,
    stamps: ResolvedStamps,
) -> dict[str, dict[str, float | int | None]]:
    """``relations_trans_error_m`` and ``relations_rot_error_deg`` of one trajectory."""
    trans, rot, _idx = relation_errors(
        t_ns, pose, stamps.t1_ns, stamps.t2_ns, rel.dx_m, rel.dy_m, rel.dyaw_rad
    )
    return {
        "relations_trans_error_m": error_statistics(trans),
        "relations_rot_error_deg": error_statistics(np.degrees(rot)),
    }
