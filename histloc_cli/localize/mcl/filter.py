"""The MCL update loop: run.mcap -> :class:`~histloc_cli.log.records.LocalizationRecord`.

One output pose per ``output.update_period_s`` of log time. At each tick, as AMCL does:

1. the odometry since the last *filter* update; if it exceeds ``update_min_d`` or ``update_min_a`` (or
   the filter has not seen a reading yet), a filter update follows, else the last estimate is carried
   forward with the odometry (AMCL's map -> odom transform) and the tick costs nothing;
2. motion: every particle samples the odometry step (:mod:`.motion`, Table 5.6);
3. measurement: the readings since the previous filter update (the newest ``window_readings``),
   subsampled evenly to ``max_beams``, each placed in the robot frame of this tick with the odometry,
   weigh the particles (:mod:`.sensor`: likelihood field or beam model; laser and sonar each with its own
   settings); w_slow and w_fast follow the average likelihood (Table 8.3);
4. resampling (:mod:`.resample`): every ``resample_interval`` filter updates, if the effective sample size
   fell below ``resample_ess_fraction`` of the count: low-variance, KLD-limited, with random particles
   while w_fast < w_slow (augmented MCL);
5. the estimate: the heaviest cluster's weighted mean (AMCL); the covariance of the whole weighted cloud;
   the hypotheses are the cluster means with their weights; diagnostics level OK only while the cloud is
   concentrated (largest position std below ``confident_sigma_m``) and one cluster holds at least
   ``confident_cluster_weight`` of the weight, else WARN.

The start is global: ``max_particles`` uniform over the free cells with uniform headings; no compass and
no true pose is used. Every draw comes from one ``numpy.random.Generator(PCG64(seed))`` in a fixed
order, so the same log and config give the same estimates; CPU times (``time.thread_time``) are the only
non-reproducible output and are 0 with ``record_timing=False``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from histloc_cli.localize.inputs import LocalizerInputs, read_inputs
from histloc_cli.localize.mcl.config import (
    Combination,
    FilterConfig,
    MclConfig,
    OutputConfig,
    RangeModelConfig,
    SensorModel,
)
from histloc_cli.localize.mcl.motion import odometry_deltas, sample_motion_odometry, wrap_angle
from histloc_cli.localize.mcl.resample import (
    BinGrid,
    cluster_particles,
    cluster_stats,
    kld_resample,
    van_der_corput_order,
)
from histloc_cli.localize.mcl.sensor import (
    COMBINE_AMCL,
    COMBINE_PRODUCT,
    beam_model_loglik,
    build_likelihood_field,
    likelihood_field_loglik,
)
from histloc_cli.log.records import LocalizationRecord
from histloc_cli.maps import GridMap

ProgressFn = Callable[[int, int], None]

METHOD = "mcl"

#: Resampling waits for the effective sample size to fall; but random particles enter only when it
#: happens, and a cloud that is uniformly wrong (a kidnap) keeps its weights even. So a resampling also
#: happens when augmented MCL asks for at least this share of random particles.
RECOVERY_RESAMPLE_PROBABILITY = 0.05
MODE_GLOBAL = "global"
MODE_TRACKING = "tracking"
MODE_NO_DATA = "no_data"


def localize_mcl(
    run_path: str | Path,
    *,
    config: MclConfig | None = None,
    map_path: str | Path | None = None,
    progress: ProgressFn | None = None,
    record_timing: bool = True,
) -> LocalizationRecord:
    """Replay the log at ``run_path`` through MCL; the map comes from ``/map`` or ``map_path``."""
    cfg = config if config is not None else MclConfig()
    inputs = read_inputs(run_path, cfg.input_config(), map_path=map_path)
    return localize_mcl_inputs(inputs, config=cfg, progress=progress, record_timing=record_timing)


# ------------------------------------------------------------------------------------------ helpers


def _interp_odometry(t_ns: np.ndarray, pose: np.ndarray, at_ns: np.ndarray) -> np.ndarray:
    """Odometry poses (frame odom) at ``at_ns``, linear in x, y and unwrapped yaw: float64 (len, 3)."""
    t = (t_ns - t_ns[0]).astype(np.float64)
    q = (np.asarray(at_ns, dtype=np.int64) - t_ns[0]).astype(np.float64)
    yaw = np.unwrap(pose[:, 2])
    return np.stack([np.interp(q, t, pose[:, 0]), np.interp(q, t, pose[:, 1]), np.interp(q, t, yaw)], axis=-1)


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose ``b`` in the frame of pose ``a`` (both (..., 3) in one frame): a^-1 * b."""
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, b[..., 2] - a[..., 2]], axis=-1)


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a * b: pose ``b`` given in frame ``a`` expressed in ``a``'s parent frame."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack(
        [
            a[..., 0] + c * b[..., 0] - s * b[..., 1],
            a[..., 1] + s * b[..., 0] + c * b[..., 1],
            a[..., 2] + b[..., 2],
        ],
        axis=-1,
    )


class _FreeSpace:
    """Uniform poses over the map's free cells (global initialization and augmented MCL)."""

    def __init__(self, grid: GridMap) -> None:
        rows, cols = np.nonzero(grid.occupancy == 0)
        if rows.size == 0:
            raise ValueError("the map has no free cell to spread particles over")
        self.x0 = grid.origin_x_m + cols.astype(np.float64) * grid.resolution_m
        self.y0 = grid.origin_y_m + rows.astype(np.float64) * grid.resolution_m
        self.res = grid.resolution_m

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        cell = rng.integers(0, self.x0.size, size=n)
        off = rng.random((n, 3))
        return np.column_stack(
            [
                self.x0[cell] + off[:, 0] * self.res,
                self.y0[cell] + off[:, 1] * self.res,
                (off[:, 2] * 2.0 - 1.0) * math.pi,
            ]
        )


class _Model:
    """One sensor type's measurement model, prepared for the kernels."""

    def __init__(self, rc: RangeModelConfig, grid: GridMap) -> None:
        self.rc = rc
        self.combine = COMBINE_AMCL if rc.combination is Combination.amcl else COMBINE_PRODUCT
        self.grid = grid
        if rc.model is SensorModel.likelihood_field:
            self.field, self.far = build_likelihood_field(
                grid, sigma_hit_m=rc.sigma_hit_m, max_dist_m=rc.likelihood_max_dist_m
            )
        else:
            self.obstacles = np.ascontiguousarray(grid.occupancy != 0, dtype=np.uint8)

    def loglik(
        self,
        poses: np.ndarray,
        beams: np.ndarray,
        rng_m: np.ndarray,
        rmax: np.ndarray,
        half: np.ndarray,
        out: np.ndarray,
    ) -> None:
        rc, g = self.rc, self.grid
        if rc.model is SensorModel.likelihood_field:
            likelihood_field_loglik(
                poses,
                beams,
                rng_m,
                rmax,
                self.field,
                self.far,
                g.origin_x_m,
                g.origin_y_m,
                g.resolution_m,
                rc.z_hit,
                rc.z_rand,
                self.combine,
                out,
            )
        else:
            beam_model_loglik(
                poses,
                beams,
                rng_m,
                rmax,
                half,
                rc.cone_rays,
                self.obstacles,
                g.origin_x_m,
                g.origin_y_m,
                g.resolution_m,
                rc.z_hit,
                rc.z_short,
                rc.z_max,
                rc.z_rand,
                rc.sigma_hit_m,
                rc.lambda_short,
                self.combine,
                out,
            )


def _window(lo_prev: int, hi: int, cap: int, max_beams: int) -> np.ndarray:
    """Reading indices of one update: those in [lo_prev, hi), the newest ``cap``, evenly thinned."""
    lo = max(lo_prev, hi - cap)
    n = hi - lo
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    if n <= max_beams:
        return np.arange(lo, hi, dtype=np.int64)
    return lo + (np.arange(max_beams, dtype=np.int64) * n) // max_beams


@dataclass
class _Estimate:
    """What one filter update publishes."""

    pose: np.ndarray  # (3,) the heaviest cluster's weighted mean, frame map
    cov: np.ndarray  # (3, 3) covariance of the whole weighted cloud
    hyps: np.ndarray  # (H, 3) cluster means, heaviest first
    hyp_w: np.ndarray  # (H,) their weights
    confident: bool  # concentrated cloud with one dominant cluster


def _estimate(
    particles: np.ndarray, weights: np.ndarray, bins: BinGrid, labels: np.ndarray, oc: OutputConfig
) -> _Estimate:
    """Clusters of the cloud (AMCL pf_cluster_stats); the estimate is the heaviest one's mean."""
    n_p = particles.shape[0]
    n_cl = cluster_particles(particles, *bins.args(), labels[:n_p])
    cw, means, cov = cluster_stats(particles, weights, labels[:n_p], n_cl)
    best = np.argsort(-cw, kind="stable")[: oc.max_hypotheses]
    hyps = means[best]
    hyp_w = cw[best]
    # largest eigenvalue of the symmetric 2 x 2 position block, closed form
    a_, b_, d_ = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
    sigma_max = math.sqrt(max(0.5 * (a_ + d_) + math.sqrt(0.25 * (a_ - d_) ** 2 + b_ * b_), 0.0))
    confident = sigma_max < oc.confident_sigma_m and float(hyp_w[0]) >= oc.confident_cluster_weight
    return _Estimate(hyps[0].copy(), cov, hyps, hyp_w, confident)


def _random_probability(w_slow: float, w_fast: float, fc: FilterConfig) -> float:
    """Augmented MCL (Table 8.3): the share of random particles, max(0, 1 - w_fast / w_slow)."""
    if w_slow > 0.0 and fc.recovery_alpha_slow > 0.0:
        return max(0.0, 1.0 - w_fast / w_slow)
    return 0.0


def _resample(
    particles: np.ndarray,
    weights: np.ndarray,
    w_slow: float,
    w_fast: float,
    fc: FilterConfig,
    rng: np.random.Generator,
    free: _FreeSpace,
    order: np.ndarray,
    bins: BinGrid,
) -> tuple[np.ndarray, int, bool]:
    """Low-variance, KLD-limited resampling with augmented MCL's random particles.

    Returns the new particles, how many of them are random, and whether w_slow / w_fast must be reset.
    """
    p_random = _random_probability(w_slow, w_fast, fc)
    m = fc.max_particles
    rand_u = rng.random(m)
    r = float(rng.random())
    take = rand_u < p_random
    random_poses = np.zeros((m, 3))
    n_want = int(np.count_nonzero(take))
    if n_want:
        random_poses[take] = free.draw(rng, n_want)
    out = np.empty((m, 3))
    n_new, n_rand = kld_resample(
        particles,
        np.cumsum(weights),
        r,
        order,
        rand_u,
        p_random,
        random_poses,
        fc.min_particles,
        fc.kld_err,
        fc.kld_z,
        *bins.args(),
        out,
    )
    return out[:n_new].copy(), int(n_rand), p_random > 0.0


def _warm_up(models: dict[bool, _Model], bins: BinGrid, order: np.ndarray, labels: np.ndarray) -> None:
    """Call every kernel once on one particle before the loop: a fresh process loads each compiled kernel
    from numba's cache on its first call, which would otherwise be counted in the first update's CPU time."""
    one = np.zeros((1, 3))
    sample_motion_odometry(one, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.zeros((1, 3)))
    beam = np.zeros((1, 3))
    out = np.zeros(1)
    for model in models.values():
        model.loglik(one, beam, np.ones(1), np.full(1, 2.0), np.full(1, 0.1), out)
    drawn = np.empty((order.shape[0], 3))
    kld_resample(
        one, np.ones(1), 0.5, order, np.ones(order.shape[0]), 0.0, drawn, 1, 0.01, 0.99, *bins.args(), drawn
    )
    n_cl = cluster_particles(one, *bins.args(), labels[:1])
    cluster_stats(one, np.ones(1), labels[:1], n_cl)


# --------------------------------------------------------------------------------------- main loop


def localize_mcl_inputs(
    inputs: LocalizerInputs,
    *,
    config: MclConfig | None = None,
    progress: ProgressFn | None = None,
    record_timing: bool = True,
) -> LocalizationRecord:
    """Run MCL over already-read inputs (see :func:`localize_mcl` and the module docstring)."""
    cfg = config if config is not None else MclConfig()
    fc, oc, mc = cfg.filter, cfg.output, cfg.motion
    grid = inputs.grid
    rng = np.random.default_rng(np.random.PCG64(cfg.seed))
    free = _FreeSpace(grid)
    width_m, height_m = grid.size_m
    bins = BinGrid.over(
        grid.origin_x_m, grid.origin_y_m, width_m, height_m, size_m=fc.bin_size_m, size_deg=fc.bin_size_deg
    )
    order = van_der_corput_order(fc.max_particles)

    t_read = inputs.reading_t_ns
    is_laser = inputs.reading_is_laser
    models: dict[bool, _Model] = {}
    for laser in (False, True):
        if np.any(is_laser == laser):
            models[laser] = _Model(cfg.laser if laser else cfg.sonar, grid)
    # each reading's sensor pose in frame odom at its own stamp
    robot_at_read = _interp_odometry(inputs.odom_t_ns, inputs.odom_pose, t_read)
    sensor_odom = _compose(robot_at_read, inputs.reading_mount)
    idx_of_type = {laser: np.flatnonzero(is_laser == laser) for laser in models}

    period_ns = int(round(oc.update_period_s * 1e9))
    t_start = int(max(inputs.odom_t_ns[0], t_read[0]))
    t_end = int(inputs.odom_t_ns[-1])
    upd_t = np.arange(t_start + period_ns, t_end + 1, period_ns, dtype=np.int64)
    n_upd = int(upd_t.size)
    odo_upd = _interp_odometry(inputs.odom_t_ns, inputs.odom_pose, upd_t)

    pose = np.zeros((n_upd, 3))
    pose_cov = np.zeros((n_upd, 3, 3))
    hyp_offsets = np.zeros(n_upd + 1, dtype=np.int64)
    hyp_pose_list: list[np.ndarray] = []
    hyp_prob_list: list[np.ndarray] = []
    diag_n = np.zeros(n_upd, dtype=np.int32)
    diag_maxp = np.zeros(n_upd)
    diag_cpu = np.zeros(n_upd)
    diag_level = np.ones(n_upd, dtype=np.uint8)
    diag_mode: list[str] = []

    if cfg.initial_pose is None:
        particles = free.draw(rng, fc.max_particles)  # global localization: uniform over free space
    else:  # a given start (AMCL initial_pose_*), Gaussian around it
        ip = cfg.initial_pose
        particles = np.column_stack(
            [
                ip.x_m + ip.sigma_xy_m * rng.standard_normal(fc.max_particles),
                ip.y_m + ip.sigma_xy_m * rng.standard_normal(fc.max_particles),
                math.radians(ip.yaw_deg)
                + math.radians(ip.sigma_yaw_deg) * rng.standard_normal(fc.max_particles),
            ]
        )
    weights = np.full(particles.shape[0], 1.0 / particles.shape[0])
    w_slow = 0.0
    w_fast = 0.0
    # the particles stand for the pose at t_start; filter_odo is the odometry pose of the last filter update
    filter_odo = _interp_odometry(inputs.odom_t_ns, inputs.odom_pose, np.array([t_start]))[0]
    first_update = True  # the first readings update the filter whatever the motion (AMCL)
    used_hi = {laser: 0 for laser in models}  # per sensor type: readings before this index were used
    labels = np.zeros(fc.max_particles, dtype=np.int64)
    _warm_up(models, bins, order, labels)
    est = _estimate(particles, weights, bins, labels, oc)
    est_odo = filter_odo.copy()
    mode = MODE_GLOBAL
    n_filter = 0
    n_resample = 0
    n_random_total = 0
    count_sum = 0
    count_min = particles.shape[0]
    count_max = particles.shape[0]

    for k in range(n_upd):
        t0 = time.thread_time() if record_timing else 0.0
        t = int(upd_t[k])
        odo = odo_upd[k]
        hi_all = int(np.searchsorted(t_read, t, side="right"))
        rot1, trans, rot2, r1n, r2n = odometry_deltas(filter_odo, odo)
        turned = abs(wrap_angle(float(odo[2] - filter_odo[2])))
        moved = trans >= fc.update_min_d_m or turned >= cfg.update_min_a_rad
        selected: dict[bool, np.ndarray] = {}
        for laser, idx in idx_of_type.items():
            hi = int(np.searchsorted(idx, hi_all, side="left"))  # readings of this type with index < hi_all
            rc = cfg.laser if laser else cfg.sonar
            sel = _window(used_hi[laser], hi, rc.window_readings, rc.max_beams)
            if sel.size:
                selected[laser] = idx[sel]
        if moved or (first_update and selected):
            # 2. motion
            noise = rng.standard_normal((particles.shape[0], 3))
            sample_motion_odometry(
                particles, rot1, trans, rot2, r1n, r2n, mc.alpha1, mc.alpha2, mc.alpha3, mc.alpha4, noise
            )
            filter_odo = odo.copy()
            n_filter += 1
            mode = MODE_NO_DATA
            if selected:
                # 3. measurement
                first_update = False
                mode = MODE_GLOBAL
                loglik = np.zeros(particles.shape[0])
                part = np.empty(particles.shape[0])
                for laser, ridx in selected.items():
                    beams = np.ascontiguousarray(_relative(odo, sensor_odom[ridx]))
                    models[laser].loglik(
                        particles,
                        beams,
                        np.ascontiguousarray(inputs.reading_range_m[ridx]),
                        np.ascontiguousarray(inputs.reading_range_max_m[ridx]),
                        np.ascontiguousarray(inputs.reading_half_angle_rad[ridx]),
                        part,
                    )
                    loglik += part
                for laser in models:
                    used_hi[laser] = int(np.searchsorted(idx_of_type[laser], hi_all, side="left"))
                top = float(np.max(loglik))
                lik = np.exp(loglik - top)
                total = float(np.dot(weights, lik))
                if total > 0.0 and math.isfinite(total):
                    weights = weights * lik / total
                    w_avg = total * math.exp(top)  # sum_i w_i p_i: the average likelihood (Table 8.3)
                    if math.isfinite(w_avg):
                        w_slow = (
                            w_avg if w_slow == 0.0 else w_slow + fc.recovery_alpha_slow * (w_avg - w_slow)
                        )
                        w_fast = (
                            w_avg if w_fast == 0.0 else w_fast + fc.recovery_alpha_fast * (w_avg - w_fast)
                        )
                else:
                    weights = np.full(particles.shape[0], 1.0 / particles.shape[0])
                # 4. resampling
                ess = 1.0 / float(np.dot(weights, weights))
                if n_filter % fc.resample_interval == 0 and (
                    fc.resample_ess_fraction <= 0.0
                    or ess < fc.resample_ess_fraction * particles.shape[0]
                    or _random_probability(w_slow, w_fast, fc) >= RECOVERY_RESAMPLE_PROBABILITY
                ):
                    particles, n_rand, reset = _resample(
                        particles, weights, w_slow, w_fast, fc, rng, free, order, bins
                    )
                    weights = np.full(particles.shape[0], 1.0 / particles.shape[0])
                    n_resample += 1
                    n_random_total += n_rand
                    if reset and fc.recovery_reset_averages:
                        w_slow = w_fast = 0.0  # AMCL: reset, so recovery does not spiral into randomness
            particles[:, 2] = (particles[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
            # 5. the estimate
            est = _estimate(particles, weights, bins, labels, oc)
            est_odo = odo.copy()
            if est.confident and mode == MODE_GLOBAL:
                mode = MODE_TRACKING
            n_p = particles.shape[0]
            count_sum += n_p
            count_min = min(count_min, n_p)
            count_max = max(count_max, n_p)
        # output: the last estimate carried forward with the odometry since it was made
        delta = _relative(est_odo, odo)
        out_pose = _compose(est.pose, delta)
        out_hyps = _compose(est.hyps, delta[None, :]) if est.hyps.size else est.hyps
        hyp_w = est.hyp_w
        level = 0 if est.confident and mode != MODE_NO_DATA else 1
        est_cov = est.cov
        pose[k] = out_pose
        pose[k, 2] = wrap_angle(float(pose[k, 2]))
        pose_cov[k] = est_cov
        hyp_pose_list.append(np.asarray(out_hyps, dtype=np.float64).reshape(-1, 3))
        hyp_prob_list.append(np.asarray(hyp_w, dtype=np.float64))
        hyp_offsets[k + 1] = hyp_offsets[k] + hyp_w.size
        diag_n[k] = hyp_w.size
        diag_maxp[k] = float(hyp_w[0]) if hyp_w.size else 0.0
        diag_level[k] = level
        diag_mode.append(mode)
        if record_timing:
            diag_cpu[k] = (time.thread_time() - t0) * 1e3
        if progress is not None:
            progress(k + 1, n_upd)

    meta = {
        "method": METHOD,
        "mcl_filter_updates": str(n_filter),
        "mcl_resamplings": str(n_resample),
        "mcl_random_particles": str(n_random_total),
        "mcl_particles": json.dumps(
            {"mean": round(count_sum / n_filter, 1) if n_filter else None, "min": count_min, "max": count_max}
        ),
    }
    return LocalizationRecord(
        source_log=inputs.source_log,
        source_metadata=dict(inputs.source_metadata),
        config_yaml=cfg.to_yaml(),
        grid=grid,
        pose_t_ns=upd_t.copy(),
        pose=pose,
        pose_cov=pose_cov,
        hyp_offsets=hyp_offsets,
        hyp_pose=np.concatenate(hyp_pose_list) if hyp_pose_list else np.zeros((0, 3)),
        hyp_prob=np.concatenate(hyp_prob_list) if hyp_prob_list else np.zeros(0),
        diag_n_hypotheses=diag_n,
        diag_max_probability=diag_maxp,
        diag_cpu_ms=diag_cpu,
        diag_level=diag_level,
        diag_mode=diag_mode,
        belief_t_ns=np.zeros(0, dtype=np.int64),
        belief=[],
        belief_resolution_m=grid.resolution_m,
        belief_origin=(grid.origin_x_m, grid.origin_y_m),
        baseline_odom_t_ns=np.zeros(0, dtype=np.int64),
        baseline_odom_pose=np.zeros((0, 3)),
        baseline_compass_pose=np.zeros((0, 3)),
        local_grid_t_ns=np.zeros(0, dtype=np.int64),
        local_grids=[],
        local_grid_resolution_m=grid.resolution_m,
        polar_t_ns=np.zeros(0, dtype=np.int64),
        polar_histograms=np.zeros((0, 360), dtype=np.float32),
        metadata=meta,
    )
