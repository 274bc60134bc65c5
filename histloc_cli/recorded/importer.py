"""``histloc import carmen`` as a library call: a raw CARMEN log (and its corrected twin) to a
:class:`~histloc_cli.recorded.writer.RecordedLog`.

What goes where:

* ``/odom``: the ``ODOM`` lines (own frame; sorted by stamp, stable), as recorded except where the pose
  contradicts the line's own velocity: a step whose translation points forwards while the mean ``tv`` of
  its two lines is negative is reversed (:func:`signed_odometry`; Freiburg 079's driver logs 11 m of
  backing off as forward travel). ``keep_odometry`` keeps the poses as logged. With ``odometry_lag``
  ``"auto"`` (the default) the odometry's clock offset against the laser's is measured from the scans
  (:mod:`~histloc_cli.recorded.clock`) and, from ``LAG_MIN_S`` on, the ODOM stamps are shifted by it
  (Freiburg 079: 0.11 s); ``"off"`` keeps the stamps, a number shifts them by that many seconds.
* ``/scan``: the scans of the chosen laser (``front`` by default: ``ROBOTLASER1``, else ``FLASER``, else
  ``RAWLASER1``), geometry from the line layout, maximum range from ``PARAM robot_front_laser_max``
  (CARMEN's 80 m otherwise); readings at or beyond it mean "no return".
* ``/tf_static``: base_link -> laser from ``PARAM robot_frontlaser_offset`` (and the side / angular
  offsets where the log has them).
* ``/ground_truth/pose``: with ``truth=CORRECTED``, the corrected poses paired to raw scans by content and
  carried along odometry between them (:mod:`~histloc_cli.recorded.truth`); without it, ``TRUEPOS`` lines
  if the raw log has them (simulator logs); else none.
* with ``sonar_from_laser``: ``/sonar/range`` from :mod:`~histloc_cli.recorded.sonar_from_laser` instead of
  ``/scan``.

The metadata (``histloc`` record) names each input file (name only, so the bytes do not depend on where
the files lie), its sha256 and size, the options, the importer version, the counts (scans, odometry,
truth pairs and how they were found, repaired stamps, skipped line types) and the sensor.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from histloc_cli.errors import InputError
from histloc_cli.maps import load_map
from histloc_cli.recorded import IMPORTER_VERSION
from histloc_cli.recorded import sonar_from_laser as sfl
from histloc_cli.recorded.carmen import LASER_LINE_TYPES, read_carmen
from histloc_cli.recorded.clock import estimate_odometry_lag
from histloc_cli.recorded.truth import (
    DEFAULT_TOLERANCE_S,
    carry_truth,
    corrected_base_poses,
    pair_scans,
)
from histloc_cli.recorded.writer import LaserSeries, RecordedLog, SonarSeries


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", file=path) from None
    return h.hexdigest()


def dataset_name(path: str | Path) -> str:
    """File name without its log/compression suffixes (``intel.clf.bz2`` -> ``intel``)."""
    name = Path(path).name
    for suffix in (".bz2", ".gz", ".clf", ".log", ".bag", ".txt"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return name or Path(path).name


def input_record(role: str, path: str | Path) -> dict[str, Any]:
    p = Path(path)
    return {"role": role, "file": p.name, "sha256": file_sha256(p), "bytes": p.stat().st_size}


@dataclass(frozen=True)
class ImportSummary:
    """Counts of one import, for the command's one-line report."""

    scans: int
    odometry: int
    truth_poses: int
    truth_paired: int
    corrected_scans: int
    repaired_stamps: int
    skipped: dict[str, int]
    sonars: int  # pseudo-sonar transducers covered (0 without --sonar-from-laser)
    reversed_steps: int = 0  # odometry steps reversed by :func:`signed_odometry`
    reversed_m: float = 0.0  # their length
    odometry_lag_s: float = 0.0  # the lag the ODOM stamps were corrected by (0: none)
    lag_measured: bool = False  # measured from the scans (else given)

    def warnings(self) -> list[str]:
        """One line for each way the odometry was changed."""
        out = []
        if self.reversed_steps:
            out.append(
                f"{self.reversed_steps} odometry steps ({self.reversed_m:.1f} m) moved forwards while their "
                "logged velocity tv was negative; reversed them (--keep-odometry keeps the poses as logged)"
            )
        if self.odometry_lag_s and self.lag_measured:
            out.append(lag_warning(self.odometry_lag_s))
        return out

    def describe(self) -> str:
        parts = [f"{self.scans} scans", f"{self.odometry} odometry messages"]
        if self.corrected_scans:
            parts.append(
                f"truth: {self.truth_paired} of {self.corrected_scans} corrected scans paired, "
                f"{self.truth_poses} poses"
            )
        elif self.truth_poses:
            parts.append(f"truth: {self.truth_poses} TRUEPOS poses")
        if self.sonars:
            parts.append(f"{self.sonars} pseudo-sonars")
        if self.repaired_stamps:
            parts.append(f"{self.repaired_stamps} stamps repaired")
        if self.skipped:
            parts.append("skipped " + ", ".join(f"{n} {k}" for k, n in self.skipped.items()))
        return "; ".join(parts)


def _interp_pose(t_query: np.ndarray, t: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Planar poses at ``t_query`` by linear interpolation (yaw unwrapped), held at the ends."""
    base = int(t[0])
    tq = (t_query - base).astype(np.float64)
    tt = (t - base).astype(np.float64)
    out = np.empty((tq.size, 3))
    out[:, 0] = np.interp(tq, tt, pose[:, 0])
    out[:, 1] = np.interp(tq, tt, pose[:, 1])
    yaw = np.interp(tq, tt, np.unwrap(pose[:, 2]))
    out[:, 2] = np.remainder(yaw + math.pi, 2 * math.pi) - math.pi
    return out


def signed_odometry(pose: np.ndarray, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Odometry poses (M, 3) whose steps move the way the logged velocities say, and the mask (M - 1,) of
    the steps that were reversed.

    A step ``k -> k + 1`` is reversed when its translation, in the frame of pose ``k``, points forwards
    while the mean translational velocity ``tv`` of its two lines is negative: the robot backed off, and
    the driver integrated the distance without its sign. Its heading change is kept (the headings come
    from the log unchanged), so every later position moves by the reversed steps' displacements and
    nothing else. Logs whose ``tv`` is 0 throughout (Intel) or whose poses agree with it come back as
    they are.
    """
    n = pose.shape[0]
    if n < 2:
        return pose, np.zeros(0, dtype=bool)
    dp = np.diff(pose[:, :2], axis=0)
    forward = dp[:, 0] * np.cos(pose[:-1, 2]) + dp[:, 1] * np.sin(pose[:-1, 2])
    mask = (twist[1:, 0] + twist[:-1, 0] < 0.0) & (forward > 0.0)
    if not mask.any():
        return pose, mask
    sign = np.where(mask, -1.0, 1.0)[:, None]
    out = pose.copy()
    out[1:, :2] = pose[0, :2] + np.cumsum(sign * dp, axis=0)
    return out, mask


def lag_warning(lag_s: float) -> str:
    """The one line that says the odometry was re-stamped by a measured lag."""
    ahead = "ahead of" if lag_s < 0 else "behind"
    return (
        f"the odometry's clock runs {abs(lag_s):.2f} s {ahead} the laser's (the scans' own rotations "
        f"against the odometry's turns); shifted the odometry stamps by {-lag_s:+.2f} s (--odometry-lag off "
        "keeps them)"
    )


def odometry_clock(
    odometry_lag: str | float, scan: LaserSeries, odom_t_ns: np.ndarray, odom_yaw_rad: np.ndarray
) -> tuple[float, dict[str, str]]:
    """The lag [s] to correct the odometry's stamps by (``odometry_lag``: auto, off or seconds) and the
    metadata that records it (``odometry_lag_s``; with auto also what was measured). Both series sorted."""
    meta: dict[str, str] = {}
    lag_s = 0.0
    if odometry_lag == "auto":
        est = estimate_odometry_lag(scan.t_ns, scan.ranges_m, scan.angle_min_rad, scan.angle_increment_rad,
                                    scan.range_max_m, odom_t_ns, odom_yaw_rad)  # fmt: skip
        if est is not None:
            meta = {"odometry_lag_measured_s": repr(est.lag_s), "odometry_lag_pairs": str(est.pairs)}
            lag_s = est.lag_s if abs(est.lag_s) >= LAG_MIN_S else 0.0
    elif not isinstance(odometry_lag, str):
        lag_s = float(odometry_lag)
    if lag_s > 0 and odom_t_ns.size and int(odom_t_ns[0]) - int(round(lag_s * 1e9)) < 0:
        # stamps near the clock's zero, as a synthetic log's: re-stamped they would precede it (MCAP log
        # times are unsigned)
        if odometry_lag != "auto":
            raise InputError(
                f"a lag of {lag_s:g} s would stamp the first odometry message before the clock's zero",
                field="--odometry-lag",
            )
        lag_s = 0.0  # measured: the odometry is kept as logged
    meta["odometry_lag_s"] = repr(float(lag_s))
    return lag_s, meta


#: the smallest measured clock offset the importer corrects [s]; below it the measurement is noise (Intel:
#: 0.00 s; a 10 Hz odometry is stamped to 0.1 s)
LAG_MIN_S = 0.05
#: the largest offset given by hand [s]
LAG_MAX_S = 1.0


def parse_odometry_lag(text: str | float) -> str | float:
    """``"auto"``, ``"off"`` or a lag in seconds (finite, within +-LAG_MAX_S); InputError otherwise."""
    if isinstance(text, str) and text in ("auto", "off"):
        return text
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = math.nan
    if not math.isfinite(value) or abs(value) > LAG_MAX_S:
        raise InputError(
            f"expected auto, off or a lag in seconds within +-{LAG_MAX_S:g}, got {text!r}",
            field="--odometry-lag",
        )
    return value


def import_carmen(
    raw_path: str | Path,
    *,
    truth_path: str | Path | None = None,
    map_path: str | Path | None = None,
    sonar_from_laser: bool = False,
    laser: str = "front",
    pair_tolerance_s: float = DEFAULT_TOLERANCE_S,
    keep_odometry: bool = False,
    odometry_lag: str | float = "auto",
) -> tuple[RecordedLog, ImportSummary]:
    """Read ``raw_path`` (and ``truth_path``, ``map_path``) into a :class:`RecordedLog` (module docstring)."""
    odometry_lag = parse_odometry_lag(odometry_lag)
    if laser not in LASER_LINE_TYPES:
        raise InputError(f"expected one of {', '.join(LASER_LINE_TYPES)}, got {laser!r}", field="--laser")
    raw_path = Path(raw_path)
    raw = read_carmen(raw_path)
    scans = raw.laser(laser)
    if scans is None:
        names = "/".join(LASER_LINE_TYPES[laser])
        raise InputError(f"the log has no {laser} laser lines ({names})", file=raw_path)
    if raw.odom_t_ns.size < 2:
        raise InputError(
            "the log has fewer than two ODOM lines; histloc needs the wheel odometry", file=raw_path
        )
    o_order = np.argsort(raw.odom_t_ns, kind="stable")
    odom_t, logged_pose, odom_twist = raw.odom_t_ns[o_order], raw.odom_pose[o_order], raw.odom_twist[o_order]
    odom_pose, reversed_steps = (
        (logged_pose, np.zeros(0, dtype=bool)) if keep_odometry else signed_odometry(logged_pose, odom_twist)
    )
    s_order = np.argsort(scans.t_ns, kind="stable")
    scan_t = scans.t_ns[s_order]
    ranges = scans.ranges_m[s_order]
    robot_pose = scans.robot_pose[s_order]
    mount = raw.laser_mount(laser)
    laser_series = LaserSeries(
        t_ns=scan_t,
        ranges_m=ranges,
        angle_min_rad=scans.angle_min_rad,
        angle_increment_rad=scans.angle_increment_rad,
        range_min_m=0.0,
        range_max_m=scans.max_range_m,
        mount=mount,
    )
    lag_s, lag_meta = odometry_clock(odometry_lag, laser_series, odom_t, odom_pose[:, 2])
    if lag_s:
        # the odometry stamped t + lag describes the robot at the scans' t: stamp it t
        odom_t = odom_t - int(round(lag_s * 1e9))
    if not np.isfinite(robot_pose).all() or lag_s:
        # RAWLASER has no pose in the line; with the stamps corrected the line's (the latest ODOM then) is
        # no longer the odometry at the scan
        robot_pose = _interp_pose(scan_t, odom_t, odom_pose)
    elif reversed_steps.any():  # the scans' own odometry poses move with the repaired ODOM positions
        repaired = _interp_pose(scan_t, odom_t, odom_pose)[:, :2]
        robot_pose = robot_pose.copy()
        robot_pose[:, :2] += repaired - _interp_pose(scan_t, odom_t, logged_pose)[:, :2]

    gt_t = np.zeros(0, dtype=np.int64)
    gt_pose = np.zeros((0, 3))
    inputs = [input_record("raw", raw_path)]
    truth_meta: dict[str, str] = {}
    n_paired = n_corrected = 0
    if truth_path is not None:
        truth_path = Path(truth_path)
        cor = read_carmen(truth_path)
        inputs.append(input_record("truth", truth_path))
        cscans = cor.laser(laser)
        if cscans is None or cscans.n_scans == 0:
            raise InputError(f"the corrected log has no {laser} laser lines to pair", file=truth_path)
        pairing = pair_scans(ranges, scan_t, cscans.ranges_m, cscans.t_ns, tolerance_s=pair_tolerance_s)
        ok = pairing.raw_index >= 0
        n_paired, n_corrected = pairing.n_paired, cscans.n_scans
        if n_paired == 0:
            raise InputError(
                "no scan of the corrected log matches a raw scan (by range values, nor by time within "
                f"{pair_tolerance_s} s); is it the corrected log of this raw log?",
                file=truth_path,
            )
        base = corrected_base_poses(cscans.laser_pose[ok], cscans.robot_pose[ok], mount)
        gt_t, gt_pose = carry_truth(scan_t, robot_pose, pairing.raw_index[ok], base)
        truth_meta = {
            "truth_source": "corrected log, paired by range content, carried along odometry between pairs",
            "truth_paired": str(n_paired),
            "truth_corrected_scans": str(n_corrected),
            "truth_paired_by_content": str(pairing.by_content),
            "truth_paired_by_time": str(pairing.by_time),
            "truth_clock_offset_ns": str(pairing.clock_offset_ns),
        }
    elif raw.truepos_t_ns.size:
        order = np.argsort(raw.truepos_t_ns, kind="stable")
        gt_t, gt_pose = raw.truepos_t_ns[order], raw.truepos_pose[order]
        truth_meta = {"truth_source": "TRUEPOS lines of the raw log"}

    grid = None
    if map_path is not None:
        grid = load_map(map_path)
        inputs.append(input_record("map", map_path))
        image = _map_image(Path(map_path))
        if image is not None:
            inputs.append(input_record("map_image", image))

    scan_series: LaserSeries | None = None
    sonar_series: SonarSeries | None = None
    n_sonars = 0
    a_max = scans.angle_min_rad + (scans.n_beams - 1) * scans.angle_increment_rad
    if sonar_from_laser:
        mounts = sfl.pioneer_mounts()
        covered = sfl.covered_sonars(
            mounts, laser_mount=mount, angle_min_rad=scans.angle_min_rad, angle_max_rad=a_max
        )
        n_sonars = int(covered.size)
        if n_sonars == 0:
            raise InputError(
                "the laser covers none of the Pioneer sonar bearings", field="--sonar-from-laser"
            )
        readings = sfl.pseudo_sonar_ranges(
            ranges,
            angle_min_rad=scans.angle_min_rad,
            angle_increment_rad=scans.angle_increment_rad,
            laser_max_m=scans.max_range_m,
            laser_mount=mount,
            sonar_mounts=mounts[covered],
        )
        sonar_series = SonarSeries(
            t_ns=np.repeat(scan_t, n_sonars),
            sonar_id=np.tile(covered.astype(np.int16), scan_t.size),
            range_m=readings.reshape(-1).astype(np.float32),
            mounts=mounts,
            beam_width_rad=math.radians(sfl.CONE_DEG),
            range_min_m=sfl.RANGE_MIN_M,
            range_max_m=sfl.RANGE_MAX_M,
        )
        sensor = sfl.SENSOR_DESCRIPTION
    else:
        scan_series = laser_series
        sensor = f"laser ({scans.line_type}, {scans.n_beams} beams)"

    options = {
        "laser": laser,
        "sonar_from_laser": bool(sonar_from_laser),
        "pair_tolerance_s": float(pair_tolerance_s),
        "truth": truth_path is not None,
        "map": map_path is not None,
        "keep_odometry": bool(keep_odometry),
        "odometry_lag": odometry_lag,
    }
    metadata = {
        "source_format": "carmen",
        "importer_version": IMPORTER_VERSION,
        "scenario_name": dataset_name(raw_path),
        "inputs": json.dumps(inputs, separators=(",", ":")),
        "options": json.dumps(options, sort_keys=True, separators=(",", ":")),
        "sensor": sensor,
        "laser_line_type": scans.line_type,
        "scans": str(scan_t.size),
        "odometry": str(odom_t.size),
        "odometry_reversed_steps": str(int(reversed_steps.sum())),
        **lag_meta,
        "repaired_stamps": str(raw.repaired_stamps),
        "skipped_lines": json.dumps(raw.skipped, sort_keys=True, separators=(",", ":")),
        **truth_meta,
    }
    if sonar_series is not None:
        metadata["pseudo_sonar_cone_deg"] = repr(sfl.CONE_DEG)
    log = RecordedLog(
        odom_t_ns=odom_t,
        odom_pose=odom_pose,
        odom_twist=odom_twist,
        gt_t_ns=gt_t,
        gt_pose=gt_pose,
        scan=scan_series,
        sonar=sonar_series,
        grid=grid,
        metadata=metadata,
    )
    summary = ImportSummary(
        scans=int(scan_t.size),
        odometry=int(odom_t.size),
        truth_poses=int(gt_t.size),
        truth_paired=n_paired,
        corrected_scans=n_corrected,
        repaired_stamps=raw.repaired_stamps,
        skipped=dict(raw.skipped),
        sonars=n_sonars,
        reversed_steps=int(reversed_steps.sum()),
        reversed_m=float(np.hypot(*np.diff(logged_pose[:, :2], axis=0)[reversed_steps].T).sum()),
        odometry_lag_s=float(lag_s),
        lag_measured=odometry_lag == "auto",
    )
    return log, summary


def _map_image(map_path: Path) -> Path | None:
    """The image file a map_server YAML names (for its sha256), or None."""
    if map_path.suffix.lower() not in (".yaml", ".yml"):
        return None
    import yaml

    try:
        meta = yaml.safe_load(map_path.read_text())
    except (OSError, yaml.YAMLError):
        return None
    image = meta.get("image") if isinstance(meta, dict) else None
    if not isinstance(image, str):
        return None
    p = Path(image) if Path(image).is_absolute() else map_path.parent / image
    return p if p.is_file() else None

