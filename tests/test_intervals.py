"""The interval statistics (moca_jax.intervals): Student's t against printed tables, the
interval over seeds, Welch's over two rows' seeds, Agresti-Caffo and the paired Agresti-Min over
episodes."""

from __future__ import annotations

import math

import pytest

from moca_jax.intervals import (difference_interval, mean_interval, paired_proportion_difference_interval,
                                proportion_difference_interval, student_t_cdf, student_t_ppf)


@pytest.mark.parametrize("df, expected", [(1, 12.706205), (2, 4.302653), (4, 2.776445),
                                          (10, 2.228139), (30, 2.042272)])
def test_t_quantile_matches_tables(df, expected):
    assert student_t_ppf(0.975, df) == pytest.approx(expected, abs=1e-5)


def test_t_quantile_symmetric_and_cdf_inverse():
    assert student_t_ppf(0.025, 3) == pytest.approx(-student_t_ppf(0.975, 3))
    assert student_t_cdf(student_t_ppf(0.9, 7), 7) == pytest.approx(0.9, abs=1e-9)
    with pytest.raises(ValueError):
        student_t_ppf(1.0, 3)


def test_mean_interval():
    mean, ci = mean_interval([10.0, 20.0, 30.0])
    assert mean == 20.0
    assert ci == pytest.approx(4.302653 * 10.0 / math.sqrt(3), rel=1e-6)
    assert mean_interval([7.5]) == (7.5, None)  # one seed: just the value
    assert mean_interval([3.0, 3.0])[1] == 0.0


def test_difference_intervals():
    # Welch: both variances 100/3 per mean, so df = 4 and the half-width is t(0.975, 4) sqrt(200/3).
    diff, half = difference_interval([10.0, 20.0, 30.0], [0.0, 10.0, 20.0])
    assert diff == 10.0 and half == pytest.approx(2.776445 * math.sqrt(200 / 3), rel=1e-5)
    assert difference_interval([7.5], [2.5, 3.5]) == (4.5, None)
    # Agresti-Caffo: 30/100 against 10/100 -> 31/102 and 11/102.
    diff, half = proportion_difference_interval(30, 100, 10, 100)
    assert diff == pytest.approx(0.2) and half == pytest.approx(0.10766, abs=1e-4)
    assert proportion_difference_interval(0, 120, 0, 120)[1] > 0  # sound at 0 %
    with pytest.raises(ValueError):
        proportion_difference_interval(5, 4, 0, 10)
    # Agresti-Min on 100 pairs, 12 won by the first side only and 2 by the second:
    # p10 = 12.5/102, p01 = 2.5/102, half = 1.96 sqrt((p10 + p01 - (p10 - p01)^2) / 102).
    diff, half = paired_proportion_difference_interval(12, 2, 100)
    p10, p01 = 12.5 / 102, 2.5 / 102
    assert diff == pytest.approx(0.10)
    assert half == pytest.approx(1.959964 * math.sqrt((p10 + p01 - (p10 - p01) ** 2) / 102), rel=1e-6)
    assert half < proportion_difference_interval(30, 100, 20, 100)[1]  # the same rates unpaired
    assert paired_proportion_difference_interval(0, 0, 120)[1] > 0  # sound with no discordant episode
    with pytest.raises(ValueError):
        paired_proportion_difference_interval(60, 61, 120)
