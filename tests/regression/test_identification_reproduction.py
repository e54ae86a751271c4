"""Chapter 3: the identification procedure on both simulated rigs (reproduce identification)."""

import pytest

from cellpuncture.reproduce import identification

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def res():
    return identification.reproduce()


def test_lightly_damped_rig_recovered(res):
    rig = next(r for r in res["rigs"] if r["plant"] == "book-ch3-lightly-damped")
    tol = {"damping_ns_per_m": 2, "stiffness_n_per_m": 2, "d_m_per_v": 2, "xi1": 10, "xi2": 10, "xi3": 10}
    for row in rig["rows"]:
        if row["parameter"] in tol:
            assert abs(row["error_pct"]) <= tol[row["parameter"]], row
    assert rig["max_error_um"] <= rig["book_max_error_um"]
    assert rig["converged_generation"] <= 25
    assert rig["wall_s"] < 30


def test_printed_rig_says_what_is_not_determined(res):
    rig = next(r for r in res["rigs"] if r["plant"] == "book-ch3")
    assert set(rig["not_determined"]) == {"damping_ns_per_m", "stiffness_n_per_m"}
    assert all(r["identified"] is None for r in rig["rows"] if r["parameter"] in rig["not_determined"])
    assert rig["time_constant_s"] == pytest.approx(rig["true_time_constant_s"], rel=0.05)
