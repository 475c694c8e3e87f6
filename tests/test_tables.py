"""Summary statistics helpers: the Wilson interval of a success rate against its closed forms."""

import numpy as np
import pytest

from perchbench.reports.tables import wilson_interval

Z2 = 1.96 ** 2


@pytest.mark.parametrize("n", [1, 50, 1000])
def test_wilson_interval_at_the_ends(n):
    """k = n: [n / (n + z^2), 1]; k = 0: [0, z^2 / (n + z^2)] (where the normal approximation is empty)."""
    assert wilson_interval(n, n) == pytest.approx((n / (n + Z2), 1.0), abs=1e-12)
    assert wilson_interval(0, n) == pytest.approx((0.0, Z2 / (n + Z2)), abs=1e-12)


def test_wilson_interval_closed_form_and_symmetry():
    lo, hi = wilson_interval(50, 100)
    assert (lo, hi) == pytest.approx((0.40383, 0.59617), abs=1e-5)
    lo3, hi3 = wilson_interval(3, 20)
    lo17, hi17 = wilson_interval(17, 20)
    assert (lo3, hi3) == pytest.approx((1 - hi17, 1 - lo17), abs=1e-12)
    assert np.isnan(wilson_interval(0, 0)[0])


def test_wilson_interval_covers_the_rate_about_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    p, n = 0.93, 200
    hits = 0
    for k in rng.binomial(n, p, size=4000):
        lo, hi = wilson_interval(int(k), n)
        hits += lo <= p <= hi
    assert 0.93 <= hits / 4000 <= 0.97
