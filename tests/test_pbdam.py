"""PBDAM models 1 and 2: closed forms and their limits."""

from dataclasses import replace

import numpy as np
import pytest

from cellpuncture.core.errors import ConfigError
from cellpuncture.design.pbdam import PBDAMGeometry, input_stiffness, model1, model1_ratio, model2

G = PBDAMGeometry()


def test_model1_small_signal_is_cot_alpha_and_satisfies_2_3():
    cot = 1 / np.tan(G.alpha)
    d1, d2 = model1_ratio(G, 1e-8) - cot, model1_ratio(G, 1e-9) - cot
    assert abs(d2) < 1e-5 * cot and d1 / d2 == pytest.approx(10, rel=0.01)  # first order in dx
    dx = 20e-6
    dy = model1(G, dx)
    l, s, c = G.l, np.sin(G.alpha), np.cos(G.alpha)
    assert dy ** 2 - 2 * l * s * dy + dx ** 2 + 2 * l * c * dx == pytest.approx(0.0, abs=1e-18)  # (2.3)
    assert model1_ratio(G, dx) > model1_ratio(G)  # the amplification grows with the stroke


def test_model1_refuses_a_flipping_link():
    with pytest.raises(ConfigError, match="reach"):
        model1(G, 1e-3)


def test_model2_tends_to_model1_as_the_links_stiffen_in_tension():
    cot = 1 / np.tan(G.alpha)
    c2, kq = model2(G, root_compliance=False)
    assert c2 < cot
    ratios = [model2(G, kt=f * G.link_kt, root_compliance=False)[0] for f in (1.0, 1e3, 1e9)]
    assert ratios[0] < ratios[1] < ratios[2] and ratios[2] == pytest.approx(cot, rel=1e-8)
    # with rigid hinges in rotation only the stretch is left: no output motion that way
    c_rot, k_rot = model2(G, kr=1e12 * G.hinge_kr, root_compliance=False)
    # pure stretch: the link slides along itself, so dy/dx = -tan(alpha) and Fx/dx = Kt / cos^2(alpha)
    assert c_rot == pytest.approx(-np.tan(G.alpha), rel=1e-6)
    assert k_rot == pytest.approx(G.link_kt / np.cos(G.alpha) ** 2, rel=1e-6) and k_rot > 30 * kq


def test_hinge_stiffnesses_and_the_input_stiffness_convention():
    assert G.hinge_kr == pytest.approx(G.E * G.w * G.t ** 3 / (12 * G.a))
    _, kq = model2(G)
    assert input_stiffness(kq) == pytest.approx(2 * kq)  # four links per side, two sides in series


@pytest.mark.parametrize("field,value", [("a", 0.0), ("t", -1e-3), ("alpha", 1.0), ("t", 5e-3)])
def test_bad_geometry_is_refused(field, value):
    with pytest.raises(ConfigError, match=field):
        replace(G, **{field: value})
