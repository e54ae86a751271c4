"""Table 4.1 and the shock test of section 4.4.2 against the book's figures."""

import pytest

from cellpuncture.reproduce import shock, table_4_1

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def table():
    return table_4_1.reproduce()


@pytest.mark.parametrize("ref", table_4_1.REFERENCES)
def test_ff_worst_and_ff_pismc_best(table, ref):
    ok, ours, book = table_4_1.ranking_matches(table["rows"], ref)
    assert ok, f"{ref}: ours {ours}, book {book}"


@pytest.mark.parametrize("ref", table_4_1.REFERENCES)
def test_ff_pismc_within_3x_of_the_book(table, ref):
    row = next(r for r in table["rows"] if r["reference"] == ref and r["controller"] == "ff-pismc")
    assert row["rmse_um"] <= 3 * row["book_rmse_um"], (
        f"{ref}: ours {row['rmse_um']:.4f} um, book {row['book_rmse_um']:.4f} um")


def test_feedforward_makes_feedback_better(table):
    """As in the book, adding FF to PID and to PISMC lowers the RMSE on every reference."""
    by = {(r["reference"], r["controller"]): r["rmse_um"] for r in table["rows"]}
    for ref in table_4_1.REFERENCES:
        assert by[(ref, "ff-pid")] < by[(ref, "pid")] and by[(ref, "ff-pismc")] < by[(ref, "pismc")]


def test_voltages_within_amplifier(table):
    assert all(0 <= r["u_max_v"] <= 120 and r["completed"] for r in table["rows"])


def test_shock_settling_order_as_in_the_book():
    rows = {r["controller"]: r for r in shock.reproduce()["rows"]}
    assert rows["ff-pismc"]["settling_ms"] < rows["ff-pid"]["settling_ms"] <= 100.0
    assert rows["ff-pismc"]["final_error_um"] < 0.01


def test_printed_damping_saturates_the_amplifier():
    """On book-ch3 (C = 1.6e3 N s/m) the 1 Hz references need more than 120 V: tracking fails."""
    res = table_4_1.reproduce(plant="book-ch3")
    sine = [r for r in res["rows"] if r["reference"] == "sine"]
    assert all(r["u_max_v"] == pytest.approx(120.0) for r in sine)
    assert all(r["rmse_um"] > 1.0 for r in sine)
