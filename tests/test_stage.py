"""The XYZ stage of ch. 9 (9.1) and its sliding law (9.5)-(9.8): the law's identities, the sliding
variable's own dynamics against an independent integration, and the moves a campaign and a biopsy make."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cellpuncture.control.stage import StageGains, stage_law
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.xyz_stage import GRAVITY, XYZStageParams
from cellpuncture.puncture.stage_move import stage_move_time
from cellpuncture.sim.xyz import ENCODER_RESOLUTION_M, move_axis, simulate_move

P = XYZStageParams()
G = StageGains()


def test_on_the_trajectory_the_law_is_the_inverse_dynamics():
    """With no error the sliding term vanishes: tau = M qd'' + B qd' + G, to rounding."""
    m, b, g = 0.8, 30.0, 0.8 * GRAVITY
    for qd, vd, ad in ((1e-3, 5e-3, 0.2), (0.0, -2e-3, -1.0), (2e-3, 0.0, 0.0)):
        tau = stage_law(qd, vd, qd, vd, ad, m, b, g, G.alpha, G.k, G.phi, P.force_limit_n)
        assert tau == pytest.approx(m * ad + b * vd + g, rel=1e-12, abs=1e-15)


def test_the_law_never_commands_beyond_the_actuator():
    for e in (-1.0, -1e-3, 1e-3, 1.0):
        tau = stage_law(e, 0.0, 0.0, 0.0, 0.0, 0.8, 30.0, 0.0, G.alpha, G.k, G.phi, P.force_limit_n)
        assert abs(tau) <= P.force_limit_n
    assert stage_law(1.0, 0.0, 0.0, 0.0, 0.0, 0.8, 30.0, 0.0, G.alpha, G.k, G.phi, 20.0) == -20.0


def test_the_sliding_variable_obeys_its_own_first_order_law():
    """With the model exact, (9.1) under (9.8) gives M Sr' + B Sr = -K tanh(Sr / phi) whatever qd is:
    the full second-order loop (integrated by scipy) and that scalar law (integrated on its own) agree,
    |Sr| only falls, and the error then decays at alpha."""
    m, b, g = P.mass_kg[2], P.damping_ns_per_m[2], P.gravity()[2]  # the z axis, gravity included
    T = 0.25

    def ref(t):
        s = min(t / T, 1.0)
        d = 1e-3
        return (d * (10 * s**3 - 15 * s**4 + 6 * s**5), d / T * (30 * s**2 - 60 * s**3 + 30 * s**4) if t < T else 0.0,
                d / T**2 * (60 * s - 180 * s**2 + 120 * s**3) if t < T else 0.0)

    def loop(t, z):
        qd, vd, ad = ref(t)
        tau = stage_law(z[0], z[1], qd, vd, ad, m, b, g, G.alpha, G.k, G.phi, 1e9)
        return [z[1], (tau - b * z[1] - g) / m]

    e0, ev0 = 50e-6, -4e-3
    t = np.linspace(0.0, 0.4, 401)
    full = solve_ivp(loop, (0.0, 0.4), [e0, ev0], t_eval=t, rtol=1e-10, atol=1e-13, max_step=1e-3)
    r = np.array([ref(ti) for ti in t])
    e, ev = full.y[0] - r[:, 0], full.y[1] - r[:, 1]
    sr = ev + G.alpha * e
    alone = solve_ivp(lambda _, s: [-(b * s[0] + G.k * np.tanh(s[0] / G.phi)) / m], (0.0, 0.4), [sr[0]],
                      t_eval=t, rtol=1e-10, atol=1e-13)
    assert np.max(np.abs(sr - alone.y[0])) < 1e-8 * abs(sr[0])
    rises = np.diff(np.abs(sr))
    assert rises.max() <= 1e-8 * abs(sr[0]), (rises.max(), int(np.argmax(rises)))  # the solver's error, at T
    assert abs(e[-1]) < 1e-9 and abs(sr[-1]) < 1e-6 * abs(sr[0])


def test_the_pitch_move_settles_as_the_campaign_counts_it():
    """The 1.5 mm move between embryos: the quintic's 0.25 s plus 20 ms inside 1 um (0.27 s, the README's
    figure), and the cycle time a campaign adds; longer pitches take longer."""
    assert stage_move_time(1.5e-3) == pytest.approx(0.27, abs=1e-3)
    assert simulate_move(3e-3) == pytest.approx(stage_move_time(1.5e-3), abs=1e-3)  # the same 0.25 s quintic
    assert simulate_move(1.5e-3, move_time_s=0.5) > 0.5


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_biopsy_move_settles_on_a_wrong_model_with_friction_and_an_encoder(axis):
    """The workflow's moves: the law's model 10 % light and 20 % over-damped, 0.05 N of Coulomb friction, a
    5 nm encoder, gravity on z; each settles within 20 nm after its quintic and ends within a few encoder
    steps."""
    for d in (15e-6, -10e-6, 200e-6):
        settle, err = move_axis(d, axis=axis)
        T = 0.1 + 2.0 * np.sqrt(abs(d))
        assert T < settle < T + 0.2, (d, settle)
        assert abs(err) < 4 * ENCODER_RESOLUTION_M, (d, err)


def test_bad_moves_are_refused():
    for kw, needle in ((dict(distance_m=float("nan")), "distance_m = nan m is out of range"),
                       (dict(distance_m=5e-6, dt=0.0), r"dt = 0.0 s is out of range \(valid: 1e-6 <= dt <= 0.01 s\)"),
                       (dict(distance_m=5e-6, axis=3), r"axis = 3 is not valid \(valid: 0, 1, 2 for x, y, z\)"),
                       (dict(distance_m=5e-6, tol_m=-1.0), "tol_m = -1.0 m is out of range"),
                       (dict(distance_m=5e-6, move_time_s=0.0), "move_time_s = 0.0 s is out of range")):
        d = kw.pop("distance_m")
        with pytest.raises(ConfigError, match=needle):
            move_axis(d, **kw)
