"""The heading filter (localize/heading_filter.py) against the closed forms of Gaussian products."""

from __future__ import annotations

import math

import numpy as np
import pytest

from histloc_cli.localize.heading_filter import HeadingFilter

DEG = math.pi / 180.0


def _filter(sigma_deg: float = 2.0) -> HeadingFilter:
    hf = HeadingFilter(half_deg=30.0, step_deg=0.1)
    hf.start(sigma_deg * DEG)
    return hf


def test_start_is_a_normalized_gaussian() -> None:
    hf = _filter(3.0)
    assert np.exp(hf.log_p).sum() == pytest.approx(1.0)
    mean, var = hf.estimate()
    assert mean == pytest.approx(0.0, abs=1e-12)
    assert math.sqrt(var) / DEG == pytest.approx(3.0, rel=0.01)


@pytest.mark.parametrize(("s0", "sp"), [(1.0, 1.0), (2.0, 0.5), (1.5, 3.0)])
def test_predict_adds_the_variances(s0: float, sp: float) -> None:
    hf = _filter(s0)
    hf.predict(sp * DEG)
    _, var = hf.estimate()
    assert math.sqrt(var) / DEG == pytest.approx(math.hypot(s0, sp), rel=0.02)


def test_predict_below_a_quarter_bin_changes_nothing() -> None:
    hf = _filter(2.0)
    before = hf.log_p.copy()
    hf.predict(0.02 * DEG)
    np.testing.assert_array_equal(hf.log_p, before)


@pytest.mark.parametrize(("s0", "sm", "c"), [(2.0, 2.0, 3.0), (4.0, 1.0, -5.0), (1.0, 3.0, 6.0)])
def test_one_reading_gives_the_gaussian_product(s0: float, sm: float, c: float) -> None:
    hf = _filter(s0)
    hf.add_headings(np.array([c * DEG]), np.ones(1), sm * DEG, floor=1e-12)
    mean, var = hf.estimate()
    assert mean / DEG == pytest.approx(c * s0**2 / (s0**2 + sm**2), abs=0.02)
    assert var / DEG**2 == pytest.approx(s0**2 * sm**2 / (s0**2 + sm**2), rel=0.02)


def test_the_floor_bounds_an_outlier() -> None:
    """A reading far off the belief moves it a lot without the floor and hardly with it."""
    moved = []
    for floor in (1e-12, 0.1):
        hf = _filter(2.0)
        hf.add_headings(np.array([12.0 * DEG]), np.ones(1), 2.0 * DEG, floor=floor)
        moved.append(hf.estimate()[0] / DEG)
    assert moved[0] > 5.0
    assert abs(moved[1]) < 0.5


def test_candidates_are_weighed_by_the_belief_and_their_strength() -> None:
    """Two candidate headings: the belief picks the one near it; equal distance, the stronger one."""
    hf = _filter(2.0)
    hf.add_headings(np.array([-8.0, 2.0]) * DEG, np.array([1.0, 1.0]), 1.5 * DEG, floor=0.01)
    assert hf.estimate()[0] / DEG == pytest.approx(2.0 * 4 / (4 + 1.5**2), abs=0.1)
    hf = _filter(3.0)
    hf.add_headings(np.array([-3.0, 3.0]) * DEG, np.array([0.3, 1.0]), 1.0 * DEG, floor=1e-6)
    # each component's posterior mean is +-3 * 9 / 10; their masses are as the strengths (same distance)
    assert hf.estimate()[0] / DEG == pytest.approx(2.7 * (1.0 - 0.3) / 1.3, abs=0.05)


def test_log_likelihood_measurement() -> None:
    hf = _filter(2.0)
    s_l = 1.0
    hf.add_log_likelihood(-0.5 * ((hf.offsets - 4.0 * DEG) / (s_l * DEG)) ** 2 - 1234.0)  # offset irrelevant
    mean, _ = hf.estimate()
    assert mean / DEG == pytest.approx(4.0 * 4 / (4 + s_l**2), abs=0.02)


def test_recentre_moves_the_belief_onto_the_estimate() -> None:
    hf = _filter(2.0)
    hf.add_headings(np.array([3.0 * DEG]), np.ones(1), 2.0 * DEG, floor=1e-12)
    mean, var = hf.estimate()
    hf.recentre(mean)
    mean2, var2 = hf.estimate()
    assert mean2 == pytest.approx(0.0, abs=0.02 * DEG)
    assert var2 == pytest.approx(var, rel=0.02)
    assert np.exp(hf.log_p).sum() == pytest.approx(1.0)


def test_a_belief_pushed_off_the_grid_stays_finite() -> None:
    hf = _filter(1.0)
    hf.recentre(40.0 * DEG)  # further than the grid reaches
    assert np.all(np.isfinite(hf.log_p))
    assert np.exp(hf.log_p).sum() == pytest.approx(1.0)
