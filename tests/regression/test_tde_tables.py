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


@pytest.mark.parametrize("table", ["5.1", "6.2"])
@pytest.mark.parametrize("derivatives", ["red", "exact"])
def test_simulation_tables_ranking_agrees_with_the_book(tables, table, derivatives):
    """5.1: MF-FNTSM > Wang's > FONTSM-TDE > MB-FNTSM by RMSE; 6.2: Hsia's > FPD-TDE >
    FPID-TDE = Jin's (the book's tie is not ranked)."""
    c = _check(tables, table, derivatives)
    assert c["rmse_order_matches"], c


def test_table_5_1_model_based_beat_model_free_and_proposed_best_by_max_error(tables):
    """The book's reading of Table 5.1: MB-FNTSM slightly ahead by RMSE, FONTSM-TDE well ahead by
    the maximum error (its fractional integral smooths the manifold's zero crossings)."""
    c = _check(tables, "5.1")
    assert c["model_based_beat_model_free_rmse"], c
    assert c["proposed_best_max_error"], c
    assert c["order_rmse"] == ["mf-fntsm", "wang", "fontsm-tde", "mb-fntsm"], c
    fo, mb = _row(tables, "5.1", "fontsm-tde"), _row(tables, "5.1", "mb-fntsm")
    assert mb["max_error_um"] > 2 * fo["max_error_um"], (mb, fo)


def test_the_ntsm_floor_is_the_sampling_bound():
    from cellpuncture.control.gains import TDE_TUNING, ntsm_floor_m

    for cond, dt in (("sim", 1e-4), ("hil", 1e-3)):
        g = TDE_TUNING[cond].fontsm
        assert g.e_floor_m == ntsm_floor_m(dt)
        # at the floor the manifold's gain on e' is 1/dt, and k1 is 1/dt too
        assert g.p * g.alpha * g.e_floor_m ** (g.alpha - 1) == pytest.approx(1 / dt)
        assert g.k1 == pytest.approx(1 / dt)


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
