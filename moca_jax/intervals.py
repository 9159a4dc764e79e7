"""Interval statistics in pure Python, shared by the sweeps and the paired comparison of two
evaluations (the project's ground floor: it imports nothing of the project).

- over seeds: the mean and the half-width of the two-sided Student-t interval (`mean_interval`;
  Student's t CDF through the regularised incomplete beta function, its quantile by bisection),
  and Welch's interval for the difference of two rows (`difference_interval`);
- over episodes: Agresti-Caffo for the difference of two independent success rates
  (`proportion_difference_interval`) and Agresti-Min for two rates measured on the same episodes
  (`paired_proportion_difference_interval`, used by `moca_jax.sweep.reports` and
  `moca_jax.evaluation.compare`)."""

from __future__ import annotations

import math
from statistics import NormalDist


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny, eps = 1e-300, 3e-16
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < eps:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                 + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(log_front) * _betacf(b, a, 1.0 - x) / b


def student_t_cdf(t: float, df: int) -> float:
    """P(T <= t) for Student's t with `df` degrees of freedom."""
    tail = 0.5 * _betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


def student_t_ppf(p: float, df: int) -> float:
    """The p-quantile of Student's t (bisection on the CDF; p in (0, 1))."""
    if not 0.0 < p < 1.0 or df < 1:
        raise ValueError(f"student_t_ppf needs 0 < p < 1 and df >= 1, got p={p}, df={df}")
    if p < 0.5:
        return -student_t_ppf(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while student_t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if student_t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def mean_interval(values: list[float], confidence: float = 0.95) -> tuple[float, float | None]:
    """(mean, half-width of the two-sided t-interval); half-width None for fewer than 2 values."""
    if not values:
        raise ValueError("mean_interval of no values")
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, None
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return mean, student_t_ppf(0.5 + confidence / 2.0, n - 1) * sd / math.sqrt(n)



def difference_interval(xs: list[float], ys: list[float],
                        confidence: float = 0.95) -> tuple[float, float | None]:
    """(mean(xs) - mean(ys), half-width of Welch's two-sided t-interval); half-width None unless
    both have 2 or more values."""
    if not xs or not ys:
        raise ValueError("difference_interval needs values on both sides")
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    if len(xs) < 2 or len(ys) < 2:
        return mx - my, None
    vx = sum((v - mx) ** 2 for v in xs) / (len(xs) - 1) / len(xs)
    vy = sum((v - my) ** 2 for v in ys) / (len(ys) - 1) / len(ys)
    if vx + vy == 0.0:
        return mx - my, 0.0
    df = (vx + vy) ** 2 / (vx ** 2 / (len(xs) - 1) + vy ** 2 / (len(ys) - 1))
    return mx - my, student_t_ppf(0.5 + confidence / 2.0, max(1, math.floor(df))) * math.sqrt(vx + vy)


def proportion_difference_interval(k1: int, n1: int, k2: int, n2: int,
                                   confidence: float = 0.95) -> tuple[float, float]:
    """(k1/n1 - k2/n2, half-width) of the Agresti-Caffo interval for a difference of two success
    rates (one success and one failure added to each side, so it stays sound at 0 % and 100 %).
    It counts only the episodes' sampling noise, not the training seed's."""
    if n1 <= 0 or n2 <= 0 or not (0 <= k1 <= n1 and 0 <= k2 <= n2):
        raise ValueError(f"proportion_difference_interval needs 0 <= k <= n, n > 0; got {k1}/{n1}, {k2}/{n2}")
    p1, p2 = (k1 + 1) / (n1 + 2), (k2 + 1) / (n2 + 2)
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    return k1 / n1 - k2 / n2, z * math.sqrt(p1 * (1 - p1) / (n1 + 2) + p2 * (1 - p2) / (n2 + 2))


def paired_proportion_difference_interval(only_first: int, only_second: int, n: int,
                                          confidence: float = 0.95) -> tuple[float, float]:
    """(difference of two success rates measured on the same n episodes, half-width) of the
    Agresti-Min interval: from the discordant episodes (`only_first` succeeded on the first side
    only, `only_second` on the second only), with half an episode added to each of the four cells
    so that it stays sound when no episode is discordant. Pairing removes the episodes' own
    difficulty from the noise, so it is narrower than the unpaired interval; it still counts only
    evaluation noise, not the training seed's."""
    if n <= 0 or only_first < 0 or only_second < 0 or only_first + only_second > n:
        raise ValueError(f"paired_proportion_difference_interval needs 0 <= discordant counts, their sum <= n, "
                         f"n > 0; got {only_first}, {only_second} of {n}")
    m = n + 2.0
    p10, p01 = (only_first + 0.5) / m, (only_second + 0.5) / m
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    return (only_first - only_second) / n, z * math.sqrt(max(p10 + p01 - (p10 - p01) ** 2, 0.0) / m)
