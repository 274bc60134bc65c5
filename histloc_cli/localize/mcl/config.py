"""Settings of the Monte Carlo localization baseline (``histloc localize --method mcl``).

Every parameter mirrors one of ROS navigation's AMCL (``amcl`` node, ROS 1 Noetic / nav2 ``amcl``); the
comment beside each field gives its unit and AMCL's default. Where histloc differs from AMCL the comment
says why. Loaded from YAML with :func:`load_mcl_config` (unknown keys are errors naming file, line and
field); :meth:`MclConfig.to_yaml` writes all defaults filled in, which ``localize`` stores in its log.

Sources: Thrun, Burgard & Fox, *Probabilistic Robotics* (2005): ch. 5.4 (odometry motion model, Table
5.6), ch. 6.3 (beam model, Table 6.1), ch. 6.4 (likelihood field, Table 6.3), ch. 4.3 / Table 4.4
(low-variance resampling), ch. 8.3.5 / Table 8.3 (augmented MCL); Fox, "Adapting the sample size in
particle filters through KLD-sampling", IJRR 22(12), 2003 (Table 1, eq. 13).
"""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from histloc_cli.errors import ConfigError
from histloc_cli.localize.config import LocalizerConfig, SensorConfig, TopicsConfig
from histloc_cli.yamlio import dump_yaml, load_yaml_model, parse_yaml_model

PosFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
Prob = Annotated[float, Field(ge=0, le=1)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_enum_values=False)


class SensorModel(StrEnum):
    """Measurement model p(z | x, m)."""

    likelihood_field = "likelihood_field"  # Probabilistic Robotics Table 6.3 (AMCL ``likelihood_field``)
    beam = "beam"  # Table 6.1: expected range by ray casting (AMCL ``beam``)


class Combination(StrEnum):
    """How the per-beam probabilities p_k of one scan become the particle's likelihood."""

    # AMCL's heuristic (amcl_laser.cpp): p = 1 + sum_k p_k^3; flattens the weights so that one scan does not
    # collapse the cloud when beams are correlated
    amcl = "amcl"
    product = "product"  # the textbook product prod_k p_k (Table 6.1 / 6.3), computed in the log domain


class RangeModelConfig(_Model):
    """One range sensor's measurement model (``laser:`` or ``sonar:``)."""

    model: SensorModel = SensorModel.likelihood_field  # AMCL laser_model_type: likelihood_field
    combination: Combination = Combination.amcl  # AMCL: the cubed sum (not a parameter there)
    max_beams: Annotated[int, Field(ge=1, le=4096)] = 30  # beams used per update; AMCL laser_max_beams: 30
    z_hit: Prob = 0.95  # weight of the hit term; AMCL laser_z_hit: 0.95
    z_short: Prob = 0.1  # beam model only: unexpected obstacles; AMCL laser_z_short: 0.1
    z_max: Prob = 0.05  # beam model only: max-range readings; AMCL laser_z_max: 0.05
    z_rand: Prob = 0.05  # random readings (uniform over [0, range_max]); AMCL laser_z_rand: 0.05
    sigma_hit_m: PosFloat = 0.2  # std of the hit term [m]; AMCL laser_sigma_hit: 0.2
    lambda_short: PosFloat = 0.1  # beam model: rate of the short term [1/m]; AMCL laser_lambda_short: 0.1
    # likelihood field: distances are capped here [m]; AMCL laser_likelihood_max_dist: 2.0
    likelihood_max_dist_m: PosFloat = 2.0
    # beam model: rays cast across the cone per beam, the nearest hit is the expected range (sonar's first
    # echo inside the cone); AMCL casts 1 (a laser beam has no cone)
    cone_rays: Annotated[int, Field(ge=1, le=32)] = 1
    # readings considered per update: those since the previous filter update, at most this many of the
    # newest, subsampled evenly to max_beams (AMCL uses the newest scan)
    window_readings: Annotated[int, Field(ge=1, le=100000)] = 1080


def _sonar_default() -> RangeModelConfig:
    # Sonar (Pioneer ring, 16 transducers, 30 deg cones), measured with bench/sweep_methods.py on the real
    # simulator (global start, seeds 1-4): the likelihood field at the axis end point (AMCL's laser default)
    # converged on smoke (4/4) but on paper_office in 0/4, cubed sum or product; the beam model with 5 rays
    # across the cone (first echo = nearest) and the product converged in 4/4 on paper_office and smoke
    # within 0.2 m of travel, position RMSE after convergence 0.07 m; 3 rays: smoke 4/4, kidnapping slower.
    # All readings of a ring cycle are used (max_beams 24 >= 16 per update).
    return RangeModelConfig(
        model=SensorModel.beam,
        combination=Combination.product,
        max_beams=24,
        z_hit=0.8,
        z_rand=0.2,
        sigma_hit_m=0.3,
        cone_rays=5,
        window_readings=24,
    )


class MotionConfig(_Model):
    """Odometry motion model for differential drive (Table 5.6; AMCL odom_model_type: diff)."""

    alpha1: NonNegFloat = 0.2  # rotation noise from rotation [rad^2/rad^2]; AMCL odom_alpha1: 0.2
    alpha2: NonNegFloat = 0.2  # rotation noise from translation [rad^2/m^2]; AMCL odom_alpha2: 0.2
    alpha3: NonNegFloat = 0.2  # translation noise from translation [m^2/m^2]; AMCL odom_alpha3: 0.2
    alpha4: NonNegFloat = 0.2  # translation noise from rotation [m^2/rad^2]; AMCL odom_alpha4: 0.2


class FilterConfig(_Model):
    """Particle count, resampling and recovery."""

    min_particles: Annotated[int, Field(ge=1, le=1_000_000)] = 500  # AMCL min_particles: 100 (nav2 500)
    max_particles: Annotated[int, Field(ge=1, le=1_000_000)] = 5000  # AMCL max_particles: 5000
    kld_err: Annotated[float, Field(gt=0, lt=1)] = 0.01  # epsilon of Fox 2003 eq. 13; AMCL kld_err: 0.01
    # z_{1-delta} of eq. 13, used as the quantile itself as AMCL does (0.99 -> delta ~ 0.16); AMCL kld_z: 0.99
    kld_z: PosFloat = 0.99
    # KLD histogram bins (and the clusters of the estimate); AMCL: 0.5 m, 0.5 m, 10 deg (pf_kdtree.c)
    bin_size_m: PosFloat = 0.5
    bin_size_deg: PosFloat = 10.0
    update_min_d_m: NonNegFloat = 0.2  # filter update after this translation [m]; AMCL update_min_d: 0.2
    update_min_a_deg: NonNegFloat = 30.0  # ... or this rotation [deg]; AMCL update_min_a: pi/6
    resample_interval: Annotated[int, Field(ge=1)] = 1  # filter updates between resamplings; AMCL: 1
    # Resample only when the effective sample size 1 / sum w^2 falls below this fraction of the particle
    # count (Probabilistic Robotics 4.3.4, "selective resampling"), or when augmented MCL asks for >= 5 %
    # random particles (filter.RECOVERY_RESAMPLE_PROBABILITY); AMCL resamples every interval (0 = AMCL)
    resample_ess_fraction: Prob = 0.5
    # Augmented MCL (Table 8.3): random particles with probability max(0, 1 - w_fast / w_slow).
    # AMCL recovery_alpha_slow / _fast: 0.0 / 0.0 (off); the ROS wiki suggests 0.001 / 0.1, used here
    recovery_alpha_slow: Prob = 0.001
    recovery_alpha_fast: Prob = 0.1
    # after a resampling that drew random particles, restart w_slow and w_fast (AMCL pf.c: "to avoid spiraling
    # off into complete randomness"; Table 8.3 does not); measured in bench/sweep_methods.py
    # kidnapping seeds 1-4 with the sonar defaults: reset 2/4 recovered (125 s confidently wrong on average),
    # no reset 4/4 (12 s)
    recovery_reset_averages: bool = False


class OutputConfig(_Model):
    """What ``/localization/*`` and ``/diagnostics`` carry."""

    # one output pose per this period of log time [s]; between filter updates the last estimate is carried
    # forward with the odometry (as AMCL's map -> odom transform does)
    update_period_s: PosFloat = 0.2
    max_hypotheses: Annotated[int, Field(ge=1, le=10000)] = 20  # cluster means published, heaviest first
    # level OK (0) only when the whole cloud's largest position std is below this [m] ...
    confident_sigma_m: PosFloat = 0.5
    # ... and the heaviest cluster holds at least this share of the weight; else WARN (1)
    confident_cluster_weight: Prob = 0.9


class InitialPose(_Model):
    """A known start (AMCL initial_pose_x/y/a, initial_cov_xx/yy/aa); without one the start is global."""

    x_m: float  # frame map; AMCL initial_pose_x: 0.0
    y_m: float  # AMCL initial_pose_y: 0.0
    yaw_deg: float  # AMCL initial_pose_a: 0.0
    sigma_xy_m: NonNegFloat = 0.5  # AMCL initial_cov_xx = initial_cov_yy: 0.25 m^2
    sigma_yaw_deg: NonNegFloat = 15.0  # AMCL initial_cov_aa: (pi/12)^2 rad^2


class MclConfig(_Model):
    """All settings of ``histloc localize --method mcl`` (YAML; unknown keys are errors)."""

    topics: TopicsConfig = Field(default_factory=TopicsConfig)
    sensor: SensorConfig = Field(default_factory=SensorConfig)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    filter: FilterConfig = Field(default_factory=FilterConfig)
    laser: RangeModelConfig = Field(default_factory=RangeModelConfig)
    sonar: RangeModelConfig = Field(default_factory=_sonar_default)
    output: OutputConfig = Field(default_factory=OutputConfig)
    # None (default): global localization, max_particles uniform over the free cells with uniform headings
    # (AMCL's global_localization service); never taken from the ground truth
    initial_pose: InitialPose | None = None
    seed: Annotated[int, Field(ge=0)] = 0  # numpy PCG64 seed of every draw: same log + seed = same output

    @model_validator(mode="after")
    def _check(self) -> MclConfig:
        if self.filter.min_particles > self.filter.max_particles:
            raise ValueError(
                f"filter.min_particles ({self.filter.min_particles}) must be <= "
                f"filter.max_particles ({self.filter.max_particles})"
            )
        return self

    @property
    def update_min_a_rad(self) -> float:
        return math.radians(self.filter.update_min_a_deg)

    def input_config(self) -> LocalizerConfig:
        """The histogram localizer's settings that :func:`histloc_cli.localize.inputs.read_inputs` reads
        (topic names and sensor geometry), so both methods see the same readings."""
        return LocalizerConfig(topics=self.topics, sensor=self.sensor)

    def to_yaml(self) -> str:
        """The configuration as YAML (all defaults filled in); :func:`parse_mcl_config` reads it."""
        return dump_yaml({"method": "mcl", **self.model_dump(mode="json")})


class _MclFile(MclConfig):
    """The YAML file: the settings plus an optional ``method: mcl`` tag (what :meth:`to_yaml` writes)."""

    method: str = "mcl"

    @model_validator(mode="after")
    def _method(self) -> _MclFile:
        if self.method != "mcl":
            raise ValueError(f"method must be 'mcl' in an MCL config, got {self.method!r}")
        return self


def _strip(model: _MclFile) -> MclConfig:
    return MclConfig(**{k: getattr(model, k) for k in MclConfig.model_fields})


def load_mcl_config(path: str | Path) -> MclConfig:
    """Read and validate an MCL YAML file (raises :class:`ConfigError` naming file, line, field)."""
    model, _text = load_yaml_model(path, _MclFile, error_cls=ConfigError, what="MCL config")
    return _strip(model)


def parse_mcl_config(text: str, *, file: str = "<mcl config>") -> MclConfig:
    """Validate MCL YAML ``text``."""
    return _strip(parse_yaml_model(text, _MclFile, file=file, error_cls=ConfigError))
