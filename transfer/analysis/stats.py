"""How sure a transfer result is: ratios to the ground truth over seeds, with bootstrap intervals.

For seeds i = 1..n with true return m_i of the method and g_i of SAC on the true reward (the same
seed, the same destination), the headline is the ratio of means, as in the paper's Table 2,

    R = mean_i m_i / mean_i g_i,

its 95% interval is a paired percentile bootstrap over seeds (``scipy.stats.bootstrap``: seeds
are resampled with their own ground truth), and the worst seed is min_i m_i / g_i. With fewer
than three seeds no interval is given: a bootstrap over two values says nothing. Where every
seed has the same ratio r, every paired resample has it too: the interval is [r, r].

A destination whose returns are negative (the maze) declares a floor f, the mean return of
random actions (``envs.score_floor``): every ratio is then taken of returns above it,
(m - f) / (g - f), so 0 is a random policy, 1 is SAC on the true reward, and higher is better
whatever the sign of the returns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 10_000
MIN_SEEDS_FOR_INTERVAL = 3


@dataclass(frozen=True)
class RatioSummary:
    """A method's true returns against the ground truth's, seed by seed."""

    seeds: list[int]
    method: list[float]
    """true return of the method, per seed"""
    ground_truth: list[float]
    """true return of SAC on the true reward, per seed"""
    per_seed: list[float]
    """(m_i - floor) / (g_i - floor)"""
    method_mean: float
    method_std: float
    """population std over seeds (ddof 0), as the paper's tables"""
    ground_truth_mean: float
    ground_truth_std: float
    ratio: float
    """mean m / mean g (the paper's ratio)"""
    interval: tuple[float, float] | None
    """95% paired percentile bootstrap interval of ``ratio`` (None: under three seeds)"""
    worst_seed: int
    worst: float
    """min_i m_i / g_i"""
    floor: float = 0.0
    """the return that scores 0: a random policy's where the destination declares one, else 0
    (the paper's plain ratio); every ratio above is of returns minus it"""

    def to_json(self) -> dict[str, Any]:
        document = asdict(self)
        document["interval"] = list(self.interval) if self.interval else None
        return document

    def interval_text(self) -> str:
        if self.interval is None:
            return f"no interval ({len(self.seeds)} seeds)"
        return f"95% CI [{self.interval[0]:.2f}, {self.interval[1]:.2f}]"


def _ratio_of_means(method: np.ndarray, truth: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(method, axis=axis) / np.mean(truth, axis=axis)


def _percentile_interval(data: tuple[np.ndarray, ...], statistic, seed: int) -> tuple[float, float]:
    """The 95% percentile bootstrap interval of ``statistic`` over seeds (paired resampling:
    every array in ``data`` is resampled at the same seeds)."""
    result = stats.bootstrap(
        data,
        statistic,
        paired=True,
        vectorized=True,
        confidence_level=CONFIDENCE,
        n_resamples=RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    low, high = result.confidence_interval
    return float(low), float(high)


def ratio_summary(
    seeds: Sequence[int],
    method: Sequence[float],
    ground_truth: Sequence[float],
    seed: int = 0,
    floor: float = 0.0,
) -> RatioSummary:
    """Summarize paired per-seed returns, as ratios of returns above ``floor``; ``seed`` fixes
    the bootstrap's resampling."""
    raw_m, raw_g = np.asarray(method, dtype=float), np.asarray(ground_truth, dtype=float)
    if not (len(seeds) == len(raw_m) == len(raw_g)) or len(raw_m) == 0:
        raise ValueError("need one method and one ground-truth return per seed")
    m, g = raw_m - floor, raw_g - floor
    per_seed = m / g
    interval = None
    if len(m) >= MIN_SEEDS_FOR_INTERVAL:
        if np.allclose(per_seed, per_seed[0]):  # every paired resample has this very ratio
            interval = (float(per_seed[0]), float(per_seed[0]))
        else:
            interval = _percentile_interval((m, g), _ratio_of_means, seed)
    worst = int(np.argmin(per_seed))
    return RatioSummary(
        seeds=[int(s) for s in seeds],
        method=raw_m.tolist(),
        ground_truth=raw_g.tolist(),
        per_seed=per_seed.tolist(),
        method_mean=float(raw_m.mean()),
        method_std=float(raw_m.std()),
        ground_truth_mean=float(raw_g.mean()),
        ground_truth_std=float(raw_g.std()),
        ratio=float(_ratio_of_means(m, g)) if g.mean() != 0 else math.nan,
        interval=interval,
        worst_seed=int(seeds[worst]),
        worst=float(per_seed[worst]),
        floor=float(floor),
    )


@dataclass(frozen=True)
class PairedRatios:
    """Two runs' per-seed ratios on the same seeds, d_i = r_i(other) - r_i(base): a cheap budget
    against an expensive one (does it predict it?), or a default against a change (what does
    the change do, seed by seed?)."""

    seeds: list[int]
    base: list[float]
    """per-seed ratio m_i / g_i of the base run (the cheap budget, the defaults)"""
    other: list[float]
    """per-seed ratio of the other run"""
    mean_difference: float
    """mean_i d_i"""
    interval: tuple[float, float] | None
    """95% percentile bootstrap interval of mean_i d_i over seeds (None: under three seeds)"""
    spearman: float | None
    """rank correlation over seeds of the two runs' ratios (None: under three seeds, or a
    constant side): does the base run find the other's weak seeds?"""


def paired_ratios(
    seeds: Sequence[int], base: Sequence[float], other: Sequence[float], seed: int = 0
) -> PairedRatios:
    """Compare two runs' per-seed ratios on the same seeds; ``seed`` fixes the bootstrap."""
    a, b = np.asarray(base, dtype=float), np.asarray(other, dtype=float)
    if not (len(seeds) == len(a) == len(b)) or len(a) == 0:
        raise ValueError("need one ratio per seed in each run")
    d = b - a
    interval = spearman = None
    if len(d) >= MIN_SEEDS_FOR_INTERVAL:
        interval = (float(d[0]), float(d[0]))  # every resample of one value is that value
        if not np.allclose(d, d[0]):
            interval = _percentile_interval((d,), np.mean, seed)
        if np.ptp(a) > 0 and np.ptp(b) > 0:
            spearman = float(stats.spearmanr(a, b).statistic)
    return PairedRatios(
        seeds=[int(s) for s in seeds],
        base=a.tolist(),
        other=b.tolist(),
        mean_difference=float(d.mean()),
        interval=interval,
        spearman=spearman,
    )
