"""Tables 5.1, 5.2, 6.2 and §6.4 (the TDE controllers) against the book's figures."""

import pytest

from cellpuncture.reproduce import red, tde_tables

pytestmark = pytest.mark.slow

LIGHT = "book-ch3-lightly-damped"


@pytest.fixture(scope="module")
def tables():
    return {t: tde_tables.reproduce(t, plants=(LIGHT,)) for t in tde_tables.SPECS}


def _check(tables, table, derivatives="red", tde_delay=0, hysteresis_model=False):
    return next(c for c in tables[table]["checks"]
                if c["derivatives"] == derivatives and c["tde_delay"] == tde_delay
                and c["hysteresis_model"] == hysteresis_model)


def _row(tables, table, controller, derivatives="red", tde_delay=0, hysteresis_model=False):
    return next(r for r in tables[table]["rows"] if r["controller"] == controller
                and r["derivatives"] == derivatives and r["tde_delay"] == tde_delay
                and r["hysteresis_model"] == hysteresis_model)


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


def test_table_6_2_tde_errors_at_the_books_delay(tables):
    """The book's Remark 10 (TDE error "3 mV" for FPID-TDE, "10 mV" for Jin's) needs the book's
    L = 1: at ours (L = 0) the two laws are one law and their TDE errors equal."""
    ours = _check(tables, "6.2", tde_delay=0)
    book_l = _check(tables, "6.2", tde_delay=tde_tables.BOOK_TDE_DELAY)
    assert ours["tde_error_ratio_mf_mb"] == pytest.approx(1.0, rel=0.05), ours
    assert ours["book_tde_error_ratio_mf_mb"] == pytest.approx(10 / 3)
    assert 2.0 < book_l["tde_error_ratio_mf_mb"] < 5.0, book_l
    # the ranking still agrees with the book's at its delay, and ours is the more accurate
    assert book_l["rmse_order_matches"], book_l
    assert ours["proposed_rmse_um"] < book_l["proposed_rmse_um"]


def test_section_6_4_with_the_linear_model_estimator_has_the_books_order(tables):
    """With the estimator on the simplified linear model only (``red-linear``), §6.4 comes out in
    the book's order, FPID-TDE > FPD-TDE > Jin's > Hsia's best to worst; with the hysteresis
    model (``red``, the default) Jin's passes FPD-TDE (README)."""
    lin = _check(tables, "6.2-hil", "red-linear")
    assert lin["order_rmse"] == ["hsia", "jin", "fpd-tde", "fpid-tde"], lin
    assert lin["model_based_beat_model_free_rmse"], lin


@pytest.mark.parametrize("tde_delay", [0, tde_tables.BOOK_TDE_DELAY])
def test_section_6_4_with_the_hysteresis_model_in_the_law_has_the_books_order(tables, tde_delay):
    """With the nominal hysteresis out of the lumped term (ours), §6.4 comes out as the book
    describes it, at our TDE delay and at the book's: FPID-TDE best, then FPD-TDE, Jin's and
    Hsia's worst; the model-based laws' errors hardly grow at the corners (within 2x of
    mid-ramp, where the sensor noise sets them; measured 1.7x for FPID-TDE, one 45 nm dip as
    the reference reverses, against the book's law's 250 nm swings), Jin's do (over 5x)."""
    c = _check(tables, "6.2-hil", tde_delay=tde_delay, hysteresis_model=True)
    assert c["order_rmse"] == ["hsia", "jin", "fpd-tde", "fpid-tde"], c
    assert c["model_based_beat_model_free_rmse"], c
    cr = c["corner_ramp_rmse_um"]
    for law in ("fpid-tde", "fpd-tde"):
        assert cr[law][0] < 2.0 * cr[law][1], cr
    assert cr["jin"][0] > 5 * cr["jin"][1], cr
    # the model-free laws have no model: the same rows as the book's laws'
    for law in ("jin", "hsia"):
        assert (_row(tables, "6.2-hil", law, tde_delay=tde_delay, hysteresis_model=True)["rmse_um"]
                == _row(tables, "6.2-hil", law, tde_delay=tde_delay)["rmse_um"])


@pytest.mark.parametrize("tde_delay", [0, tde_tables.BOOK_TDE_DELAY])
def test_with_the_hysteresis_model_one_law_meets_every_target_of_the_tables(tables, tde_delay):
    """The issue's targets, all at once, by the law with the hysteresis model (ours), at our TDE
    delay and at the book's: Tables 5.1 and 6.2 in the book's order with the proposed law within
    3x of the book's; under hil conditions the proposed laws at or below 0.1 um and best, and
    the model-based laws ahead of the model-free ones in Table 5.2 and §6.4.  (The book's laws
    as printed miss §6.4: FPD-TDE behind Jin's, test above.)"""
    for table in ("5.1", "6.2"):
        c = _check(tables, table, tde_delay=tde_delay, hysteresis_model=True)
        assert c["rmse_order_matches"] and c["proposed_rmse_ratio"] <= 3.0, c
    c51 = _check(tables, "5.1", tde_delay=tde_delay, hysteresis_model=True)
    assert c51["order_rmse"] == ["mf-fntsm", "wang", "fontsm-tde", "mb-fntsm"], c51
    assert c51["proposed_best_max_error"], c51  # the book's reading: FONTSM-TDE ahead by the maximum
    for table in ("5.2", "6.2-hil"):
        c = _check(tables, table, tde_delay=tde_delay, hysteresis_model=True)
        assert c["model_based_beat_model_free_rmse"], c
        assert c["order_rmse"][-1] == tde_tables.SPECS[table].proposed, c
        assert c["proposed_rmse_um"] <= 0.1, c


@pytest.mark.parametrize("table", ["5.1", "5.2", "6.2", "6.2-hil"])
def test_the_hysteresis_model_makes_the_proposed_law_more_accurate(tables, table):
    """In every table the proposed law is more accurate with the hysteresis model than the book's,
    and under hil conditions well within the 0.1 um (README: 0.011 um for both)."""
    spec = tde_tables.SPECS[table]
    ours = _row(tables, table, spec.proposed, hysteresis_model=True)["rmse_um"]
    book_law = _row(tables, table, spec.proposed)["rmse_um"]
    assert ours < 0.9 * book_law, (ours, book_law)
    if spec.conditions == "hil":
        assert ours < 0.02


@pytest.mark.parametrize("table", ["5.1", "5.2", "6.2", "6.2-hil"])
def test_with_the_hysteresis_model_the_proposed_law_hardly_depends_on_the_tde_delay(tables, table):
    """What the TDE is left with changes slowly, so the book's L = 1 costs the proposed law little
    (at most 15 %; the book's law loses 1.5-3x, README), and Table 6.2 stays within 3x of the book
    at the book's L (the book's law: 5.9x)."""
    spec = tde_tables.SPECS[table]
    ours = _row(tables, table, spec.proposed, hysteresis_model=True)["rmse_um"]
    book_l = _row(tables, table, spec.proposed, tde_delay=tde_tables.BOOK_TDE_DELAY,
                  hysteresis_model=True)["rmse_um"]
    assert book_l < 1.15 * ours, (book_l, ours)
    if table == "6.2":
        assert _check(tables, table, tde_delay=tde_tables.BOOK_TDE_DELAY,
                      hysteresis_model=True)["proposed_rmse_ratio"] <= 3.0
