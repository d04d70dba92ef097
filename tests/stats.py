"""Tolerances of the statistical tests: standard errors of sample statistics under a correct
implementation, so that every bound is a stated number of them.

The tests draw with fixed seeds and are deterministic; a bound of ``Z`` = 5 standard errors is
the chance 2 Φ(-5) = 5.7e-7 that a correct implementation fails with a seed picked at random
(normal approximation of the statistic, good for the thousands of samples used here). A test
that checks k statistics fails with a random seed with probability < k · 5.7e-7.

Gaussian samples of a stationary AR(1) process with lag-1 correlation ρ (ρ = 0: independent):

- sample mean: SE = σ sqrt((1 + ρ) / (n (1 - ρ)));
- sample standard deviation, relative: SE = sqrt((1 + ρ²) / (2 n (1 - ρ²)));
- sample autocorrelation at lag k (Bartlett):
  SE² = ((1 + ρ²)(1 - ρ^2k) / (1 - ρ²) - 2 k ρ^2k) / n, 1 / n for white noise;
- a binomial proportion of n trials with probability p: SE = sqrt(p (1 - p) / n).
"""

from __future__ import annotations

import math

#: standard errors per bound: two-sided normal tail 2 Φ(-5) = 5.7e-7
Z = 5.0


def mean_se(sigma: float, n: int, rho: float = 0.0) -> float:
    """Standard error of the mean of n samples with standard deviation σ."""
    return sigma * math.sqrt((1 + rho) / (n * (1 - rho)))


def std_rel_se(n: int, rho: float = 0.0) -> float:
    """Relative standard error of the sample standard deviation of n Gaussian samples."""
    return math.sqrt((1 + rho * rho) / (2 * n * (1 - rho * rho)))


def acf_se(n: int, rho: float = 0.0, lag: int = 1) -> float:
    """Standard error of the sample autocorrelation at ``lag`` of n AR(1) samples (Bartlett)."""
    r2k = rho ** (2 * lag)
    return math.sqrt(((1 + rho * rho) * (1 - r2k) / (1 - rho * rho) - 2 * lag * r2k) / n)


def binomial_se(p: float, n: int) -> float:
    """Standard error of the proportion of successes in n trials of probability p."""
    return math.sqrt(p * (1 - p) / n)
