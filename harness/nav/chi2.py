"""Chi-square quantiles for the filter's gates, from scipy.special.

What ``scipy.stats.chi2.ppf`` / ``isf`` compute for 0 < p < 1 (scipy's chi2_gen: ``_ppf``
is 2 gammaincinv(k/2, p), ``_isf`` is chdtri(k, q), times scale 1 plus loc 0), with the
same values bit for bit (tests/nav/test_chi2.py), without importing scipy.stats: that
import (~0.35 s, its whole distribution zoo) was on the live stream's path to its first
position with a filter scheme (docs/telemetry.md, "Limits"); scipy.special is ~0.03 s.
"""
from __future__ import annotations

from scipy import special


def chi2_ppf(p, dof):
    """The chi-square quantile: x with P(X <= x) = p for ``dof`` degrees of freedom."""
    return 2 * special.gammaincinv(dof / 2, p)


def chi2_isf(q, dof):
    """The upper quantile: x with P(X > x) = q for ``dof`` degrees of freedom."""
    return special.chdtri(dof, q)
