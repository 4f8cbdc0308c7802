"""The gates' chi-square quantiles (harness/nav/chi2.py) equal scipy.stats.chi2's bit for bit
(the gates and the rest detector's threshold may not move by a ulp: the filter runs are
compared bit for bit with reference outputs)."""
import numpy as np
import pytest
from scipy.stats import chi2

from harness.nav.chi2 import chi2_isf, chi2_ppf

PROBS = np.concatenate([[1e-12, 1e-6, 1e-3, 0.01, 0.05, 0.5, 0.9, 0.95, 0.99, 0.997, 0.9973,
                         0.999, 0.9999, 1 - 1e-9], np.linspace(0.001, 0.999, 97)])


@pytest.mark.parametrize("dof", [1, 2, 3, 4, 6, 7, 12, 60, 594, 5994])
def test_quantiles_equal_scipy_stats(dof):
    for p in PROBS:
        assert chi2_ppf(p, dof) == chi2.ppf(p, dof), (p, dof)
        assert chi2_isf(p, dof) == chi2.isf(p, dof), (p, dof)


def test_quantiles_are_the_distribution_inverse():
    # an outside check of the formula: the 1-dof 95 % point is 1.959964^2 (the normal's
    # two-sided 95 % point squared), the 3-dof 99 % point is 11.3449 (tables)
    assert chi2_ppf(0.95, 1) == pytest.approx(1.959963984540054 ** 2, rel=1e-12)
    assert chi2_ppf(0.99, 3) == pytest.approx(11.344866730144373, rel=1e-12)
    assert chi2_isf(0.01, 3) == pytest.approx(11.344866730144373, rel=1e-12)
