"""Rates the way the field reports them: with n and an interval, and two modes' outcomes on the same embryos.

A success or survival rate of ``k`` in ``n`` carries its Wilson score interval (:func:`rate_ci`:
it stays inside [0, 1] and keeps its coverage at 0 or n successes, where the normal
approximation's collapses to a point).  Two modes run on the same seeded embryos pair their
yes/no outcomes embryo by embryo; only the embryos where they differ say which is better, and
McNemar's exact test on those (:func:`paired_rates`) says whether the campaign resolves it.
"""

from __future__ import annotations

from numbers import Integral

from scipy import stats

from .errors import ConfigError


def check_confidence(confidence: float) -> None:
    """A two-sided interval's level, refused in one line outside (0, 1) (NaN too)."""
    if not 0.0 < confidence < 1.0:
        raise ConfigError(f"confidence = {confidence!r} is out of range (valid: 0 < confidence < 1)")


def rate_ci(k: int, n: int, confidence: float = 0.95) -> list[float] | None:
    """The Wilson score interval ``[low, high]`` of the rate ``k / n`` (``None`` for ``n = 0``).

    Raises
    ------
    ConfigError
        For counts that are not ``0 <= k <= n`` whole numbers, or a confidence outside (0, 1).

    Examples
    --------
    >>> [round(x, 4) for x in rate_ci(20, 20)]
    [0.8389, 1.0]
    """
    check_confidence(confidence)
    if not (isinstance(k, Integral) and isinstance(n, Integral) and 0 <= k <= n):
        raise ConfigError(f"a rate of {k!r} in {n!r} (valid: whole numbers, 0 <= k <= n)")
    if n == 0:
        return None
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return [float(ci.low), float(ci.high)]


def paired_rates(a: list, b: list, confidence: float = 0.95) -> dict:
    """Two modes' yes/no outcomes on the same embryos (``None``: not known), compared pair by pair.

    Returns
    -------
    dict
        ``n`` (pairs where both are known), ``rate_a``, ``rate_b``, ``only_a`` and ``only_b`` (the
        discordant pairs: yes under one mode only), ``p_value`` (McNemar's exact two-sided test: the
        binomial test of ``only_a`` in ``only_a + only_b`` at one half; 1 where no pair differs) and
        ``verdict``: ``more`` or ``less`` (``a``'s rate against ``b``'s) where ``p_value`` is below
        ``1 - confidence``, else ``not resolved``.

    Raises
    ------
    ConfigError
        For lists of different lengths, or a confidence outside (0, 1).
    """
    check_confidence(confidence)
    if len(a) != len(b):
        raise ConfigError(f"paired outcomes: {len(a)} against {len(b)} embryos (valid: the same embryos)")
    pairs = [(bool(x), bool(y)) for x, y in zip(a, b) if x is not None and y is not None]
    n = len(pairs)
    only_a = sum(x and not y for x, y in pairs)
    only_b = sum(y and not x for x, y in pairs)
    p = float(stats.binomtest(only_a, only_a + only_b, 0.5).pvalue) if only_a + only_b else 1.0
    verdict = "not resolved"
    if p < 1.0 - confidence:
        verdict = "more" if only_a > only_b else "less"
    return {"n": n, "rate_a": sum(x for x, _ in pairs) / n if n else None,
            "rate_b": sum(y for _, y in pairs) / n if n else None, "only_a": int(only_a), "only_b": int(only_b),
            "p_value": p, "verdict": verdict}


__all__ = ["check_confidence", "rate_ci", "paired_rates"]
