"""Table 9.1 with the book's cell counts (slow: 350 cells and a tip sweep)."""

import pytest

from cellpuncture.biopsy.campaign import reproduce_table_9_1

pytestmark = pytest.mark.slow


def test_table_9_1_rates_and_tip_sweep():
    res = reproduce_table_9_1()
    for r in res["rows"]:
        # the injector model is fitted to the book's rates: with n = 50-125 cells the sampled rate
        # must fall within binomial noise (3 standard deviations) of it
        sd = (r["book_rate"] * (1 - r["book_rate"]) / r["cells"]) ** 0.5
        assert abs(r["rate"] - r["book_rate"]) < 3 * sd, r
        assert r["align_error_x_um_p95"] < 0.05 and r["align_error_y_um_p95"] < 0.05
    for org in ("mitochondria", "nucleus"):
        s = [x for x in res["tip_sweep"] if x["organelle"] == org]
        assert s[0]["extraction_rate"] < s[-1]["extraction_rate"]
        assert s[0]["survival_rate"] > s[-1]["survival_rate"]
