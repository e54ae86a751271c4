"""``check_controller``: the conformance checks every registered controller passes."""

from __future__ import annotations

import numpy as np

from .base import Controller


def check_controller(controller: Controller, *, dt: float = 1e-4, steps: int = 2000,
                     seed: int = 0) -> None:
    """Assert the controller contract; raise ``AssertionError`` with a message on failure.

    Checks: the initial state has the declared size; outputs are finite and
    within the nominal amplifier limits ``p[7:9]`` for wild measurements and
    references (including NaN-free extremes); the same inputs from the same
    initial state give the same outputs (explicit state, no hidden globals);
    the state array is the only thing mutated (parameters unchanged).
    """
    rng = np.random.default_rng(seed)
    p0 = controller.params.copy()
    lo, hi = controller.params[7], controller.params[8]
    ys = rng.uniform(-2e-4, 3e-4, steps)
    refs = np.column_stack([rng.uniform(-1e-4, 2e-4, steps), rng.uniform(-1, 1, steps),
                            rng.uniform(-1e3, 1e3, steps)])
    outs = []
    for _ in range(2):
        s = controller.initial_state(0.0, 0.0, (0.0, 0.0, 0.0))
        assert s.shape == (controller.state_size,), f"{controller.name}: state shape {s.shape}"
        sig = np.zeros(max(len(controller.signal_names), 1))
        u = np.array([controller.step(s, ys[k], tuple(refs[k]), dt, sig) for k in range(steps)])
        outs.append(u)
        assert np.all(np.isfinite(u)), f"{controller.name}: non-finite output"
        assert np.all((u >= lo) & (u <= hi)), (
            f"{controller.name}: output {u.min():.3g}..{u.max():.3g} V outside {lo:g}..{hi:g} V")
    assert np.array_equal(outs[0], outs[1]), f"{controller.name}: not deterministic from its state"
    assert np.array_equal(p0, controller.params), f"{controller.name}: parameters were mutated"
    assert len(controller.signal_names) == len(controller.signal_units), (
        f"{controller.name}: {len(controller.signal_names)} signals, {len(controller.signal_units)} units")
