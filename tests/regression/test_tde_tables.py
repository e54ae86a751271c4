"""Tables 5.1, 5.2, 6.2 and §6.4 (the TDE controllers) against the book's figures."""

import pytest

from cellpuncture.reproduce import red, tde_tables

pytestmark = pytest.mark.slow

LIGHT = "book-ch3-lightly-damped"


@pytest.fixture(scope="module")
def tables():
    return {t: tde_tables.reproduce(t, plants=(LIGHT,)) for t in tde_tables.SPECS}


def _check(tables, table, derivatives="red"):
    return next(c for c in tables[table]["checks"] if c["derivatives"] == derivatives)


def _row(tables, table, controller, derivatives="red"):
    return next(r for r in tables[table]["rows"]
                if r["controller"] == controller and r["derivatives"] == derivatives)


@pytest.mark.parametrize("table", ["5.1", "6.2"])
@pytest.mark.parametrize("derivatives", ["red", "exact"])
def test_simulation_tables_proposed_within_3x_of_the_book(tables, table, derivatives):
    c = _check(tables, table, derivatives)
    assert c["proposed_rmse_ratio"] <= 3.0, c


def test_table_6_2_ranking_agrees_with_the_book(tables):
    """Hsia's > FPD-TDE > FPID-TDE = Jin's (the book's tie is not ranked)."""
    c = _check(tables, "6.2")
    assert c["rmse_order_matches"], c


def test_table_5_1_model_based_beat_model_free_and_proposed_best_by_max_error(tables):
    """The book's reading of Table 5.1; its RMSE order puts MB-FNTSM 9 % ahead of FONTSM-TDE,
    ours the other way round by 12 % (reported, not asserted)."""
    c = _check(tables, "5.1")
    assert c["model_based_beat_model_free_rmse"], c
    assert c["proposed_best_max_error"], c
    assert c["order_rmse"][:2] == ["mf-fntsm", "wang"], c


@pytest.mark.parametrize("table,proposed", [("5.2", "fontsm-tde"), ("6.2-hil", "fpid-tde")])
def test_hil_proposed_at_or_below_0_1_um(tables, table, proposed):
    assert _row(tables, table, proposed)["rmse_um"] <= 0.1


def test_table_5_2_model_based_beat_model_free(tables):
    c = _check(tables, "5.2")
    assert c["model_based_beat_model_free_rmse"], c
    assert c["order_rmse"][-1] == "fontsm-tde", c


def test_section_6_4_fpid_best_and_hsia_worst(tables):
    c = _check(tables, "6.2-hil")
    assert c["order_rmse"][-1] == "fpid-tde" and c["order_rmse"][0] == "hsia", c
    assert c["order_max_error"][-1] == "fpid-tde", c


def test_red_reproduction_is_finite_and_accurate_with_our_lipschitz():
    res = red.reproduce()
    for r in res["rows"]:
        assert r["finite"], r
        if r["lipschitz_source"] == "ours" and r["noise_std"] == 0 and r["dt_s"] == 1e-4:
            assert r["max_x"] < 1e-6 * (10 if r["signal"] == "ch6" else 1), r
    book = next(r for r in res["rows"] if r["lipschitz_source"] == "book" and r["dt_s"] == 1e-4)
    ours = next(r for r in res["rows"] if r["lipschitz_source"] == "ours" and r["dt_s"] == 1e-4
                and r["signal"] == "5.19" and r["noise_std"] > 0)
    assert book["rmse_v"] > 10 * ours["rmse_v"]  # the book's lambda is below |x'''|
