"""The beam-frame solver against closed-form cantilever statics and natural frequencies."""

import numpy as np
import pytest

from cellpuncture.core.errors import ConfigError
from cellpuncture.design.frame import Frame, cantilever

E, B, H, RHO, LEN = 1.5e9, 5e-3, 0.3e-3, 905.0, 10e-3  # the book's resin, a hinge-like strip


def test_tip_load_deflection_and_rotation():
    f = cantilever(LEN, 8, E=E, b=B, h=H, rho=RHO)
    P = 1e-3
    d = f.solve({3 * 8 + 1: P})
    I = B * H ** 3 / 12
    assert d[3 * 8 + 1] == pytest.approx(P * LEN ** 3 / (3 * E * I), rel=1e-9)  # cubic shape functions: exact
    assert d[3 * 8 + 2] == pytest.approx(P * LEN ** 2 / (2 * E * I), rel=1e-9)
    s = f.stresses(d)
    assert s[0] == pytest.approx(P * LEN * (H / 2) / I, rel=1e-9)  # root bending stress


def test_axial_and_rotated_frames_agree():
    f = cantilever(LEN, 4, E=E, b=B, h=H, rho=RHO)
    d = f.solve({3 * 4: 2.0})
    assert d[12] == pytest.approx(2.0 * LEN / (E * B * H), rel=1e-12)
    ang = 0.7  # the same beam rotated: the same tip deflection along its own axis
    c, s = np.cos(ang), np.sin(ang)
    g = Frame(f.nodes @ np.array([[c, s], [-s, c]]), f.elements, E, B * H, B * H ** 3 / 12, RHO, H / 2,
              fixed=[0, 1, 2])
    P = 1e-3
    dg = g.solve({12: -P * s, 13: P * c})  # a load normal to the rotated beam
    dn = -dg[12] * s + dg[13] * c
    assert dn == pytest.approx(P * LEN ** 3 / (3 * E * B * H ** 3 / 12), rel=1e-9)


def test_cantilever_frequencies_converge_to_euler_bernoulli():
    betas = np.array([1.875104, 4.694091, 7.854757, 10.995541])
    I, A = B * H ** 3 / 12, B * H
    exact = betas ** 2 / (2 * np.pi * LEN ** 2) * np.sqrt(E * I / (RHO * A))
    errs = []
    for n in (4, 16):
        fr, _ = cantilever(LEN, n, E=E, b=B, h=H, rho=RHO).modes(6)
        bending = fr[fr < exact[-1] * 1.5][:4]
        errs.append(np.max(np.abs(bending - exact) / exact))
    assert errs[1] < 1e-3 and errs[1] < errs[0] / 10


def test_point_mass_lowers_the_frequency_as_rayleigh_says():
    f = cantilever(LEN, 16, E=E, b=B, h=H, rho=RHO)
    m_tip = 1e-4
    f.point_masses = {16: m_tip}
    fr, _ = f.modes(1)
    I, A = B * H ** 3 / 12, B * H
    k = 3 * E * I / LEN ** 3
    rayleigh = np.sqrt(k / (m_tip + 0.2357 * RHO * A * LEN)) / (2 * np.pi)
    assert fr[0] == pytest.approx(rayleigh, rel=0.01)


def test_bad_frames_are_refused():
    with pytest.raises(ConfigError, match="positive"):
        cantilever(LEN, 2, E=-1.0, b=B, h=H, rho=RHO)
    f = cantilever(LEN, 2, E=E, b=B, h=H, rho=RHO)
    f.fixed = []
    with pytest.raises(ConfigError, match="mechanism"):
        f.solve({7: 1.0})
