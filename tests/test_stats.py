"""Rates with their Wilson interval, and McNemar's exact test on paired outcomes, against closed forms."""

import numpy as np
import pytest
from scipy import stats

from cellpuncture.core.errors import ConfigError
from cellpuncture.core.stats import paired_rates, rate_ci

Z = stats.norm.ppf(0.975)


def _wilson(k, n, z=Z):
    centre = (k + z * z / 2) / (n + z * z)
    half = z / (n + z * z) * np.sqrt(k * (n - k) / n + z * z / 4)
    return [centre - half, centre + half]


@pytest.mark.parametrize("k,n", [(0, 10), (7, 20), (20, 20), (98, 100), (1, 1)])
def test_the_rates_interval_is_wilsons_closed_form(k, n):
    assert rate_ci(k, n) == pytest.approx(_wilson(k, n), abs=1e-12)
    if k == n:  # all successes: the interval still has width, its low end n / (n + z^2)
        assert rate_ci(k, n)[0] == pytest.approx(n / (n + Z * Z), abs=1e-12) and rate_ci(k, n)[1] == 1.0


def test_no_embryos_no_interval_and_bad_counts_are_refused():
    assert rate_ci(0, 0) is None
    for k, n in ((3, 2), (-1, 5), (1.5, 3)):
        with pytest.raises(ConfigError, match="valid: whole numbers, 0 <= k <= n"):
            rate_ci(k, n)
    with pytest.raises(ConfigError, match=r"confidence = 1\.0 is out of range"):
        rate_ci(1, 2, confidence=1.0)


def test_paired_outcomes_are_decided_by_the_discordant_pairs_alone():
    """10 embryos survive under a only: McNemar's exact p is 2 / 2**10; 30 concordant pairs change nothing;
    discordant pairs split 6 to 4 are not resolved (p = 0.754)."""
    a = [True] * 40
    b = [False] * 10 + [True] * 30
    r = paired_rates(a, b)
    assert r["only_a"] == 10 and r["only_b"] == 0 and r["p_value"] == pytest.approx(2 / 2 ** 10)
    assert r["verdict"] == "more" and r["rate_a"] == 1.0 and r["rate_b"] == 0.75 and r["n"] == 40
    assert paired_rates(b, a)["verdict"] == "less"
    split = paired_rates([True] * 6 + [False] * 4 + [None], [False] * 6 + [True] * 4 + [True])
    assert split["n"] == 10 and split["p_value"] == pytest.approx(2 * stats.binom.cdf(4, 10, 0.5))
    assert split["verdict"] == "not resolved"
    same = paired_rates([True, False], [True, False])
    assert same["p_value"] == 1.0 and same["verdict"] == "not resolved"
    with pytest.raises(ConfigError, match="paired outcomes: 2 against 1 embryos"):
        paired_rates([True, False], [True])
