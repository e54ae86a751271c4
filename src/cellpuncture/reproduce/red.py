"""The robust exact differentiator on the book's two test signals (Figs 5.2 and 6.1).

* (5.19): ``x = e^(-0.5 t) sin(2 pi t)``, 5 s;
* chapter 6: ``x = 10 sin(4 pi t e^(-0.2 t))``, 5 s;

each sampled at 0.1 ms and 1 ms, without and with Gaussian white noise
(standard deviation 1e-3 of the signal's amplitude: the book does not give
its level), errors of x, x' and x'' after the first 0.5 s (convergence).

The Lipschitz constant is the RED's one knob and must bound ``|x'''|``: ours is
1.2 times the signal's largest ``|x'''|`` (about 300 and 24 000).  The book's
``lambda = 0.005`` for (5.19) is far below that signal's ``|x'''|`` of about 250;
the output shows what it gives.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..estimation.red import RobustExactDifferentiator

DURATION_S = 5.0
SETTLE_S = 0.5
NOISE_FRACTION = 1e-3
BOOK_LIPSCHITZ = 0.005


def signal_5_19(t: np.ndarray) -> tuple[np.ndarray, ...]:
    """(5.19) and its first three derivatives."""
    e = np.exp(-0.5 * t)
    s, c = np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)
    w = 2 * np.pi
    x = e * s
    v = e * (-0.5 * s + w * c)
    a = e * ((0.25 - w * w) * s - w * c)
    j = e * ((-0.125 + 1.5 * w * w) * s + (0.75 * w - w ** 3) * c)
    return x, v, a, j


def signal_ch6(t: np.ndarray) -> tuple[np.ndarray, ...]:
    """``10 sin(4 pi t e^(-0.2 t))`` and its first three derivatives."""
    e = np.exp(-0.2 * t)
    k = 4 * np.pi
    th = k * t * e
    th1 = k * e * (1 - 0.2 * t)
    th2 = k * e * (-0.4 + 0.04 * t)
    th3 = k * e * (0.12 - 0.008 * t)
    s, c = np.sin(th), np.cos(th)
    x = 10 * s
    v = 10 * c * th1
    a = 10 * (-s * th1 ** 2 + c * th2)
    j = 10 * (-c * th1 ** 3 - 3 * s * th1 * th2 + c * th3)
    return x, v, a, j


SIGNALS = {"5.19": (signal_5_19, 1.0), "ch6": (signal_ch6, 10.0)}


def _errors(est: np.ndarray, truth: tuple[np.ndarray, ...], keep: np.ndarray) -> dict:
    out = {}
    for i, name in enumerate(("x", "v", "a")):
        e = est[keep, i] - truth[i][keep]
        out[f"rmse_{name}"] = float(np.sqrt(np.mean(e ** 2)))
        out[f"max_{name}"] = float(np.max(np.abs(e)))
    return out


def reproduce(*, seed: int = 0, out: str | Path | None = None) -> dict:
    """Run the differentiator tests; return ``{"test": "red", "rows": [...]}``.

    Each row: ``signal, dt_s, noise_std, lipschitz, lipschitz_source`` (``ours``
    or ``book``), ``finite`` and the RMSE and maximum errors of x, x', x''
    (signal units per s^i) after :data:`SETTLE_S`.
    """
    rng = np.random.default_rng(seed)
    rows, figs = [], []
    for name, (fn, amp) in SIGNALS.items():
        t_fine = np.arange(0, DURATION_S, 1e-4)
        lip = 1.2 * float(np.max(np.abs(fn(t_fine)[3])))
        for dt in (1e-4, 1e-3):
            t = np.arange(0, DURATION_S, dt)
            truth = fn(t)
            keep = t >= SETTLE_S
            noise = rng.standard_normal(t.size) * NOISE_FRACTION * amp
            cases = [(0.0, lip, "ours"), (NOISE_FRACTION * amp, lip, "ours")]
            if name == "5.19":
                cases.append((NOISE_FRACTION * amp, BOOK_LIPSCHITZ, "book"))
            for sd, L, src in cases:
                y = truth[0] + (noise if sd > 0 else 0.0)
                est = RobustExactDifferentiator(L).fit(y, dt).estimates_
                row = {"signal": name, "dt_s": dt, "noise_std": sd, "lipschitz": L,
                       "lipschitz_source": src, "finite": bool(np.all(np.isfinite(est)))}
                row.update(_errors(est, truth, keep))
                rows.append(row)
                if out is not None and sd > 0 and src == "ours" and dt == 1e-4:
                    from ..reports.plots import plot_red
                    figs.append(str(plot_red(t, truth, est, Path(out) / f"red-{name}.png",
                                             title=f"RED on ({name}), dt = {dt:g} s, L = {L:.3g}, "
                                                   f"noise {sd:g}")))
    res = {"test": "red", "duration_s": DURATION_S, "settle_s": SETTLE_S, "rows": rows}
    if out is not None:
        res["figures"] = figs
    return res
