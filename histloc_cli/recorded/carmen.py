"""Streaming parser of CARMEN log files (``*.clf``, ``*.log``; plain, gzip or bzip2).

One message per line, ``NAME fields... ipc_timestamp ipc_hostname logger_timestamp``; ``#`` starts a
comment line. The line types read (CARMEN's ``readlog.c`` layouts; angles [rad], lengths [m]):

* ``PARAM name value [ipc_timestamp] host logger_timestamp``; the keys used are
  ``robot_frontlaser_offset`` / ``robot_rearlaser_offset`` (laser x in the robot frame),
  ``robot_frontlaser_side_offset``, ``robot_frontlaser_angular_offset`` (and ``rear``),
  ``robot_front_laser_max`` / ``robot_rear_laser_max`` (maximum range).
* ``ODOM x y theta tv rv accel``: wheel odometry in its own frame.
* ``FLASER`` / ``RLASER`` (old layout) ``n r_1 .. r_n x y theta odom_x odom_y odom_theta``: laser pose and
  robot pose in the odometry frame; 180 degrees from -90 degrees, with the increment CARMEN guesses from
  ``n`` (1 deg for 180/181 beams, 0.5 deg for 360/361, 0.25 deg for 400/401, else 180 deg / (n - 1)).
* ``ROBOTLASER1`` / ``ROBOTLASER2`` (new layout) ``laser_type start_angle fov angular_res max_range
  accuracy remission_mode n r_1..r_n m rem_1..rem_m laser_x laser_y laser_theta robot_x robot_y
  robot_theta tv rv forward_safety_dist side_safety_dist turn_axis``.
* ``RAWLASER1`` .. ``RAWLASER4`` ``laser_type start_angle fov angular_res max_range accuracy
  remission_mode n r_1..r_n m rem_1..rem_m``: no pose (the robot pose is interpolated from ``ODOM``).
* ``TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta`` (simulator logs).

Every other line type (``SYNC``, ``NEFF``, ``NMEA-*``, ...) is skipped and counted. A line of a known type
that does not follow its layout (too few fields, a word that is not a number, a non-finite value, a beam
count that does not match) raises :class:`~histloc_cli.errors.InputError` naming ``FILE:LINE`` and the
line type.

**Stamps.** Each message keeps the data set's own ``ipc_timestamp``. Some loggers wrote ``sec.usec`` without
zero-padding the microseconds, later reprinted with six decimals: ``.040413`` appears as ``.404130`` (about
10 % of the Intel lab log's lines; data/datasets/README.md). Such a stamp always ends in ``0``; every
reading of its digits with ``k`` = 1..5 leading zeros restored (``.040413``, ``.004041``, ...) is a candidate,
and :func:`repair_unpadded_stamps` picks, for each run of such stamps between two stamps that cannot be
misprinted (not ending in ``0``), the candidates that make the stamps of that line type, in file order,
advance most evenly (least sum of squared steps, steps backwards penalised). A line type whose stamps
are all in order as written shows no sign of the misprint and is kept as written (Freiburg 079). The
original text is kept beside the repaired value.
"""

from __future__ import annotations

import bz2
import gzip
import io
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from histloc_cli.errors import InputError

NS_PER_S = 1_000_000_000

#: Maximum range [m] CARMEN assumes for old-layout scans when no PARAM gives one (readlog.c).
DEFAULT_MAX_RANGE_M = 80.0

#: Laser streams: the line types that carry each, in order of preference (the pose-carrying new layout,
#: then the old layout, then the raw laser without pose).
LASER_LINE_TYPES: dict[str, tuple[str, ...]] = {
    "front": ("ROBOTLASER1", "FLASER", "RAWLASER1"),
    "rear": ("ROBOTLASER2", "RLASER", "RAWLASER2"),
    "laser3": ("RAWLASER3",),
    "laser4": ("RAWLASER4",),
}
_STREAM_OF = {name: stream for stream, names in LASER_LINE_TYPES.items() for name in names}
KNOWN_LINE_TYPES = frozenset({"PARAM", "ODOM", "TRUEPOS", *_STREAM_OF})

_STAMP_RE = re.compile(r"^(\d+)\.(\d+)$")


# ============================================================================================ records


@dataclass
class LaserScans:
    """All scans of one line type (one laser), in file order.

    ``laser_pose`` / ``robot_pose`` are NaN for ``RAWLASER`` lines (no pose in the line).
    """

    line_type: str
    t_ns: np.ndarray  # int64 (N,) ipc stamps [ns], repaired
    stamp_text: list[str]  # (N,) the ipc stamps as written
    line: np.ndarray  # int64 (N,) line numbers (1-based)
    ranges_m: np.ndarray  # float32 (N, n)
    angle_min_rad: float
    angle_increment_rad: float
    max_range_m: float
    laser_pose: np.ndarray  # float64 (N, 3) x [m], y [m], theta [rad] in the odometry frame
    robot_pose: np.ndarray  # float64 (N, 3) same frame

    @property
    def n_scans(self) -> int:
        return int(self.t_ns.size)

    @property
    def n_beams(self) -> int:
        return int(self.ranges_m.shape[1]) if self.ranges_m.ndim == 2 else 0


@dataclass
class CarmenLog:
    """What one CARMEN log holds (see the module docstring)."""

    path: Path
    params: dict[str, str]
    odom_t_ns: np.ndarray  # int64 (M,)
    odom_pose: np.ndarray  # float64 (M, 3) x [m], y [m], theta [rad], odometry frame
    odom_twist: np.ndarray  # float64 (M, 2) tv [m/s], rv [rad/s]
    lasers: dict[str, LaserScans]  # by line type
    truepos_t_ns: np.ndarray  # int64 (P,)
    truepos_pose: np.ndarray  # float64 (P, 3)
    skipped: dict[str, int] = field(default_factory=dict)  # unknown line type -> lines skipped
    repaired_stamps: int = 0
    n_lines: int = 0

    def laser(self, stream: str = "front") -> LaserScans | None:
        """The scans of ``stream`` (``front``, ``rear``, ``laser3``, ``laser4``) from the preferred line type
        the log has, or None."""
        for name in LASER_LINE_TYPES[stream]:
            if name in self.lasers and self.lasers[name].n_scans:
                return self.lasers[name]
        return None

    def laser_mount(self, stream: str = "front") -> tuple[float, float, float]:
        """Laser pose in the robot frame (x [m], y [m], yaw [rad]) from the PARAM offsets (0 if absent)."""
        side = "front" if stream == "front" else "rear"
        x = self.param_float(f"robot_{side}laser_offset", 0.0)
        y = self.param_float(f"robot_{side}laser_side_offset", 0.0)
        yaw = self.param_float(f"robot_{side}laser_angular_offset", 0.0)
        if stream == "rear" and f"robot_{side}laser_angular_offset" not in self.params:
            yaw = math.pi  # CARMEN's rear laser looks backwards
        return (x, y, yaw)

    def param_float(self, key: str, default: float) -> float:
        if key not in self.params:
            return default
        try:
            value = float(self.params[key])
        except ValueError:
            raise InputError(
                f"expected a number, got {self.params[key]!r}", file=self.path, field=f"PARAM {key}"
            ) from None
        if not math.isfinite(value):
            raise InputError(f"expected a finite number, got {value}", file=self.path, field=f"PARAM {key}")
        return value


# ============================================================================================ reading


def open_text(path: str | Path) -> IO[str]:
    """``path`` as text, decompressed by its first bytes (bzip2 ``BZh``, gzip ``1f 8b``, else plain)."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            magic = fh.read(3)
    except OSError as exc:
        raise InputError(f"cannot read the log: {exc.strerror}", file=p) from None
    raw: IO[bytes]
    if magic[:3] == b"BZh":
        raw = bz2.open(p, "rb")
    elif magic[:2] == b"\x1f\x8b":
        raw = gzip.open(p, "rb")  # type: ignore[assignment]
    else:
        raw = open(p, "rb")  # noqa: SIM115 (closed by the wrapper)
    return io.TextIOWrapper(raw, encoding="latin-1", newline=None)


def iter_lines(path: str | Path) -> Iterator[tuple[int, list[str]]]:
    """``(line number, words)`` of every non-empty, non-comment line."""
    p = Path(path)
    with open_text(p) as fh:
        try:
            for lineno, text in enumerate(fh, start=1):
                words = text.split()
                if not words or words[0].startswith("#"):
                    continue
                yield lineno, words
        except (OSError, EOFError, ValueError) as exc:  # truncated or corrupt compressed stream
            raise InputError(f"cannot decompress the log: {exc}", file=p) from None


def parse_stamp_ns(text: str) -> int:
    """``sec.frac`` as integer nanoseconds, exactly (no float rounding); ValueError if not a stamp."""
    m = _STAMP_RE.match(text)
    if m is None:
        if text.isdigit():
            return int(text) * NS_PER_S
        value = float(text)  # e.g. 1.5e-05; ValueError if not a number
        if not math.isfinite(value) or abs(value) > 1e11:
            raise ValueError(text)
        return int(round(value * NS_PER_S))
    frac = m.group(2)[:9].ljust(9, "0")
    return int(m.group(1)) * NS_PER_S + int(frac)


def stamp_candidates_ns(text: str) -> list[int]:
    """Every value ``text`` can stand for: as written, and, for a ``sec.dddddd`` stamp ending in ``k`` zeros,
    with ``1..k`` (at most 5) leading zeros of the microseconds restored (module docstring)."""
    value = parse_stamp_ns(text)
    m = _STAMP_RE.match(text)
    if m is None or len(m.group(2)) != 6:
        return [value]
    sec, frac = int(m.group(1)), m.group(2)
    out = [value]
    for k in range(1, 6):
        if frac[6 - k :] != "0" * k:
            break
        out.append(sec * NS_PER_S + int(frac[: 6 - k]) * 1000)
    return out


def _step_cost(dt_ns: int) -> float:
    """Cost of one step between consecutive stamps [s^2]: squared forward steps (so evenly spaced stamps
    win), backward steps 100 times dearer plus a fixed 0.01 s^2 (loggers interleave streams, so a few
    milliseconds back happen, but rarely)."""
    dt = dt_ns / NS_PER_S
    return dt * dt if dt >= 0 else 100.0 * dt * dt + 0.01


def repair_unpadded_stamps(texts: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns int64 (N,), repaired bool (N,))`` for stamps ``texts`` in file order (module docstring).

    A stamp with one candidate is taken as written. If every run of consecutive stamps with several
    candidates is in order as written (with the single-candidate stamps around it), the sequence shows no
    sign of the misprint and is kept as written. Otherwise each run takes the combination that minimises
    the summed :func:`_step_cost` of the steps from the single-candidate stamp before the run, through the
    run, to the one after it (dynamic programming over the candidates, at most 6 per stamp). With no
    single-candidate stamp at all, every stamp stays as written.
    """
    n = len(texts)
    cands = [stamp_candidates_ns(t) for t in texts]
    t = np.array([c[0] for c in cands], dtype=np.int64)
    repaired = np.zeros(n, dtype=bool)
    sure = [len(c) == 1 for c in cands]
    if not any(sure):
        return t, repaired
    runs: list[tuple[int, int]] = []  # [i, j) runs of several-candidate stamps
    i = 0
    while i < n:
        if sure[i]:
            i += 1
            continue
        j = i
        while j < n and not sure[j]:
            j += 1
        runs.append((i, j))
        i = j

    def in_order(i: int, j: int) -> bool:
        chain = t[max(i - 1, 0) : min(j + 1, n)]
        return bool(np.all(np.diff(chain) >= 0))

    if all(in_order(i, j) for i, j in runs):
        return t, repaired  # no sign of the misprint: every stamp as written
    for i, j in runs:
        left = int(t[i - 1]) if i > 0 else None
        right = int(t[j]) if j < n else None
        best = _best_path(cands[i:j], left, right)
        for k, v in enumerate(best):
            if v != cands[i + k][0]:
                t[i + k] = v
                repaired[i + k] = True
    return t, repaired


def _best_path(run: list[list[int]], left: int | None, right: int | None) -> list[int]:
    """The candidate per stamp of ``run`` minimising the step costs from ``left`` to ``right`` (Viterbi)."""
    cost = [0.0 if left is None else _step_cost(v - left) for v in run[0]]
    back: list[list[int]] = []
    for prev, cur in zip(run, run[1:], strict=False):
        step_cost: list[float] = []
        step_back: list[int] = []
        for v in cur:
            options = [cost[a] + _step_cost(v - u) for a, u in enumerate(prev)]
            a_best = min(range(len(options)), key=options.__getitem__)
            step_cost.append(options[a_best])
            step_back.append(a_best)
        cost = step_cost
        back.append(step_back)
    if right is not None:
        cost = [c + _step_cost(right - v) for c, v in zip(cost, run[-1], strict=True)]
    k = min(range(len(cost)), key=cost.__getitem__)
    path = [k]
    for step_back in reversed(back):
        k = step_back[k]
        path.append(k)
    path.reverse()
    return [cands[k] for cands, k in zip(run, path, strict=True)]


class _Fields:
    """Reads the numeric fields of one line, raising :class:`InputError` at ``FILE:LINE``."""

    def __init__(self, path: Path, lineno: int, words: list[str]) -> None:
        self.path = path
        self.lineno = lineno
        self.words = words
        self.pos = 1
        self.kind = words[0]

    def fail(self, message: str) -> InputError:
        return InputError(message, file=self.path, line=self.lineno, field=self.kind)

    def need(self, count: int, what: str) -> None:
        # 3 trailing words: ipc_timestamp ipc_hostname logger_timestamp
        if len(self.words) - self.pos < count + 3:
            raise self.fail(
                f"expected {what} then ipc_timestamp ipc_hostname logger_timestamp "
                f"({self.pos + count + 3} words in all), got {len(self.words)} words"
            )

    def floats(self, count: int, what: str) -> np.ndarray:
        self.need(count, what)
        chunk = self.words[self.pos : self.pos + count]
        try:
            values = np.array(chunk, dtype=np.float64)
        except ValueError:
            bad = next(w for w in chunk if not _is_float(w))
            raise self.fail(f"{what}: expected numbers, got {bad!r}") from None
        if not np.isfinite(values).all():
            bad = chunk[int(np.flatnonzero(~np.isfinite(values))[0])]
            raise self.fail(f"{what}: expected finite numbers, got {bad!r}")
        self.pos += count
        return values

    def count(self, what: str, *, limit: int = 100_000) -> int:
        self.need(1, what)
        word = self.words[self.pos]
        try:
            n = int(word)
        except ValueError:
            raise self.fail(f"{what}: expected a whole number, got {word!r}") from None
        if not 0 <= n <= limit:
            raise self.fail(f"{what}: expected 0 to {limit}, got {n}")
        self.pos += 1
        return n

    def stamp(self) -> str:
        """The ipc_timestamp after the fields read so far (checked as a number)."""
        if len(self.words) - self.pos != 3:
            raise self.fail(
                f"expected ipc_timestamp ipc_hostname logger_timestamp after field {self.pos - 1}, "
                f"got {len(self.words) - self.pos} words there"
            )
        text = self.words[self.pos]
        try:
            parse_stamp_ns(text)
        except ValueError:
            raise self.fail(f"ipc_timestamp: expected seconds like 976052857.337284, got {text!r}") from None
        return text


def _is_float(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def flaser_angle_increment_rad(n_beams: int) -> float:
    """CARMEN's guess of an old-layout scan's beam spacing from its beam count (readlog.c)."""
    if n_beams in (180, 181):
        return math.pi / 180.0
    if n_beams in (360, 361):
        return math.pi / 360.0
    if n_beams in (400, 401):
        return math.pi / 720.0
    return math.pi / max(n_beams - 1, 1)


class _LaserBuilder:
    def __init__(self, line_type: str) -> None:
        self.line_type = line_type
        self.stamps: list[str] = []
        self.lines: list[int] = []
        self.ranges: list[np.ndarray] = []
        self.laser_pose: list[np.ndarray] = []
        self.robot_pose: list[np.ndarray] = []
        self.config: tuple[float, float, float] | None = None  # start angle, increment, max range
        self.n_beams: int | None = None

    def add(
        self,
        f: _Fields,
        ranges: np.ndarray,
        config: tuple[float, float, float] | None,
        laser_pose: np.ndarray,
        robot_pose: np.ndarray,
        stamp: str,
    ) -> None:
        if self.n_beams is None:
            self.n_beams = ranges.size
        elif ranges.size != self.n_beams:
            raise f.fail(
                f"expected {self.n_beams} beams like the earlier {self.line_type} lines, got {ranges.size} "
                "(one laser must keep its beam count)"
            )
        if config is not None:
            if self.config is None:
                self.config = config
            elif any(abs(a - b) > 1e-9 for a, b in zip(config, self.config, strict=True)):
                raise f.fail(
                    "start_angle, angular_resolution and maximum_range differ from the earlier "
                    f"{self.line_type} lines (one laser must keep its configuration)"
                )
        self.stamps.append(stamp)
        self.lines.append(f.lineno)
        self.ranges.append(ranges.astype(np.float32))
        self.laser_pose.append(laser_pose)
        self.robot_pose.append(robot_pose)


def read_carmen(path: str | Path) -> CarmenLog:
    """Parse the CARMEN log ``path`` (module docstring); stamps are repaired over all lines together."""
    p = Path(path)
    params: dict[str, str] = {}
    skipped: dict[str, int] = {}
    odom_stamps: list[str] = []
    odom_vals: list[np.ndarray] = []
    true_stamps: list[str] = []
    true_vals: list[np.ndarray] = []
    lasers: dict[str, _LaserBuilder] = {}
    nan3 = np.full(3, np.nan)
    n_lines = 0
    for lineno, words in iter_lines(p):
        n_lines = lineno
        kind = words[0]
        if kind not in KNOWN_LINE_TYPES:
            skipped[kind] = skipped.get(kind, 0) + 1
            continue
        f = _Fields(p, lineno, words)
        if kind == "PARAM":
            if len(words) < 3:
                raise f.fail(f"expected PARAM name value ..., got {len(words)} words")
            params.setdefault(words[1], words[2])  # the first value of a key holds (CARMEN's param server)
            continue
        if kind == "ODOM":
            vals = f.floats(6, "x y theta tv rv accel")
            odom_stamps.append(f.stamp())
            odom_vals.append(vals)
            continue
        if kind == "TRUEPOS":
            vals = f.floats(6, "true_x true_y true_theta odom_x odom_y odom_theta")
            true_stamps.append(f.stamp())
            true_vals.append(vals[:3])
            continue
        builder = lasers.setdefault(kind, _LaserBuilder(kind))
        config: tuple[float, float, float] | None
        if kind in ("FLASER", "RLASER"):
            n = f.count("num_readings")
            ranges = f.floats(n, "range_readings")
            poses = f.floats(6, "x y theta odom_x odom_y odom_theta")
            config = None
            laser_pose, robot_pose = poses[:3], poses[3:]
        else:  # ROBOTLASER*, RAWLASER*
            head = f.floats(7, "laser_type start_angle fov angular_res max_range accuracy remission_mode")
            n = f.count("num_readings")
            ranges = f.floats(n, "range_readings")
            m = f.count("num_remissions")
            f.floats(m, "remissions")
            config = (float(head[1]), float(head[3]), float(head[4]))
            if kind.startswith("ROBOTLASER"):
                poses = f.floats(
                    11,
                    "laser_x laser_y laser_theta robot_x robot_y robot_theta laser_tv laser_rv "
                    "forward_safety_dist side_safety_dist turn_axis",
                )
                laser_pose, robot_pose = poses[:3], poses[3:6]
            else:
                laser_pose, robot_pose = nan3, nan3
        builder.add(f, ranges, config, laser_pose, robot_pose, f.stamp())

    # repair the stamps of each line type on its own: one sensor's stamps advance in file order, but the
    # streams interleave with their own latencies (Freiburg 079's scans are stamped ~0.1 s before the
    # odometry lines logged around them)
    texts_of = {"ODOM": odom_stamps, "TRUEPOS": true_stamps, **{k: b.stamps for k, b in lasers.items()}}
    t_of: dict[str, np.ndarray] = {}
    n_fixed = 0
    for k, texts in texts_of.items():
        t_of[k], fixed = repair_unpadded_stamps(texts)
        n_fixed += int(fixed.sum())

    odom = np.array(odom_vals, dtype=np.float64).reshape(-1, 6)
    scans: dict[str, LaserScans] = {}
    for kind, b in lasers.items():
        n = b.n_beams or 0
        if b.config is not None:
            a0, inc, rmax = b.config
        else:
            side = "front" if kind == "FLASER" else "rear"
            a0 = -0.5 * math.pi
            inc = flaser_angle_increment_rad(n)
            rmax = _param_or(params, f"robot_{side}_laser_max", DEFAULT_MAX_RANGE_M, p)
        scans[kind] = LaserScans(
            line_type=kind,
            t_ns=t_of[kind],
            stamp_text=list(b.stamps),
            line=np.array(b.lines, dtype=np.int64),
            ranges_m=np.array(b.ranges, dtype=np.float32).reshape(-1, n),
            angle_min_rad=a0,
            angle_increment_rad=inc,
            max_range_m=rmax,
            laser_pose=np.array(b.laser_pose, dtype=np.float64).reshape(-1, 3),
            robot_pose=np.array(b.robot_pose, dtype=np.float64).reshape(-1, 3),
        )
    return CarmenLog(
        path=p,
        params=params,
        odom_t_ns=t_of["ODOM"],
        odom_pose=np.ascontiguousarray(odom[:, :3]),
        odom_twist=np.ascontiguousarray(odom[:, 3:5]),
        lasers=scans,
        truepos_t_ns=t_of["TRUEPOS"],
        truepos_pose=np.array(true_vals, dtype=np.float64).reshape(-1, 3),
        skipped=dict(sorted(skipped.items())),
        repaired_stamps=n_fixed,
        n_lines=n_lines,
    )


def _param_or(params: dict[str, str], key: str, default: float, path: Path) -> float:
    if key not in params:
        return default
    try:
        value = float(params[key])
    except ValueError:
        raise InputError(f"expected a number, got {params[key]!r}", file=path, field=f"PARAM {key}") from None
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"expected a finite number > 0, got {value}", file=path, field=f"PARAM {key}")
    return value
